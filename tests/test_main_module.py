"""``python -m dtctl`` is the ``dtctl`` command (the console script and the module agree)."""

import subprocess
import sys

from click.testing import CliRunner

from dtctl.cli.main import cli


def test_python_m_dtctl_prints_the_same_help_as_the_console_entry_point():
    module = subprocess.run([sys.executable, "-m", "dtctl", "--help"], capture_output=True, text=True, timeout=120)
    assert module.returncode == 0, module.stderr
    direct = CliRunner().invoke(cli, ["--help"], prog_name="dtctl")
    assert direct.exit_code == 0
    assert module.stdout == direct.output
    assert "analyze" in module.stdout and "simulate" in module.stdout

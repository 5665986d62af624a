"""``python -m dtctl`` is the ``dtctl`` command (the console script and the module agree)."""

import os
import subprocess
import sys


def _help(*command):
    env = {**os.environ, "COLUMNS": "100"}  # the same width for both: click wraps the help to the terminal
    return subprocess.run([sys.executable, *command, "--help"], capture_output=True, text=True, timeout=120, env=env)


def test_python_m_dtctl_prints_the_same_help_as_the_console_entry_point():
    module = _help("-m", "dtctl")
    entry = _help("-c", "from dtctl.cli.main import main; main()")  # what the `dtctl` console script runs
    assert module.returncode == 0 and entry.returncode == 0, module.stderr + entry.stderr
    assert module.stdout == entry.stdout
    assert module.stdout.startswith("Usage: dtctl")
    assert "analyze" in module.stdout and "simulate" in module.stdout

"""The README and the tutorial work as written: every command and code block is run.

* ``bash`` blocks: each command line runs in a scratch folder that has the
  repository's ``cases/`` linked in; ``dtctl`` lines run in this process through
  click's test runner (shared imports keep this within the CPU budget), with
  ``> file`` redirections and ``cases/*.yaml`` globs handled here, and must exit 0.
* ``yaml`` blocks whose first line is ``# file: NAME`` are written to NAME.
* ``python`` blocks are executed in one namespace per page, in the scratch folder.
* ``console`` blocks are shown, not run: the README's install command is checked
  for its form instead (it is what ``.ci/run`` runs).

Until the ``dtctl validate`` command is registered (it is built on another
branch), its lines are skipped and listed in the test's output.
"""

from __future__ import annotations

import glob
import os
import re
import shlex
from pathlib import Path

import pytest
from click.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)


def blocks(path: Path) -> list[tuple[str, str]]:
    """(language, text) of every fenced block of a markdown file."""
    return [(m.group(1), m.group(2)) for m in FENCE.finditer(path.read_text())]


def _commands(text: str) -> list[str]:
    joined = text.replace("\\\n", " ")
    return [line.strip() for line in joined.splitlines() if line.strip() and not line.strip().startswith("#")]


def _run_dtctl(line: str, cwd: Path) -> None:
    from dtctl.cli.main import cli

    tokens = shlex.split(line, comments=True)
    out_file = None
    if ">" in tokens:
        at = tokens.index(">")
        out_file, tokens = tokens[at + 1], tokens[:at]
    tokens = [t for t in tokens if t != "2>/dev/null"]
    args = []
    for token in tokens[1:]:
        matches = sorted(glob.glob(token, root_dir=cwd)) if any(c in token for c in "*?[") else []
        args += matches or [token]
    if args[:1] == ["validate"] and "validate" not in cli.commands:
        print(f"skipped (validate is not registered on this branch): {line}")
        return
    result = CliRunner().invoke(cli, args, catch_exceptions=False)
    assert result.exit_code == 0, f"{line}\nexit {result.exit_code}\n{result.output}"
    if out_file is not None:
        (cwd / out_file).write_text(result.stdout)


def _run_shell(line: str, cwd: Path) -> None:
    import subprocess

    completed = subprocess.run(["bash", "-euo", "pipefail", "-c", line], cwd=cwd, capture_output=True, text=True)
    assert completed.returncode == 0, f"{line}\n{completed.stdout}\n{completed.stderr}"


def run_page(path: Path, workdir: Path, rewrite=lambda line: line) -> int:
    """Run every block of a page in ``workdir``; returns how many blocks ran."""
    namespace: dict = {"__name__": "__doc_page__"}
    ran = 0
    for language, text in blocks(path):
        if language == "yaml" and text.startswith("# file: "):
            name = text.splitlines()[0][len("# file: "):].strip()
            (workdir / name).write_text(text)
        elif language == "bash":
            for line in _commands(text):
                line = rewrite(line)
                if line is None:
                    continue
                (_run_dtctl if line.startswith("dtctl ") else _run_shell)(line, workdir)
        elif language == "python":
            exec(compile(text, f"{path.name}:python-block", "exec"), namespace)  # noqa: S102 - our own docs
        else:
            continue
        ran += 1
    return ran


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    (tmp_path / "cases").symlink_to(ROOT / "cases")
    (tmp_path / "sweeps").symlink_to(ROOT / "sweeps")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("DTCTL_JOBS_HINT", "1")
    import matplotlib

    matplotlib.use("Agg")
    return tmp_path


def test_readme_install_command_has_the_documented_form():
    language, first = blocks(ROOT / "README.md")[0]
    assert language == "bash"
    assert 'pip install -e ".[dev]"' in first and "python3 -m venv .venv" in first
    assert "python -m pytest -q -n auto" in first
    assert "dtctl analyze cases/flexlink.yaml" in first


def test_readme_is_short_and_its_commands_and_library_snippet_run(workdir):
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 200

    def rewrite(line):
        if "pip install" in line:  # the install command: its dtctl part only (the form is checked above)
            return line.rsplit("&&", 1)[1].strip()
        if line == "python -m pytest -q -n auto":  # the test command is this suite itself
            return None
        return line.replace("/tmp/", "")

    assert run_page(ROOT / "README.md", workdir, rewrite) >= 3


def test_readme_module_map_agrees_with_the_code():
    import importlib
    import pkgutil

    import dtctl

    text = (ROOT / "README.md").read_text()
    table = text.split("## Module map", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`(dtctl(?:\.\w+)+)`", table))
    for name in named:
        importlib.import_module(name)  # every module named exists
    top = {f"dtctl.{m.name}" for m in pkgutil.iter_modules(dtctl.__path__) if m.name not in ("errors", "tolerances", "io")}
    missing = top - named
    assert not missing, f"the README's module map omits {sorted(missing)}"


def test_tutorial_runs_as_written(workdir):
    assert run_page(ROOT / "docs" / "tutorial.md", workdir) >= 6
    assert (workdir / "runs" / "my-plant-adaptive.csv").exists()
    assert (workdir / "reports" / "index.html").exists()


def test_docs_link_to_existing_files():
    broken = []
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target:
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.name}: {target}")
    assert not broken, broken


def test_no_doc_refers_users_to_the_shared_folder():
    offenders = [p.name for p in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")] if "../shared" in p.read_text()]
    assert not offenders, offenders


if os.environ.get("DTCTL_DOCS_ALL"):  # on demand: the CLI page's examples too

    def test_cli_page_examples_run(workdir):
        run_page(ROOT / "docs" / "cli.md", workdir, lambda line: line.replace("/tmp/", ""))

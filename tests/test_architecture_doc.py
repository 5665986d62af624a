"""docs/architecture.md and README.md's module map agree with the code (issue 12's acceptance)."""

from __future__ import annotations

import re
from pathlib import Path

import dtctl
from dtctl.sim import step

ROOT = Path(dtctl.__file__).resolve().parent.parent
ARCHITECTURE = ROOT / "docs" / "architecture.md"


def test_architecture_page_is_under_two_pages():
    words = len(ARCHITECTURE.read_text(encoding="utf-8").split())
    assert words <= 1000, words  # two pages of about 450-500 words (issue 12: "under two pages")


def test_every_function_of_the_equation_table_is_a_step_function_of_that_module():
    text = ARCHITECTURE.read_text(encoding="utf-8")
    table = text[text.index("## Where each thesis equation lives"):]
    cited = re.findall(r"`step/(\w+)\.py: ([\w, `]+)`", table)
    assert len(cited) >= 8, cited
    functions = {(f.__module__.rsplit(".", 1)[-1], f.__name__) for f in step.STEP_FUNCTIONS}
    for module, names in cited:
        for name in re.findall(r"\w+", names):
            assert (module, name) in functions, (module, name)
    for module in re.findall(r"`step/(\w+)\.py`", table):  # whole modules cited
        assert (ROOT / "dtctl" / "sim" / "step" / f"{module}.py").exists(), module


def test_every_package_is_named_in_the_readme_module_map():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Module map"):]
    section = section[: section.index("\n## ", 1)]
    named = set()
    for line in section.splitlines():
        if line.startswith("| `"):
            named.update(re.findall(r"`(dtctl[\w.]*)", line.split("|")[1]))
    packages = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "dtctl").rglob("__init__.py")}
    missing = sorted(p for p in packages - {"dtctl"} if p not in named)
    assert missing == []

"""The console command's lazy numpy submodules (dtctl.cli.process.lazy_numpy_submodules, docs/speed.md "Start-up").

scipy's array-API layer does ``from numpy import *`` when ``scipy.linalg`` is imported, which
executes numpy.f2py, numpy.testing, numpy.ma ... although no dtctl command uses them in its own
process.  ``dtctl`` / ``python -m dtctl`` install a finder that gives their first import a
:class:`importlib.util.LazyLoader` module: bound on ``numpy``, executed on first attribute access.
These tests run fresh processes (the finder is process-wide) and check: nothing of those modules
runs during a cold ``dtctl analyze``; a module used after that works and gives the values of an
eager process (and of closed forms); numba, cvxpy, matplotlib (``dtctl report``) work with it;
``DTCTL_EAGER_IMPORTS=1`` and ``import dtctl`` leave every module eager.  Nothing is timed here
(the CPU saved is in benchmarks/bench_startup.py).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dtctl.cli.process import EAGER_VARIABLE, LAZY_NUMPY_SUBMODULES
from dtctl.testing.small_cases import ONE_STATE_CASE

ROOT = Path(__file__).resolve().parents[1]

# a module is "deferred" when its type is still LazyLoader's (type() does not trigger the load)
# and none of its own names is in its namespace (object.__getattribute__ does not either)
DEFERRED = (
    "import importlib.util, sys, types\n"
    "def deferred(name):\n"
    "    module = sys.modules.get(name)\n"
    "    if module is None:\n"
    "        return None\n"
    "    names = set(object.__getattribute__(module, '__dict__'))\n"
    "    return type(module) is not types.ModuleType and not {n for n in names if not n.startswith('__')}\n"
)

# at exit of the real entry point: which of the lazy modules are still deferred
EXIT_PROBE = DEFERRED + (
    "import atexit, json\n"
    "probe = sys.argv.pop(1)\n"
    "atexit.register(lambda: open(probe, 'w').write(json.dumps({n: deferred(n) for n in %r})))\n"
    "sys.argv[0] = 'dtctl'\n"
    "import runpy\n"
    "runpy.run_module('dtctl', run_name='__main__')\n" % (LAZY_NUMPY_SUBMODULES,)
)


def _env(**extra):
    environ = {k: v for k, v in os.environ.items() if k != EAGER_VARIABLE}
    return {**environ, "PYTHONPATH": str(ROOT), "DTCTL_NO_DISK_CACHE": "1", **extra}


def _run(code, *args, cwd, **extra):
    done = subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=_env(**extra), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done


@pytest.mark.parametrize("eager", [False, True])
def test_cold_analyze_never_executes_the_lazy_submodules(tmp_path, eager):
    (tmp_path / "one.yaml").write_text(ONE_STATE_CASE)
    probe = tmp_path / "probe.json"
    done = _run(EXIT_PROBE, str(probe), "analyze", "one.yaml", cwd=tmp_path, **({EAGER_VARIABLE: "1"} if eager else {}))
    assert "2.08333" in done.stdout  # Lambda = 2 / (1 - 0.2^2) (thesis eq 2.25): scipy.linalg was imported and used
    found = json.loads(probe.read_text())
    # scipy's `from numpy import *` imported every one of them; lazily they stay unexecuted, eagerly all ran
    assert found == {name: not eager for name in LAZY_NUMPY_SUBMODULES}


# after the console's set-up and scipy's import: the deferred modules, then each one used
USE = DEFERRED + (
    "import json, os\n"
    "from dtctl.cli.process import lazy_numpy_submodules\n"
    "installed = lazy_numpy_submodules() is not None\n"
    "import scipy.linalg\n"
    "out = {'installed': installed, 'deferred': sorted(n for n in %r if deferred(n))}\n"
    "import numba, cvxpy\n"  # both import numpy.random, numpy.testing ... themselves
    "import numpy as np\n"
    "np.testing.assert_allclose([1.0], [1.0 + 1e-9])\n"
    "try:\n"
    "    np.testing.assert_allclose([1.0], [1.1])\n"
    "    out['allclose_refuses'] = False\n"
    "except AssertionError:\n"
    "    out['allclose_refuses'] = True\n"
    "masked = np.ma.masked_array([1.0, 2.0, 3.0], mask=[0, 1, 0])\n"
    "out['ma'] = [float(masked.sum()), float(masked.mean())]\n"
    "out['random'] = float(np.random.default_rng(0).random())\n"
    "out['polynomial'] = float(np.polynomial.Polynomial([1.0, 2.0, 3.0])(2.0))\n"
    "out['roots'] = sorted(float(r) for r in np.polynomial.Polynomial([2.0, -3.0, 1.0]).roots().real)\n"
    "out['f2py'] = callable(np.f2py.run_main)\n"
    "out['numba'] = numba.njit(lambda x: 2 * x + 1)(20)\n"
    "x = cvxpy.Variable()\n"
    "out['cvxpy'] = cvxpy.Problem(cvxpy.Minimize(x), [x >= 1.5]).solve()\n"
    "print(json.dumps(out))\n" % (LAZY_NUMPY_SUBMODULES,)
)


def test_lazy_modules_work_when_used_and_match_an_eager_process(tmp_path):
    lazy = json.loads(_run(USE, cwd=tmp_path).stdout)
    eager = json.loads(_run(USE, cwd=tmp_path, **{EAGER_VARIABLE: "1"}).stdout)
    assert lazy.pop("installed") and not eager.pop("installed")
    assert lazy.pop("deferred") == sorted(LAZY_NUMPY_SUBMODULES) and eager.pop("deferred") == []
    assert lazy == eager  # the same numbers, bit for bit (same numpy, same seed, same arithmetic)
    assert lazy["allclose_refuses"] is True
    assert lazy["ma"] == [4.0, 2.0]  # 1 + 3 and its mean over the two unmasked entries: exact in binary
    assert 0.0 <= lazy["random"] < 1.0
    assert lazy["polynomial"] == 17.0  # 1 + 2*2 + 3*4, exact
    assert lazy["roots"] == pytest.approx([1.0, 2.0], abs=1e-12)  # x^2 - 3x + 2 = (x - 1)(x - 2); companion eigenvalues
    assert lazy["f2py"] is True and lazy["numba"] == 41
    assert lazy["cvxpy"] == pytest.approx(1.5, abs=1e-6)  # min x s.t. x >= 1.5; interior-point tolerance ~1e-8


def test_import_dtctl_installs_nothing(tmp_path):
    code = DEFERRED + (
        "import dtctl, dtctl.cli.main, dtctl.cli.process as p\n"
        "from click.testing import CliRunner\n"
        "CliRunner().invoke(dtctl.cli.main.cli, ['--help'])\n"
        "import scipy.linalg\n"
        "print(any(isinstance(f, p.LazySubmoduleFinder) for f in sys.meta_path), [n for n in %r if deferred(n)])\n"
        % (LAZY_NUMPY_SUBMODULES,)
    )
    assert _run(code, cwd=tmp_path).stdout.split() == ["False", "[]"]


def test_finder_leaves_other_names_and_extension_modules_alone(tmp_path):
    code = DEFERRED + (
        "from dtctl.cli.process import LazySubmoduleFinder\n"
        "finder = LazySubmoduleFinder(['colorsys', '_bisect', 'missing_module_x'])\n"
        "sys.meta_path.insert(0, finder)\n"
        "import colorsys, _bisect, json\n"
        "before = deferred('colorsys')\n"
        "hsv = colorsys.rgb_to_hsv(1.0, 0.0, 0.0)\n"
        "try:\n"
        "    import missing_module_x\n"
        "    missing = 'found'\n"
        "except ImportError:\n"
        "    missing = 'ImportError'\n"
        "print(json.dumps([before, deferred('colorsys'), list(hsv), type(_bisect) is types.ModuleType, missing,\n"
        "                  finder.find_spec('json') is None]))\n"
    )
    before, after, hsv, extension_eager, missing, other = json.loads(_run(code, cwd=tmp_path).stdout)
    assert before is True and after is False  # deferred until first use, then whole
    assert hsv == [0.0, 1.0, 1.0]  # pure red: hue 0, saturation 1, value 1
    assert extension_eager and missing == "ImportError" and other


def test_simulate_and_report_run_with_lazy_submodules(tmp_path):
    # report runs numba and draws with matplotlib (which touch numpy's submodules): a broken lazy module fails it
    text = ONE_STATE_CASE + (
        "estimator: {type: rls, P0: 10, R: 1}\n"
        "reference:\n  type: sines\n  terms:\n    - {amplitude: 0.5, period: 12}\n"
        "scenarios:\n  short: {controller: adaptive, steps: 40, initial: {b: 1.5}, x0: {x: 0.1}}\n"
    )
    (tmp_path / "sim.yaml").write_text(text)
    (tmp_path / "o").mkdir()
    (tmp_path / "r").mkdir()
    probe = tmp_path / "probe.json"
    _run(EXIT_PROBE, str(probe), "simulate", "sim.yaml", "--out", "o", "--engine", "numpy", cwd=tmp_path)
    rows = (tmp_path / "o" / "one-state-short.csv").read_text().splitlines()
    assert len(rows) == 42  # header and k = 0 .. 40
    assert json.loads(probe.read_text())["numpy.testing"] is True  # still deferred: the numpy engine's run never needed it
    _run(EXIT_PROBE, str(probe), "report", "sim.yaml", "--out", "r", "--no-attraction", "--jobs", "1", cwd=tmp_path)
    page = (tmp_path / "r" / "one-state.html").read_text()
    assert "short" in page and ("<svg" in page or "<img" in page)

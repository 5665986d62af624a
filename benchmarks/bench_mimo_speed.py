"""``load_case``, ``analyze`` and ``analyze --attraction`` of the shipped MIMO cases: an old tree against this one, in one run (issue 13).

Run from the repository root (never part of the test suite)::

    PYTHONPATH=. python benchmarks/bench_mimo_speed.py --old /work/main        # ~3 min on a busy 2-core machine
    PYTHONPATH=. python benchmarks/bench_mimo_speed.py --old /work/main --no-inside   # without the certified case

Every measurement runs in a fresh subprocess (``PYTHONPATH=<tree>``, so each
imports its own ``dtctl`` and starts with an empty sympy cache), the same script
in ``--child`` mode: CPU seconds (``time.process_time``) of ``load_case`` and of
``dtctl.analysis.analyze`` (plain, or ``attraction=True``), imports excluded.
The cases: ``cases/arm2-rigid.yaml`` (``--attraction-map tracking``: sum g = n),
``cases/mimo/arm2-flexible.yaml`` and ``arm2-flexible2.yaml`` (``--attraction``
refused: the zero dynamics are unstable at T = 10 ms), and, unless
``--no-inside``, the elbow-flexible arm at T = 0.5 ms (``dtctl case arm
--flexible 1 --period 0.0005``, written to a temporary file; its zero dynamics'
region is certified).  The two trees alternate row by row; the outcomes
(the analysis' ``to_dict`` hash, or the refusal's last line) are compared, so
that a row timing two different computations is flagged.  The table is printed
(Markdown) for ``benchmarks/results.md`` and docs/mimo.md.

The ``dtctl analyze --json`` rows time the command itself, as a user runs it:
a child ``python -m dtctl analyze <case> --json`` with ``DTCTL_NO_DISK_CACHE=1``
(a cold analysis-result cache: nothing read or written), wall seconds and the
child's CPU seconds (imports and loading included); "same outcome" compares the
SHA-256 of the two trees' stdout, i.e. the JSON byte for byte.  ``--cli-only``
runs only these rows (about a minute with /work/main as the old tree)::

    PYTHONPATH=. python benchmarks/bench_mimo_speed.py --old /work/main --cli-only
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

ROWS = [
    ("arm2-rigid", "cases/arm2-rigid.yaml", "tracking"),
    ("arm2-flexible", "cases/mimo/arm2-flexible.yaml", "zero-dynamics"),
    ("arm2-flexible2", "cases/mimo/arm2-flexible2.yaml", "zero-dynamics"),
]


def child(path: str, what: str, attraction_map: str) -> None:
    """Time load_case and analyze of ``path`` in this process; print JSON."""
    import time

    from dtctl.analysis import analyze
    from dtctl.case.loader import load_case

    start = time.process_time()
    case = load_case(path)
    load = time.process_time() - start
    start = time.process_time()
    try:
        if what == "attraction":
            result = analyze(case, attraction=True, attraction_map=attraction_map)
        else:
            result = analyze(case)
        text = json.dumps(result.to_dict(), sort_keys=True, default=str)
        outcome = "sha256 " + hashlib.sha256(text.encode()).hexdigest()[:16]
        if what == "attraction":
            outcome += f", certified {result.attraction.to_dict().get('certified')}"
    except Exception as exc:  # noqa: BLE001 - a refusal is an outcome to compare
        outcome = f"{type(exc).__name__}: {str(exc).strip().splitlines()[-1][:100]}"
    seconds = time.process_time() - start
    print(json.dumps({"load": load, "analyze": seconds, "outcome": outcome}))


def _run(tree: str, path: str, what: str, attraction_map: str) -> dict:
    env = {**os.environ, "PYTHONPATH": tree}
    command = [sys.executable, __file__, "--child", path, what, attraction_map]
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _run_cli(tree: str, path: str) -> dict:
    """Wall and CPU seconds of ``python -m dtctl analyze <path> --json`` in a child (cold result cache), and the output's hash."""
    env = {**os.environ, "PYTHONPATH": tree, "DTCTL_NO_DISK_CACHE": "1"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    # cwd = the tree: `python -m` puts the working directory ahead of PYTHONPATH
    done = subprocess.run([sys.executable, "-m", "dtctl", "analyze", path, "--json"], env=env, cwd=tree, capture_output=True, check=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall": wall, "cpu": cpu, "outcome": "sha256 " + hashlib.sha256(done.stdout).hexdigest()[:16]}


def cli_rows(old_tree: str, new_tree: str, rows) -> None:
    """The ``dtctl analyze --json`` rows (wall and CPU of the whole command), the trees alternating."""
    for name, path, _ in rows:
        old, new = _run_cli(old_tree, path), _run_cli(new_tree, path)
        same = "yes" if old["outcome"] == new["outcome"] else f"NO: {old['outcome']} / {new['outcome']}"
        for what in ("wall", "cpu"):
            print(f"| {name} | `dtctl analyze --json` ({'wall' if what == 'wall' else 'CPU'} s, cold cache) | {old[what]:.2f} | {new[what]:.2f} | "
                  f"{old[what] / new[what]:.1f}x | {same if what == 'wall' else ''} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", help="the old tree (e.g. /work/main); required")
    parser.add_argument("--new", default=str(ROOT), help="this tree (default: the script's)")
    parser.add_argument("--no-inside", action="store_true", help="skip the certified case at T = 0.5 ms")
    parser.add_argument("--cli-only", action="store_true", help="only the `dtctl analyze --json` rows of the shipped cases")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    if not args.old:
        parser.error("--old is required")
    rows = [(name, str(ROOT / rel), kind) for name, rel, kind in ROWS]
    if args.cli_only:
        print("| case | measured | old | new | old / new | same outcome |")
        print("| --- | --- | ---: | ---: | ---: | --- |")
        cli_rows(args.old, args.new, rows)
        return
    with tempfile.TemporaryDirectory() as tmp:
        if not args.no_inside:
            sys.path.insert(0, args.new)
            from dtctl.models.arm import arm_case_yaml

            inside = Path(tmp) / "arm2-flexible-0.5ms.yaml"
            inside.write_text(arm_case_yaml(links=2, flexible=1, period=0.0005, name="arm2-flexible-fast"))
            rows.append(("arm2-flexible, T = 0.5 ms", str(inside), "zero-dynamics"))
        print("| case | measured | old CPU s | new CPU s | old / new | same outcome |")
        print("| --- | --- | ---: | ---: | ---: | --- |")
        for name, path, kind in rows:
            for what in ("analyze", "attraction"):
                old = _run(args.old, path, what, kind)
                new = _run(args.new, path, what, kind)
                same = "yes" if old["outcome"] == new["outcome"] else f"NO: {old['outcome']} / {new['outcome']}"
                label = "analyze" if what == "analyze" else f"analyze --attraction ({kind})"
                if what == "analyze":
                    print(f"| {name} | load_case | {old['load']:.2f} | {new['load']:.2f} | {old['load'] / new['load']:.1f}x | |", flush=True)
                print(f"| {name} | {label} | {old['analyze']:.2f} | {new['analyze']:.2f} | {old['analyze'] / new['analyze']:.1f}x | {same} |",
                      flush=True)
                if what == "attraction":
                    print(f"|  | outcome | {new['outcome'][:70]} | | | |", flush=True)
        cli_rows(args.old, args.new, [row for row in rows if row[0] in {name for name, _, _ in ROWS}])


if __name__ == "__main__":
    main()

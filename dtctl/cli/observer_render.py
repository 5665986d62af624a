"""The ``observer_loops`` section of ``dtctl analyze`` as a rich table (issue 15)."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table


def _eigenvalues(pairs: list) -> str:
    return ", ".join("not finite" if pair is None else (f"{pair[0]:.4g}{pair[1]:+.3g}j" if abs(pair[1]) > 1e-6 else f"{pair[0]:.4g}") for pair in pairs)


def _value(number, spec: str) -> str:
    return "not finite" if number is None else format(number, spec)


def _interval(interval: dict) -> str:
    if not interval["contains_default"]:
        return "value not stable"
    lower = "-inf" if interval["lower"] is None else f"{interval['lower']:.6g}"
    upper = "+inf" if interval["upper"] is None else f"{interval['upper']:.6g}"
    return f"[{lower}, {upper}]"


def render_observer_loops(entries: list, console: Console) -> None:
    """Print the observer loop at rest of each observer scenario.

    Parameters
    ----------
    entries : list of dict
        ``observer_loops`` of ``dtctl analyze --json`` (:func:`dtctl.observe.case_loops.case_observer_loops`).
    console : rich.console.Console
    """
    table = Table(title="Observer loop at rest (law + observer + plant, linearized; theta-hat(0) / true values)", show_lines=True)
    for column in ("scenario", "observer, gain", "radius", "exact-state loop", "observer error eig(A - K C A)", "separation mismatch", "verdict"):
        table.add_column(column)
    for entry in entries:
        start, true = entry["loop"], entry["loop_true"]
        extra = f"\n(+{entry['parameter_eigenvalues_at_one']} at 1: theta frozen)" if entry["parameter_eigenvalues_at_one"] else ""
        table.add_row(
            entry["scenario"],
            f"{entry['observer']}, {entry['gain']}" + (f"\nmeasured {', '.join(entry['measured'])}" if entry["measured"] else "") + extra,
            f"{_value(start['radius'], '.6g')} / {_value(true['radius'], '.6g')}",
            _eigenvalues(start["eigenvalues"]["exact_state"]),
            _eigenvalues(start["eigenvalues"]["observer_error"]),
            f"{_value(start['separation_mismatch'], '.2e')} / {_value(true['separation_mismatch'], '.2e')}",
            "stable" if entry["stable"] else "[bold red]unstable[/]",
        )
    console.print(table)
    for entry in entries:
        for symbol, checks in (entry.get("intervals") or {}).items():
            for where, check in checks.items():
                verdict = "intact" if check["intact"] else "[bold red]not intact[/]"
                console.print(f"{entry['scenario']} ({'theta-hat(0)' if where == 'start' else 'true values'}): {symbol} stable in "
                              f"{_interval(check['plain'])} with exact states; observer error (gain fixed) stable in {_interval(check['observer_error'])}: "
                              f"{verdict}; the observer loop in {_interval(check['observer'])}")

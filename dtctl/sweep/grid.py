"""Grid axes of a sweep and the cells they span.

An axis is written ``NAME=START:STOP:COUNT`` (COUNT evenly spaced values,
both ends included, as ``numpy.linspace``) or ``NAME=A,B,C`` (a list; a single
value fixes the quantity for the whole sweep).  The cells are the Cartesian
product of the axes, the last axis varying fastest (C order), numbered
0, 1, ... in that order.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from dtctl.errors import CaseError, CaseIssue

MAX_AXIS_VALUES = 1_000_000
"""Largest COUNT of one axis."""

MAX_CELLS = 20_000_000
"""Largest number of cells of one sweep (the table would no longer fit comfortably in memory)."""

AXIS_NAME = re.compile(r"^(?:[A-Za-z][A-Za-z0-9_]*\.)?[A-Za-z][A-Za-z0-9_]*$")
"""``name`` or ``prefix.name``, e.g. ``beta1``, ``x0.x1``, ``reference.scale``."""


class SweepInputError(CaseError):
    """Bad sweep input (a grid, a sweep file, an axis name): exit status 2 at the CLI.

    Parameters
    ----------
    source : str
        Where the input came from, e.g. ``"--grid beta1=1:2"`` or a sweep file's path.
    issues : list of CaseIssue
    """

    def render(self) -> str:
        """The source, then one line per issue."""
        lines = [f"{self.file}: invalid sweep input"]
        lines += [f"  {issue.render()}" for issue in self.issues]
        return "\n".join(lines)


@dataclass(frozen=True)
class Axis:
    """One grid axis.

    Attributes
    ----------
    name : str
        The swept quantity (see :mod:`dtctl.sweep.axes`).
    values : tuple of float
        The grid values, in order.
    """

    name: str
    values: tuple

    @property
    def array(self) -> np.ndarray:
        """The values as a float array, shape (len(values),)."""
        return np.asarray(self.values, dtype=float)

    def __len__(self) -> int:
        return len(self.values)

    def to_dict(self) -> dict:
        """``{"name": ..., "values": [...]}``."""
        return {"name": self.name, "values": [float(v) for v in self.values]}


def _number(text: str, source: str, path: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SweepInputError(source, [CaseIssue(path, f"'{text.strip()}' is not a number")]) from None
    if not math.isfinite(value):
        raise SweepInputError(source, [CaseIssue(path, f"'{text.strip()}' is not a finite number")])
    return value


def axis_from_values(name: str, values, source: str = "--grid") -> Axis:
    """An axis from a name and a list of numbers, checked.

    Parameters
    ----------
    name : str
    values : sequence of float
        At least one, finite, no repeats.
    source : str
        Named in the error message.

    Returns
    -------
    Axis

    Raises
    ------
    SweepInputError
        For a bad name, an empty list, a non-finite or repeated value.
    """
    if not isinstance(name, str) or not AXIS_NAME.match(name):
        raise SweepInputError(source, [CaseIssue("", f"'{name}' is not an axis name (expected NAME or PREFIX.NAME, e.g. beta1, x0.x1, initial.ML)")])
    checked = []
    for i, value in enumerate(values):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise SweepInputError(source, [CaseIssue(f"{name}[{i}]", f"expected a number, found {value!r}")])
        if not math.isfinite(float(value)):
            raise SweepInputError(source, [CaseIssue(f"{name}[{i}]", f"{value} is not a finite number")])
        checked.append(float(value))
    if not checked:
        raise SweepInputError(source, [CaseIssue(name, "an axis needs at least one value")])
    if len(set(checked)) != len(checked):
        repeated = sorted({v for v in checked if checked.count(v) > 1})
        raise SweepInputError(source, [CaseIssue(name, f"repeated values {repeated}: every value of an axis must be distinct")])
    if len(checked) > MAX_AXIS_VALUES:
        raise SweepInputError(source, [CaseIssue(name, f"{len(checked)} values; an axis is limited to {MAX_AXIS_VALUES}")])
    return Axis(name, tuple(checked))


def parse_values(name: str, text: str, source: str) -> Axis:
    """The axis ``name`` from the text after ``=``: ``START:STOP:COUNT`` or ``A,B,C``.

    Parameters
    ----------
    name : str
    text : str
    source : str
        Named in the error message.

    Returns
    -------
    Axis

    Raises
    ------
    SweepInputError
    """
    text = text.strip()
    if not text:
        raise SweepInputError(source, [CaseIssue(name, "no values after '=' (expected START:STOP:COUNT or A,B,C)")])
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise SweepInputError(source, [CaseIssue(name, f"'{text}' has {len(parts)} fields; a range is START:STOP:COUNT")])
        start = _number(parts[0], source, name)
        stop = _number(parts[1], source, name)
        count_text = parts[2].strip()
        if not re.fullmatch(r"[0-9]+", count_text):
            raise SweepInputError(source, [CaseIssue(name, f"COUNT '{count_text}' must be a whole number >= 2")])
        if len(count_text) > 12:  # int() of thousands of digits raises ValueError
            raise SweepInputError(source, [CaseIssue(name, f"COUNT of {len(count_text)} digits; an axis is limited to {MAX_AXIS_VALUES}")])
        count = int(count_text)
        if count < 2:
            raise SweepInputError(source, [CaseIssue(name, f"COUNT {count} must be >= 2 (give a single value as NAME=VALUE)")])
        if count > MAX_AXIS_VALUES:
            raise SweepInputError(source, [CaseIssue(name, f"COUNT {count}; an axis is limited to {MAX_AXIS_VALUES}")])
        if start == stop:
            raise SweepInputError(source, [CaseIssue(name, f"START and STOP are both {start}: the values would repeat")])
        return axis_from_values(name, np.linspace(start, stop, count).tolist(), source)
    values = [_number(part, source, name) for part in text.split(",")]
    return axis_from_values(name, values, source)


def parse_grid(text: str) -> Axis:
    """Parse one ``--grid`` option, ``NAME=START:STOP:COUNT`` or ``NAME=A,B,C``.

    Parameters
    ----------
    text : str

    Returns
    -------
    Axis

    Raises
    ------
    SweepInputError
        Naming the option and what was expected.

    Examples
    --------
    >>> parse_grid("beta1=0.5:1.5:3").values
    (0.5, 1.0, 1.5)
    >>> parse_grid("x0.x1=0,0.5").values
    (0.0, 0.5)
    """
    source = f"--grid {text}"
    if "=" not in text:
        raise SweepInputError(source, [CaseIssue("", "expected NAME=START:STOP:COUNT or NAME=A,B,C")])
    name, values = text.split("=", 1)
    name = name.strip()
    if not AXIS_NAME.match(name):
        raise SweepInputError(source, [CaseIssue("", f"'{name}' is not an axis name (expected NAME or PREFIX.NAME, e.g. beta1, x0.x1, initial.ML)")])
    return parse_values(name, values, source)


def check_axes(axes, source: str = "--grid") -> tuple:
    """Check a list of axes: at least one, distinct names, not too many cells.

    Parameters
    ----------
    axes : sequence of Axis
    source : str

    Returns
    -------
    tuple of Axis

    Raises
    ------
    SweepInputError
    """
    axes = tuple(axes)
    if not axes:
        raise SweepInputError(source, [CaseIssue("", "a sweep needs at least one grid axis (--grid NAME=START:STOP:COUNT)")])
    names = [a.name for a in axes]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise SweepInputError(source, [CaseIssue("", f"axis {', '.join(repeated)} given more than once")])
    cells = math.prod(len(a) for a in axes)
    if cells > MAX_CELLS:
        raise SweepInputError(source, [CaseIssue("", f"{cells} cells; a sweep is limited to {MAX_CELLS}")])
    return axes


def cell_count(axes) -> int:
    """Number of cells of the grid spanned by ``axes``."""
    return math.prod(len(a) for a in axes)


def cell_values(axes, cells=None) -> np.ndarray:
    """The axis values of cells, shape (C, A): cell i of the C-ordered product.

    Parameters
    ----------
    axes : sequence of Axis
    cells : ndarray of int, shape (C,), optional
        Cell numbers (default: every cell).

    Returns
    -------
    ndarray, shape (C, len(axes))
    """
    shape = tuple(len(a) for a in axes)
    if cells is None:
        cells = np.arange(math.prod(shape))
    index = np.unravel_index(np.asarray(cells, dtype=np.int64), shape)
    return np.stack([axis.array[i] for axis, i in zip(axes, index)], axis=1) if axes else np.zeros((len(cells), 0))

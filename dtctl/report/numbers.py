"""Numbers rounded to their meaning, for reports and tables.

A float computed as 0.8 * 0.8 prints as ``0.6400000000000001``; nobody means
that. :func:`format_number` first drops the last bits of float noise (it keeps
12 significant digits, far more than any quantity here is known to), then
writes the shortest text of what remains, or ``digits`` significant digits for
a measured figure.
"""

from __future__ import annotations

import math

NOISE_DIGITS = 12
"""Significant digits kept before printing: float noise sits in the 16th-17th."""


def clean(value: float) -> float:
    """``value`` without its float noise (12 significant digits).

    Parameters
    ----------
    value : float

    Returns
    -------
    float
    """
    if not math.isfinite(value) or value == 0:
        return value
    return float(f"{value:.{NOISE_DIGITS}g}")


def format_number(value, digits: int | None = None) -> str:
    """Text of a number, a boolean, None, a complex number or a (nested) list of them.

    Parameters
    ----------
    value : object
        ``None`` gives ``-``; booleans ``yes``/``no``; strings pass through.
    digits : int, optional
        Significant digits (a measured figure: 4 is the report's default for
        metrics); None writes the shortest text of the noise-free value (a
        parameter value from a case file comes back as it was written).

    Returns
    -------
    str
    """
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_number(v, digits) for v in value) + "]"
    if isinstance(value, complex):
        if value.imag == 0:
            return format_number(value.real, digits)
        sign = "+" if value.imag >= 0 else "-"
        return f"{format_number(value.real, digits)} {sign} {format_number(abs(value.imag), digits)}j"
    if isinstance(value, int):
        return str(value)
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(number):
        return "-"
    if math.isinf(number):
        return "inf" if number > 0 else "-inf"
    number = clean(number)
    if digits is None:
        if number.is_integer() and abs(number) < 1e15:
            return str(int(number))
        return repr(number)
    text = f"{number:.{digits}g}"
    if "e" in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}e{int(exponent)}"
    return text

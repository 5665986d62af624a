"""Reference trajectories ``y_m(k)`` for the closed-loop simulations.

Three kinds, as in CASE_FORMAT.md (``reference:`` block; :func:`make_reference`
reads any object with the attributes of :class:`ReferenceBlock`, e.g. the case
schema's ``ReferenceSpec``: ``sim/`` does not import the case layer):

``sines``
    ``y_m(k) = sum_i A_i sin(2 pi k / N_i + phi_i)``, periods ``N_i`` in
    samples.
``quintic``
    Rest-to-rest fifth-order moves starting from ``y_m = 0`` at ``t = 0``.
    A move ``{to, duration}`` goes from the current value ``y0`` to ``to``
    along ``y0 + (to - y0) p(s)``, ``p(s) = 10 s^3 - 15 s^4 + 6 s^5``,
    ``s = (t - t0) / duration`` in ``[0, 1]``; ``p`` has zero first and second
    derivatives at both ends.  ``{hold: h}`` keeps the value for ``h``
    seconds.
``steps``
    ``{to, duration}`` holds the value ``to`` on ``[t0, t0 + duration)``;
    ``{hold: h}`` keeps the previous value (``0`` before any step).

Times of ``quintic`` and ``steps`` are seconds, ``t = k T`` with the sampling
period ``T``; after the last segment the final value is held forever, and a
negative ``k`` gives the value at ``k = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol, Sequence

import numpy as np

__all__ = ["Reference", "ReferenceBlock", "Segment", "SineComponent", "make_reference", "quintic_blend"]


class ReferenceBlock(Protocol):
    """What :func:`make_reference` reads of a ``reference:`` block (the case schema's ``ReferenceSpec`` has it).

    Attributes
    ----------
    type : {"sines", "quintic", "steps"}
    terms : sequence
        ``sines``: items with ``amplitude``, ``period``, ``phase``.
    segments : sequence
        ``quintic``/``steps``: items with ``to``, ``duration``, ``hold`` (None when absent).
    period_unit : {"samples", "seconds"}, optional
        Of the ``sines`` periods (default samples).
    scale : float, optional
    plus : sequence of ReferenceBlock, optional
    """

    type: str
    terms: Sequence
    segments: Sequence

_SNAP = 1e-9
"""A segment boundary ``t_b / T`` within this relative distance of an integer is
that integer, so that ``k = t_b / T`` falls exactly on the boundary despite the
rounding of decimal periods (``0.3 / 0.1 = 2.9999999999999996``)."""


@dataclass(frozen=True)
class SineComponent:
    """One term ``amplitude * sin(2 pi k / period + phase)``.

    Attributes
    ----------
    amplitude : float
        Amplitude (output units).
    period : float
        Period in samples, ``> 0`` (need not be an integer).
    phase : float
        Phase in radians.
    """

    amplitude: float
    period: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.amplitude, self.period, self.phase)):
            raise ValueError(f"sine term values must be finite, got {self}")
        if self.period <= 0:
            raise ValueError(f"a sine period must be positive (samples), got {self.period}")


@dataclass(frozen=True)
class Segment:
    """One segment of a ``quintic`` or ``steps`` reference.

    Attributes
    ----------
    duration : float
        Length in seconds, ``> 0``.
    to : float or None
        Target value of a move (``quintic``) or value of a step (``steps``);
        ``None`` for a hold segment.
    """

    duration: float
    to: float | None = None

    def __post_init__(self) -> None:
        if not math.isfinite(self.duration) or self.duration <= 0:
            raise ValueError(f"a segment duration must be positive and finite (seconds), got {self.duration}")
        if self.to is not None and not math.isfinite(self.to):
            raise ValueError(f"a segment target must be finite, got {self.to}")

    @property
    def is_hold(self) -> bool:
        """``True`` for a ``{hold: h}`` segment."""
        return self.to is None


def quintic_blend(s: np.ndarray) -> np.ndarray:
    """The rest-to-rest blend ``p(s) = 10 s^3 - 15 s^4 + 6 s^5`` on ``[0, 1]``.

    Parameters
    ----------
    s : ndarray, any shape
        Normalized time; values outside ``[0, 1]`` are clipped.

    Returns
    -------
    ndarray, same shape as ``s``, float64
        ``p(clip(s, 0, 1))``: ``0`` at ``s <= 0``, exactly ``1`` at ``s >= 1``.
    """
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


def _to_samples(time: float, period: float) -> float:
    """Position of ``time`` seconds in samples, snapped to an integer when within rounding.

    Parameters
    ----------
    time : float
        Seconds, ``>= 0``.
    period : float
        Sampling period ``T`` in seconds, ``> 0``.

    Returns
    -------
    float
        ``time / period``, or the nearest integer if it is within ``_SNAP``
        (relative) of it.
    """
    position = time / period
    nearest = round(position)
    if abs(position - nearest) <= _SNAP * max(1.0, abs(position)):
        return float(nearest)
    return position


@dataclass(frozen=True)
class _Piece:
    """A segment resolved to sample positions: ``[start, stop)`` and its end values."""

    start: float
    stop: float
    y_from: float
    y_to: float
    shape: Literal["quintic", "step", "hold"]

    def evaluate(self, k: np.ndarray) -> np.ndarray:
        """Value of this piece at samples ``k >= start`` (clipped beyond ``stop``).

        Parameters
        ----------
        k : ndarray, any shape, float64
            Sample indices.

        Returns
        -------
        ndarray, same shape as ``k``
        """
        if self.shape == "quintic":
            p = quintic_blend((k - self.start) / (self.stop - self.start))
            return self.y_from * (1.0 - p) + self.y_to * p  # exact at p = 0 and p = 1
        value = self.y_to if self.shape == "step" else self.y_from
        return np.full(k.shape, value, dtype=float)


def _resolve(kind: str, segments: tuple[Segment, ...], period: float) -> tuple[_Piece, ...]:
    """Chain the segments from ``y_m = 0`` at ``t = 0`` into sample-position pieces.

    Parameters
    ----------
    kind : {"quintic", "steps"}
        How moving segments are shaped.
    segments : tuple of Segment
        In order.
    period : float
        Sampling period ``T`` (s).

    Returns
    -------
    tuple of _Piece, same length as ``segments``
    """
    pieces = []
    time, value = 0.0, 0.0
    for segment in segments:
        end = time + segment.duration
        start_k, stop_k = _to_samples(time, period), _to_samples(end, period)
        if segment.is_hold:
            pieces.append(_Piece(start_k, stop_k, value, value, "hold"))
        else:
            target = float(segment.to)
            pieces.append(_Piece(start_k, stop_k, value, target, "quintic" if kind == "quintic" else "step"))
            value = target
        time = end
    return tuple(pieces)


def _fmt(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Reference:
    """A reference trajectory ``y_m(k)``.

    Build it with :func:`make_reference` from a case file's ``reference:``
    block, or directly.

    Attributes
    ----------
    kind : {"sines", "quintic", "steps"}
        The trajectory family.
    period : float
        Sampling period ``T`` in seconds (``t = k T``); unused by ``sines``.
    terms : tuple of SineComponent
        The terms of a ``sines`` reference (empty otherwise).
    segments : tuple of Segment
        The segments of a ``quintic`` or ``steps`` reference (empty otherwise).
    """

    kind: Literal["sines", "quintic", "steps"]
    period: float
    terms: tuple[SineComponent, ...] = ()
    segments: tuple[Segment, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in ("sines", "quintic", "steps"):
            raise ValueError(f"unknown reference kind {self.kind!r} (expected sines, quintic or steps)")
        if not math.isfinite(self.period) or self.period <= 0:
            raise ValueError(f"the sampling period must be positive and finite, got {self.period}")
        if self.kind == "sines" and (not self.terms or self.segments):
            raise ValueError("a 'sines' reference needs terms and no segments")
        if self.kind != "sines" and (not self.segments or self.terms):
            raise ValueError(f"a {self.kind!r} reference needs segments and no terms")

    @property
    def end_time(self) -> float | None:
        """Seconds after which the value stays constant (``None`` for ``sines``)."""
        if self.kind == "sines":
            return None
        return float(math.fsum(segment.duration for segment in self.segments))

    def values(self, k) -> np.ndarray:
        """Evaluate ``y_m(k)``.

        Parameters
        ----------
        k : array_like of int, any shape
            Sample indices; ``k < 0`` gives the value at ``k = 0``, ``k`` past
            the last segment gives the final value.

        Returns
        -------
        ndarray, same shape as ``k``, float64
            ``y_m(k)``.

        Raises
        ------
        TypeError
            If ``k`` is not of an integer dtype.
        """
        samples = np.asarray(k)
        if not np.issubdtype(samples.dtype, np.integer):
            raise TypeError(f"sample indices must be integers, got dtype {samples.dtype}")
        samples = np.maximum(samples, 0).astype(float)
        if self.kind == "sines":
            return _sines(samples, self.terms)
        result = np.zeros(samples.shape, dtype=float)
        for piece in _resolve(self.kind, self.segments, self.period):
            result = np.where(samples >= piece.start, piece.evaluate(samples), result)
        return result

    def describe(self) -> str:
        """One line for tables, e.g. ``"quintic: -> 1 in 2 s, hold 1 s"``."""
        if self.kind == "sines":
            parts = []
            for term in self.terms:
                phase = f" {'+' if term.phase >= 0 else '-'} {_fmt(abs(term.phase))}" if term.phase else ""
                parts.append(f"{_fmt(term.amplitude)} sin(2 pi k/{_fmt(term.period)}{phase})")
            return "sines: " + " + ".join(parts)
        parts = []
        for segment in self.segments:
            if segment.is_hold:
                parts.append(f"hold {_fmt(segment.duration)} s")
            elif self.kind == "quintic":
                parts.append(f"-> {_fmt(segment.to)} in {_fmt(segment.duration)} s")
            else:
                parts.append(f"{_fmt(segment.to)} for {_fmt(segment.duration)} s")
        return f"{self.kind}: " + ", ".join(parts) + f" (T = {_fmt(self.period)} s)"


def _sines(samples: np.ndarray, terms: tuple[SineComponent, ...]) -> np.ndarray:
    """``sum_i A_i sin(2 pi k / N_i + phi_i)``, with ``k`` reduced modulo ``N_i`` exactly.

    Parameters
    ----------
    samples : ndarray, any shape, float64
        Non-negative sample indices.
    terms : tuple of SineComponent, length m

    Returns
    -------
    ndarray, same shape as ``samples``

    Notes
    -----
    ``fmod(k, N)`` is exact in floating point, so the angle stays in
    ``[0, 2 pi) + phase`` and its rounding does not grow with ``k``.
    """
    amplitude = np.array([t.amplitude for t in terms])
    period = np.array([t.period for t in terms])
    phase = np.array([t.phase for t in terms])
    reduced = np.fmod(samples[..., None], period)
    return np.sum(amplitude * np.sin(2.0 * np.pi * (reduced / period) + phase), axis=-1)


def make_reference(spec: ReferenceBlock, period: float) -> Reference:
    """Build the reference described by a case file's ``reference:`` block.

    Parameters
    ----------
    spec : ReferenceBlock
        The validated block (``type`` with ``terms`` or ``segments``), e.g.
        a ``dtctl.case.schema.ReferenceSpec``.
    period : float
        Sampling period ``T`` in seconds (``t = k T`` for ``quintic`` and
        ``steps``).

    Returns
    -------
    Reference

    Raises
    ------
    ValueError
        If ``period`` is not positive and finite.
    """
    period = float(period)
    if spec.type == "sines":
        # period_unit: seconds -> samples at this run's T (issue 11); samples (the default) as written
        per = period if getattr(spec, "period_unit", "samples") == "seconds" else 1.0
        terms = tuple(SineComponent(float(t.amplitude), float(t.period) / per, float(t.phase)) for t in spec.terms)
        base = Reference("sines", period, terms=terms)
    else:
        segments = tuple(
            Segment(float(s.hold)) if s.hold is not None else Segment(float(s.duration), float(s.to))
            for s in spec.segments
        )
        base = Reference(spec.type, period, segments=segments)
    scale = float(getattr(spec, "scale", 1.0))
    plus = tuple(make_reference(part, period) for part in getattr(spec, "plus", ()) or ())
    if scale == 1.0 and not plus:
        return base
    return CombinedReference(base, plus, scale)


@dataclass(frozen=True)
class CombinedReference:
    """``scale * (base + sum(plus))``: e.g. the quintic + step references of Figures 4.10-4.13.

    Attributes
    ----------
    base : Reference
    plus : tuple of Reference or CombinedReference
    scale : float
    """

    base: Reference
    plus: tuple = ()
    scale: float = 1.0

    def values(self, k) -> np.ndarray:
        """Evaluate ``y_m(k)`` (same shape as ``k``)."""
        total = self.base.values(k)
        for part in self.plus:
            total = total + part.values(k)
        return self.scale * total

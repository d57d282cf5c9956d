"""Membership degrees in numpy, for the checker's questions about supports.

"Which part of the universe does no term cover?", "can `x is a and x is b` ever be true?" need
membership values at sample points, without torch (the checker runs before any compilation).
The formulas are fuzzylite's (pyfuzzylite 8, `fuzzylite/term.py`); only Mamdani shapes are
here: constant, linear and function terms are consequents and have no support to speak of.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fuzzc import ir

Array = NDArray[np.float64]

# Degrees at or below this count as "no membership" (a Gaussian never reaches 0 exactly).
NEGLIGIBLE = 1e-9


def _sigmoid(x: Array, inflection: float, slope: float) -> Array:
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + np.exp(-slope * (x - inflection)))


def _s_shape(x: Array, start: float, end: float) -> Array:
    mid = (start + end) / 2
    span = end - start
    rising = np.where(x <= mid, 2 * ((x - start) / span) ** 2, 1 - 2 * ((x - end) / span) ** 2)
    return np.where(x <= start, 0.0, np.where(x >= end, 1.0, rising))


def _ramp(x: Array, start: float, end: float) -> Array:
    if start == end:
        return np.zeros_like(x)
    ramp = (x - start) / (end - start)
    return np.clip(ramp, 0.0, 1.0)


def _arc(x: Array, start: float, end: float) -> Array:
    # A quarter circle from (start, 0) to (end, 1); zero before start, one after end.
    r = end - start
    if r == 0:
        return np.zeros_like(x)
    inside = (x - start) / r
    circle = np.sqrt(np.clip(1 - (1 - np.clip(inside, 0, 1)) ** 2, 0, 1))
    return np.where(inside <= 0, 0.0, np.where(inside >= 1, 1.0, circle))


def _concave(x: Array, i: float, e: float) -> Array:
    with np.errstate(divide="ignore", invalid="ignore"):
        increasing = (i <= e) & (x < e)
        decreasing = (i >= e) & (x > e)
        return np.where(
            increasing,
            (e - i) / (2 * e - i - x),
            np.where(decreasing, (i - e) / (i - 2 * e + x), 1.0),
        )


def _shape(kind: str, p: tuple[float, ...], x: Array) -> Array:  # noqa: C901 - one case per kind
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if kind == "triangle":
            a, b, c = p
            left = np.where(b > a, (x - a) / (b - a), 1.0)
            right = np.where(c > b, (c - x) / (c - b), 1.0)
            y = np.where(x < b, left, right)
            return np.where((x < a) | (x > c), 0.0, np.clip(y, 0, 1))
        if kind in ("trapezoid", "pi_shape"):
            a, b, c, d = p
            if kind == "pi_shape":
                return _s_shape(x, a, b) * (1 - _s_shape(x, c, d))
            left = np.where(b > a, (x - a) / (b - a), 1.0)
            right = np.where(d > c, (d - x) / (d - c), 1.0)
            y = np.where(x < b, left, np.where(x > c, right, 1.0))
            return np.where((x < a) | (x > d), 0.0, np.clip(y, 0, 1))
        if kind == "rectangle":
            return np.where((x >= p[0]) & (x <= p[1]), 1.0, 0.0)
        if kind == "gaussian":
            return np.exp(-((x - p[0]) ** 2) / (2 * p[1] ** 2))
        if kind == "gaussian_product":
            a = np.where(x < p[0], np.exp(-((x - p[0]) ** 2) / (2 * p[1] ** 2)), 1.0)
            b = np.where(x > p[2], np.exp(-((x - p[2]) ** 2) / (2 * p[3] ** 2)), 1.0)
            return a * b
        if kind == "bell":
            return 1.0 / (1.0 + np.abs((x - p[0]) / p[1]) ** (2 * p[2]))
        if kind == "sigmoid":
            return _sigmoid(x, p[0], p[1])
        if kind == "sigmoid_difference":
            return np.abs(_sigmoid(x, p[0], p[1]) - _sigmoid(x, p[3], p[2]))
        if kind == "sigmoid_product":
            return _sigmoid(x, p[0], p[1]) * _sigmoid(x, p[3], p[2])
        if kind == "s_shape":
            return _s_shape(x, p[0], p[1])
        if kind == "z_shape":
            return 1 - _s_shape(x, p[0], p[1])
        if kind == "ramp":
            return _ramp(x, p[0], p[1])
        if kind == "cosine":
            c, w = p
            inside = (x >= c - w / 2) & (x <= c + w / 2)
            return np.where(inside, 0.5 * (1 + np.cos(2 / w * np.pi * (x - c))), 0.0)
        if kind == "concave":
            return _concave(x, p[0], p[1])
        if kind == "spike":
            return np.exp(-np.abs(10 / p[1] * (x - p[0])))
        if kind == "binary":
            start, direction = p
            right = (direction > start) & (x >= start)
            left = (direction < start) & (x <= start)
            return np.where(right | left, 1.0, 0.0)
        if kind == "arc":
            return _arc(x, p[0], p[1])
        if kind == "semi_ellipse":
            s, e = min(p), max(p)
            r = (e - s) / 2
            inside = (x >= s) & (x <= e)
            return np.where(inside, np.sqrt(np.clip(r**2 - (x - s - r) ** 2, 0, None)) / r, 0.0)
        if kind == "discrete":
            return np.interp(x, np.asarray(p[0::2]), np.asarray(p[1::2]))
    raise KeyError(kind)


def membership(term: ir.Term, x: Array) -> Array | None:
    """Degrees of `term` at `x`, or None for consequent-only kinds (constant, linear, function)."""
    if term.kind in ("constant", "linear", "function"):
        return None
    y = _shape(term.kind, term.params, x) * term.height
    return np.nan_to_num(y, nan=0.0, posinf=1.0, neginf=0.0)


def knots(term: ir.Term) -> tuple[float, ...]:
    """Points where a term's membership changes behaviour (where a gap can start or end)."""
    if term.kind in ("triangle", "trapezoid", "rectangle", "pi_shape", "s_shape", "z_shape"):
        return term.params
    if term.kind in ("ramp", "arc", "semi_ellipse", "concave"):
        return term.params
    if term.kind == "cosine":
        c, w = term.params
        return (c - w / 2, c, c + w / 2)
    if term.kind == "discrete":
        return term.params[0::2]
    if term.kind == "binary":
        return term.params[:1]
    return ()


def samples(variable: ir.InputVariable | ir.OutputVariable, count: int = 2001) -> Array:
    """Evenly spaced points of the universe plus every term's knots inside it."""
    lo, hi = variable.minimum, variable.maximum
    points = [np.linspace(lo, hi, count)]
    for term in variable.terms:
        inside = [k for k in knots(term) if lo <= k <= hi]
        if inside:
            points.append(np.asarray(inside, dtype=float))
    return np.unique(np.concatenate(points))


def uncovered(x: Array, degree: Array) -> list[tuple[float, float]]:
    """Intervals of `x` (wider than a point) where `degree` is negligible."""
    empty = degree <= NEGLIGIBLE
    gaps: list[tuple[float, float]] = []
    if not empty.any():
        return gaps
    edges = np.flatnonzero(np.diff(np.concatenate(([0], empty.astype(np.int8), [0]))))
    for start, stop in zip(edges[0::2], edges[1::2], strict=True):
        lo, hi = float(x[start]), float(x[stop - 1])
        if hi > lo:  # two terms meeting at a zero point leave no real gap
            gaps.append((lo, hi))
    return gaps

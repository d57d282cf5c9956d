"""Where a fuzzy set sits on its universe and how wide it is, from its parameters alone.

Used to keep sets interpretable while learning (order, width, inside the universe), to report how
sets moved (`fuzzc diff`) and to check a learned system before export. The formulas are plain
arithmetic, so they work on floats and on torch tensors alike (and keep gradients).

- centre: the middle of the set's core (where membership is highest); for shoulders (sigmoid,
  s/z shapes, ramps...) the crossover point.
- width: the full width at half membership (the length of the 0.5-cut) for sets with a bounded
  core; None for shoulders, which legitimately reach to one end of the universe, and for
  consequents without a place on the universe (linear, function).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

# Half-membership widths of the smooth kinds, as multiples of their spread parameter.
_GAUSSIAN_HALF = math.sqrt(2.0 * math.log(2.0))  # exp(-d^2 / 2 sigma^2) = 1/2 at d = 1.1774 sigma
_SPIKE_HALF = math.log(2.0) / 10.0  # exp(-|10 d / width|) = 1/2

SHOULDERS = frozenset({"sigmoid", "s_shape", "z_shape", "ramp", "concave", "binary", "arc"})
PLACELESS = frozenset({"linear", "function"})


def centre(kind: str, params: Sequence[Any]) -> Any | None:
    """The set's location on its universe, or None when it has none (linear, function)."""
    p = params
    match kind:
        case "triangle" | "bell" | "gaussian" | "cosine" | "spike" | "constant":
            return p[1] if kind == "triangle" else p[0]
        case "trapezoid" | "pi_shape":
            return (p[1] + p[2]) / 2
        case "gaussian_product":
            return (p[0] + p[2]) / 2
        case "sigmoid_difference" | "sigmoid_product":
            return (p[0] + p[3]) / 2
        case "rectangle" | "semi_ellipse" | "s_shape" | "z_shape" | "ramp" | "arc":
            return (p[0] + p[1]) / 2
        case "sigmoid" | "concave" | "binary":
            return p[0]
        case "discrete":
            xs, ys = p[0::2], p[1::2]
            mass = sum(ys)
            return sum(x * y for x, y in zip(xs, ys, strict=True)) / mass if mass else None
    return None


def width(kind: str, params: Sequence[Any]) -> Any | None:
    """Full width at half membership, or None for shoulders and placeless consequents."""
    p = params
    match kind:
        case "triangle":
            return (p[2] - p[0]) / 2
        case "trapezoid":
            return (p[2] - p[1]) + ((p[1] - p[0]) + (p[3] - p[2])) / 2
        case "rectangle":
            return p[1] - p[0]
        case "gaussian":
            return 2 * _GAUSSIAN_HALF * p[1]
        case "gaussian_product":
            return (p[2] - p[0]) + _GAUSSIAN_HALF * (p[1] + p[3])
        case "bell":
            return 2 * p[1]
        case "cosine":
            return p[1] / 2
        case "spike":
            return 2 * _SPIKE_HALF * p[1]
        case "pi_shape":
            return (p[2] + p[3]) / 2 - (p[0] + p[1]) / 2
        case "sigmoid_difference" | "sigmoid_product":
            return p[3] - p[0]
        case "semi_ellipse":
            return (p[1] - p[0]) * math.sqrt(3.0) / 2
    return None

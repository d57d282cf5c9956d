"""Sound interval arithmetic over fuzzc's exact semantics: memberships, norms and hedges.

Every function returns an interval that contains every value the compiler's exact mode
(`fuzzc.compiler.membership`, `fuzzc.compiler.norms`) can compute for inputs inside the given
intervals. A membership's range over [lo, hi] is found by evaluating the compiler's own formula
(in float64) at the ends and at the kind's breakpoints and their floating-point neighbours:
between breakpoints every supported kind is monotone, so its extremes lie among those points.
What this module cannot bound soundly raises `Unsupported` with the reason; callers turn it into
the verdict `unknown`, never into a bound.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from fuzzc import ir
from fuzzc.compiler.membership import membership
from fuzzc.compiler.norms import HEDGES, SNORMS, TNORMS

# Rounding in the compiler's float64 formulas can make a monotone piece step back by an ulp or
# two; degrees are widened by this much (values near 1 have ulps of 1e-16).
DEGREE_SLACK = 1e-12


class Unsupported(Exception):
    """A construct the verifier cannot bound soundly (yet): the verdict becomes `unknown`."""


class Interval(NamedTuple):
    lo: float
    hi: float

    @staticmethod
    def point(value: float) -> Interval:
        return Interval(value, value)

    def hull(self, other: Interval) -> Interval:
        return Interval(min(self.lo, other.lo), max(self.hi, other.hi))

    def scale(self, factor: float) -> Interval:
        a, b = self.lo * factor, self.hi * factor
        return Interval(min(a, b), max(a, b))

    def __add__(self, other: object) -> Interval:  # type: ignore[override]
        assert isinstance(other, Interval)
        return Interval(self.lo + other.lo, self.hi + other.hi)

    def times(self, other: Interval) -> Interval:
        products = [a * b for a in self for b in other]
        if any(math.isnan(p) for p in products):  # 0 * inf
            raise Unsupported("an unbounded product")
        return Interval(min(products), max(products))

    def clamp(self, lo: float, hi: float) -> Interval:
        return Interval(min(max(self.lo, lo), hi), min(max(self.hi, lo), hi))

    def widen(self, slack: float) -> Interval:
        return Interval(self.lo - slack, self.hi + slack)

    @property
    def width(self) -> float:
        return self.hi - self.lo


def hull(intervals: list[Interval]) -> Interval:
    return Interval(min(i.lo for i in intervals), max(i.hi for i in intervals))


def degree(interval: Interval) -> Interval:
    """A degree interval widened by the rounding slack, without crossing 0 from above."""
    lo = interval.lo - DEGREE_SLACK
    if interval.lo >= 0.0:
        lo = max(0.0, lo)
    return Interval(lo, interval.hi + DEGREE_SLACK)


# ------------------------------------------------------------------------------ memberships


def _breakpoints(term: ir.Term) -> list[float] | None:
    """Where a term's formula may change direction or jump; None when it is not piecewise
    monotone between such points (then the caller bounds it another way)."""
    p = term.params
    kind = term.kind
    if kind in ("triangle", "trapezoid", "rectangle", "ramp", "binary", "s_shape", "z_shape"):
        points = list(p)
        if kind in ("s_shape", "z_shape"):
            points.append(0.5 * (p[0] + p[1]))
        return points
    if kind in ("gaussian", "bell", "spike"):
        return [p[0]]
    if kind == "sigmoid":
        return []
    if kind == "gaussian_product":
        ma, sa, mb, sb = p
        points = [ma, mb]
        if sa != 0 and sb != 0:
            wa, wb = 1 / sa**2, 1 / sb**2
            points.append((ma * wa + mb * wb) / (wa + wb))
        return points
    if kind == "cosine":
        c, w = p
        return [c - 0.5 * w, c, c + 0.5 * w]
    if kind in ("concave", "arc"):
        return list(p)
    if kind == "semi_ellipse":
        return [p[0], 0.5 * (p[0] + p[1]), p[1]]
    if kind == "discrete":
        return list(p[0::2])
    return None


_TENSORS: dict[ir.Term, tuple[list[torch.Tensor], torch.Tensor]] = {}


def _evaluate(term: ir.Term, points: list[float]) -> list[float]:
    if term not in _TENSORS:
        if len(_TENSORS) > 4096:
            _TENSORS.clear()
        _TENSORS[term] = (
            [torch.tensor(v, dtype=torch.float64) for v in term.params],
            torch.tensor(term.height, dtype=torch.float64),
        )
    params, height = _TENSORS[term]
    x = torch.tensor(points, dtype=torch.float64)
    return membership(term.kind, x, params, height).tolist()


def _candidates(lo: float, hi: float, breakpoints: list[float]) -> list[float]:
    points = {lo, hi}
    for b in breakpoints:
        if not math.isfinite(b):
            continue
        for c in (math.nextafter(b, -math.inf), b, math.nextafter(b, math.inf)):
            if lo <= c <= hi:
                points.add(c)
    return sorted(points)


def _sigmoid_range(x: Interval, inflection: float, slope: float) -> Interval:
    term = ir.Term("s", "sigmoid", (inflection, slope))
    a, b = _evaluate(term, [x.lo, x.hi])
    return Interval(min(a, b), max(a, b))


def membership_range(term: ir.Term, x: Interval) -> Interval:
    """The degrees a shaped term takes for inputs in `x` (finite ends), widened by the slack."""
    kind = term.kind
    if kind in ("sigmoid_difference", "sigmoid_product"):
        left, rising, falling, right = term.params
        a = _sigmoid_range(x, left, rising)
        b = _sigmoid_range(x, right, falling)
        if kind == "sigmoid_product":
            inner = a.times(b)
        else:
            diff = Interval(a.lo - b.hi, a.hi - b.lo)
            if diff.lo >= 0:
                inner = diff
            elif diff.hi <= 0:
                inner = Interval(-diff.hi, -diff.lo)
            else:
                inner = Interval(0.0, max(-diff.lo, diff.hi))
        return degree(inner.scale(term.height))
    if kind == "pi_shape":
        bl, tl, tr, br = term.params
        s = membership_range(ir.Term("s", "s_shape", (bl, tl)), x)
        z = membership_range(ir.Term("z", "z_shape", (tr, br)), x)
        return degree(s.times(z).scale(term.height))
    breakpoints = _breakpoints(term)
    if breakpoints is None:
        raise Unsupported(f"term kind {kind!r} (term {term.name!r})")
    values = _evaluate(term, _candidates(x.lo, x.hi, breakpoints))
    if any(math.isnan(v) for v in values):
        raise Unsupported(f"term {term.name!r} ({kind}) is undefined somewhere on the box")
    return degree(Interval(min(values), max(values)))


# ------------------------------------------------------------------------------ norms, hedges


# How far outside [0, 1] a degree interval may stray by accumulated slack and still count as a
# degree (its true values are in [0, 1]; only the widening put its ends outside).
UNIT_SLACK = 1e-9


def _in_unit(*intervals: Interval) -> bool:
    slack = UNIT_SLACK
    return all(-slack <= i.lo and i.hi <= 1.0 + slack for i in intervals)


# The common norms on Python floats: the same IEEE operations as the torch forms, far cheaper
# on one pair of numbers.
_PLAIN = {
    "minimum": min,
    "maximum": max,
    "algebraic_product": lambda a, b: a * b,
    "algebraic_sum": lambda a, b: a + b - (a * b),
    "unbounded_sum": lambda a, b: a + b,
    "bounded_sum": lambda a, b: min(1.0, a + b),
    "bounded_difference": lambda a, b: max(0.0, a + b - 1),
}


def _norm(table: dict, name: str, a: Interval, b: Interval) -> Interval:
    # Every t-norm and s-norm is non-decreasing in both arguments on [0, 1]; the minimum, the
    # maximum and the unbounded sum are so everywhere, the product on [0, inf).
    anywhere = name in ("minimum", "maximum", "unbounded_sum")
    non_negative = name == "algebraic_product" and a.lo >= 0 and b.lo >= 0
    if not (anywhere or non_negative or _in_unit(a, b)):
        raise Unsupported(f"{name.replace('_', ' ')} of degrees outside [0, 1]")
    if not anywhere:
        a, b = a.clamp(0.0, 1.0), b.clamp(0.0, 1.0)
    plain = _PLAIN.get(name)
    if plain is not None:
        return degree(Interval(plain(a.lo, b.lo), plain(a.hi, b.hi)))
    norm = table[name]
    t = torch.tensor
    lo = float(norm(t(a.lo, dtype=torch.float64), t(b.lo, dtype=torch.float64)))
    hi = float(norm(t(a.hi, dtype=torch.float64), t(b.hi, dtype=torch.float64)))
    return degree(Interval(lo, hi))


def tnorm(name: str, a: Interval, b: Interval) -> Interval:
    return _norm(TNORMS, name, a, b)


def snorm(name: str, a: Interval, b: Interval) -> Interval:
    return _norm(SNORMS, name, a, b)


def hedge(name: str, x: Interval) -> Interval:
    if name == "any":
        return Interval(1.0, 1.0)
    if name == "not":
        return Interval(1.0 - x.hi, 1.0 - x.lo)
    if not _in_unit(x):
        raise Unsupported(f"hedge {name!r} on degrees outside [0, 1]")
    # extremely, seldom, somewhat and very are increasing on [0, 1].
    clipped = x.clamp(0.0, 1.0)
    f = HEDGES[name]
    lo = float(f(torch.tensor(clipped.lo, dtype=torch.float64)))
    hi = float(f(torch.tensor(clipped.hi, dtype=torch.float64)))
    return degree(Interval(lo, hi))


def apply_hedges(hedges: tuple[str, ...], x: Interval) -> Interval:
    """Hedges as written, outermost first: the innermost applies first (`norms.apply_hedges`)."""
    for name in reversed(hedges):
        x = hedge(name, x)
    return x

"""Sound bounds on how an output changes along one input: the slope of the exact semantics.

`SlopeSystem(system, output, k).slope(box)` bounds d output / d x_k over a box of inputs, for
the systems where that derivative exists piecewise and the output is continuous along x_k:
Takagi-Sugeno outputs (weighted average or weighted sum of constant and linear consequents),
activation `general`, the norms whose slope is known (minimum, maximum, product, algebraic sum,
unbounded sum) and the term kinds whose derivative is piecewise monotone (triangle, trapezoid,
ramp, S- and Z-shapes, Gaussian, sigmoid; rectangles and binary terms, flat between their jumps).

Every value carries an interval and a slope interval (`Dual`). A minimum or maximum whose
arguments may cross takes the hull of both slopes: the one-sided derivatives at a kink lie in
it, and a function continuous along x_k whose one-sided derivatives are all >= 0 does not fall
(the mean-value argument piece by piece). The weighted average's slope is
`sum(w_i' (z_i - f)) / sum(w) + sum(w_i z_i') / sum(w)`, with `f` bounded by the same
Karnik-Mendel scan the range proofs use. Where that argument fails, `slope` says so instead of
giving a bound: a term that jumps inside the box along x_k, or a box where no rule may fire
(the default takes over there, and the output may jump at the edge of that region).

What the model lacks raises `Unsupported` (the verdict is then `unknown`, unless plain
evaluation finds a counterexample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from fuzzc import ir
from fuzzc.analysis.abstract import AbstractSystem, Box, _ratio_min
from fuzzc.analysis.intervals import (
    _PLAIN,
    Interval,
    Unsupported,
    _breakpoints,
    _candidates,
    _evaluate,
    hedge,
    membership_range,
    snorm,
    tnorm,
)
from fuzzc.compiler.inference import term_of
from fuzzc.compiler.membership import membership
from fuzzc.compiler.norms import HEDGES

ZERO = Interval(0.0, 0.0)
# Slopes are widened by this fraction of the magnitudes summed into them (float64 rounding);
# an exactly flat region keeps the slope 0 exactly.
SLOPE_SLACK = 1e-9
# A jump in a membership smaller than this is rounding, not a discontinuity.
JUMP = 1e-9


@dataclass(frozen=True)
class Dual:
    value: Interval
    slope: Interval


def _value_range(term: ir.Term, x: Interval) -> Interval:
    """A membership's range on `x` without the rounding slack of `membership_range`: a degree
    that is exactly 0 on the box stays 0, so the terms it weighs add exactly nothing to the
    slope (the slack, 1e-12, would otherwise leave a flat region's slope a hair above 0)."""
    breakpoints = _breakpoints(term)
    if breakpoints is None or term.kind in ("sigmoid_difference", "sigmoid_product", "pi_shape"):
        return membership_range(term, x)
    values = _evaluate(term, _candidates(x.lo, x.hi, breakpoints))
    if any(math.isnan(v) for v in values):
        raise Unsupported(f"term {term.name!r} ({term.kind}) is undefined somewhere on the box")
    return Interval(min(values), max(values))


def _norm_value(name: str, a: Interval, b: Interval, t: bool) -> Interval:
    plain = _PLAIN.get(name)
    if plain is None or name in ("bounded_sum", "bounded_difference"):
        return tnorm(name, a, b) if t else snorm(name, a, b)
    return Interval(plain(a.lo, b.lo), plain(a.hi, b.hi))


def _hedge_value(name: str, x: Interval) -> Interval:
    if name in ("any", "not"):
        return hedge(name, x)
    if not (x.lo >= 0.0 and x.hi <= 1.0):
        return hedge(name, x)  # the widened form, which refuses degrees outside [0, 1]
    f = HEDGES[name]
    lo = float(f(torch.tensor(x.lo, dtype=torch.float64)))
    hi = float(f(torch.tensor(x.hi, dtype=torch.float64)))
    return Interval(lo, hi)


def _times(a: Interval, b: Interval) -> Interval:
    if a == ZERO or b == ZERO:
        return ZERO
    return a.times(b)


def _negate(a: Interval) -> Interval:
    return Interval(-a.hi, -a.lo)


def _sum(parts: list[Interval]) -> Interval:
    """The sum of `parts`, each end widened for rounding where terms of both signs meet there:
    a float sum of terms of one sign keeps that sign exactly, so a slope proven <= 0 or >= 0 by
    such terms needs no slack (an exactly flat region stays exactly flat)."""
    lo = sum(p.lo for p in parts)
    hi = sum(p.hi for p in parts)
    magnitude = sum(max(abs(p.lo), abs(p.hi)) for p in parts)
    if any(p.lo < 0 for p in parts) and any(p.lo > 0 for p in parts):
        lo -= SLOPE_SLACK * magnitude
    if any(p.hi < 0 for p in parts) and any(p.hi > 0 for p in parts):
        hi += SLOPE_SLACK * magnitude
    return Interval(lo, hi)


# ------------------------------------------------------------------------ term derivatives


def _pieces(term: ir.Term) -> list[tuple[float, float, object]]:
    """The derivative (without the height) as pieces (from, to, g): g monotone on (from, to),
    given as a function of x, or a float where it is constant."""
    p = term.params
    kind = term.kind
    inf = math.inf
    if kind == "triangle":
        a, b, c = p
        return [
            (-inf, a, 0.0),
            (a, b, 1.0 / (b - a) if b > a else 0.0),
            (b, c, -1.0 / (c - b) if c > b else 0.0),
            (c, inf, 0.0),
        ]
    if kind == "trapezoid":
        a, b, c, d = p
        return [
            (-inf, a, 0.0),
            (a, b, 1.0 / (b - a) if b > a else 0.0),
            (b, c, 0.0),
            (c, d, -1.0 / (d - c) if d > c else 0.0),
            (d, inf, 0.0),
        ]
    if kind == "ramp":
        s, e = p
        lo, hi = min(s, e), max(s, e)
        return [(-inf, lo, 0.0), (lo, hi, 1.0 / (e - s) if e != s else 0.0), (hi, inf, 0.0)]
    if kind in ("s_shape", "z_shape"):
        s, e = p
        if not e > s:
            raise Unsupported(f"{kind} term {term.name!r} with start >= end")
        m, sign = 0.5 * (s + e), (1.0 if kind == "s_shape" else -1.0)
        width2 = (e - s) ** 2
        if not (width2 > 0 and math.isfinite(4.0 / width2)):
            raise Unsupported(f"{kind} term {term.name!r} is too steep to bound its slope")
        return [
            (-inf, s, 0.0),
            (s, m, lambda x: sign * 4.0 * (x - s) / width2),
            (m, e, lambda x: sign * 4.0 * (e - x) / width2),
            (e, inf, 0.0),
        ]
    if kind == "gaussian":
        mean, sigma = p
        if not sigma > 0:
            raise Unsupported(f"gaussian term {term.name!r} with sigma <= 0")

        def g(x: float) -> float:
            return -(x - mean) / sigma**2 * math.exp(-((x - mean) ** 2) / (2 * sigma**2))

        return [(-inf, mean - sigma, g), (mean - sigma, mean + sigma, g), (mean + sigma, inf, g)]
    if kind == "sigmoid":
        inflection, slope = p

        def s(x: float) -> float:
            z = -slope * (x - inflection)
            if z > 700:
                return 0.0
            y = 1.0 / (1.0 + math.exp(z))
            return slope * y * (1.0 - y)

        return [(-inf, inflection, s), (inflection, inf, s)]
    if kind in ("rectangle", "binary"):
        return [(-inf, inf, 0.0)]  # flat between its jumps, which `_jumps` finds
    raise Unsupported(f"the slope of {kind} term {term.name!r}")


def _at(g: object, x: float) -> float:
    if isinstance(g, float):
        return g
    if math.isinf(x):
        return 0.0  # every supported derivative vanishes at infinity
    return float(g(x))  # type: ignore[operator]


_JUMPING = frozenset({"triangle", "trapezoid", "rectangle", "binary", "ramp"})


def _jumps(term: ir.Term, x: Interval) -> bool:
    """Whether the compiler's membership jumps on [x.lo, x.hi] (breakpoints that coincide)."""
    p = term.params
    candidates = [v for v in p if math.isfinite(v) and x.lo <= v <= x.hi]
    if not candidates:
        return False
    points: list[float] = []
    for v in candidates:
        points += [v]
        if v > x.lo:
            points.append(math.nextafter(v, -math.inf))
        if v < x.hi:
            points.append(math.nextafter(v, math.inf))
    params = [torch.tensor(q, dtype=torch.float64) for q in p]
    xs = torch.tensor(points, dtype=torch.float64)[None, :]
    mu = membership(term.kind, xs, params, torch.tensor(term.height, dtype=torch.float64))[0]
    values = mu.tolist()
    index = 0
    for v in candidates:
        here = [values[index]]
        index += 1
        if v > x.lo:
            here.append(values[index])
            index += 1
        if v < x.hi:
            here.append(values[index])
            index += 1
        if max(here) - min(here) > JUMP:
            return True
    return False


def derivative_range(term: ir.Term, x: Interval) -> Interval:
    """Every one-sided derivative of the term's membership on [x.lo, x.hi] (height included).

    Raises `Unsupported` where the membership jumps there: no slope bounds a jump.
    """
    if term.kind in _JUMPING and _jumps(term, x):
        raise _Jump(term.name)
    found: list[float] = []
    for start, end, g in _pieces(term):
        lo, hi = max(start, x.lo), min(end, x.hi)
        # only the pieces that meet the inside of [x.lo, x.hi] (a point: those it touches)
        if lo > hi or (lo == hi and x.lo < x.hi):
            continue
        found += [_at(g, lo), _at(g, hi)]
    if not found:
        return ZERO
    h = term.height
    return Interval(min(found), max(found)).scale(h)


def kinks(variable: ir.InputVariable) -> list[float]:
    """Where the derivative of one of the variable's terms changes piece: a box split there
    bounds each side's slope apart, which a box across a peak never can."""
    points: set[float] = set()
    for term in variable.terms:
        try:
            pieces = _pieces(term)
        except Unsupported:
            continue
        for start, end, _ in pieces:
            points.update(v for v in (start, end) if math.isfinite(v))
    return sorted(points)


class _Jump(Unsupported):
    """A membership jumps inside the box along the input: split further, or give up there."""


# -------------------------------------------------------------------------------- norms


def _min_max(a: Dual, b: Dual, value: Interval, smaller: bool) -> Dual:
    # which argument the minimum (maximum) takes, where the intervals settle it
    if smaller:
        first_only, second_only = a.value.hi < b.value.lo, b.value.hi < a.value.lo
    else:
        first_only, second_only = a.value.lo > b.value.hi, b.value.lo > a.value.hi
    if first_only:
        return Dual(value, a.slope)
    if second_only:
        return Dual(value, b.slope)
    return Dual(value, a.slope.hull(b.slope))


def _tnorm(name: str, a: Dual, b: Dual) -> Dual:
    value = _norm_value(name, a.value, b.value, t=True)
    if a.slope == ZERO and b.slope == ZERO:
        return Dual(value, ZERO)
    if name == "minimum":
        return _min_max(a, b, value, smaller=True)
    if name == "algebraic_product":
        return Dual(value, _times(a.slope, b.value) + _times(a.value, b.slope))
    raise Unsupported(f"the slope of the t-norm {name!r}")


def _snorm(name: str, a: Dual, b: Dual) -> Dual:
    value = _norm_value(name, a.value, b.value, t=False)
    if a.slope == ZERO and b.slope == ZERO:
        return Dual(value, ZERO)
    if name == "maximum":
        return _min_max(a, b, value, smaller=False)
    if name == "unbounded_sum":
        return Dual(value, a.slope + b.slope)
    if name == "algebraic_sum":
        one_minus_a = Interval(1.0 - a.value.hi, 1.0 - a.value.lo)
        one_minus_b = Interval(1.0 - b.value.hi, 1.0 - b.value.lo)
        return Dual(value, _times(a.slope, one_minus_b) + _times(b.slope, one_minus_a))
    raise Unsupported(f"the slope of the s-norm {name!r}")


def _hedge(name: str, x: Dual) -> Dual:
    value = _hedge_value(name, x.value)
    if name == "any":
        return Dual(value, ZERO)
    if name == "not":
        return Dual(value, _negate(x.slope))
    if x.slope == ZERO:
        return Dual(value, ZERO)
    v = x.value.clamp(0.0, 1.0)
    if name == "very":
        return Dual(value, _times(v.scale(2.0), x.slope))
    if name == "extremely":
        low = v.clamp(0.0, 0.5).scale(4.0)
        high = Interval(1.0 - v.hi, 1.0 - v.lo).clamp(0.0, 0.5).scale(4.0)
        factor = low if v.hi <= 0.5 else high if v.lo >= 0.5 else low.hull(high)
        return Dual(value, _times(factor, x.slope))
    if name == "somewhat" and v.lo > 0:
        factor = Interval(0.5 / math.sqrt(v.hi), 0.5 / math.sqrt(v.lo))
        return Dual(value, _times(factor, x.slope))
    raise Unsupported(f"the slope of the hedge {name!r} near degree 0")


def _hedges(hedges: tuple[str, ...], x: Dual) -> Dual:
    for name in reversed(hedges):  # outermost first, as written
        x = _hedge(name, x)
    return x


# ------------------------------------------------------------------------------- system


class NoRuleMayFire(Unsupported):
    """On this box the default may take over: the output may jump where rules stop firing."""


class SlopeSystem:
    """Slope bounds of one output along one input (see the module docstring)."""

    def __init__(self, system: ir.FuzzySystem, output: str, along: str) -> None:
        self.system = system
        self.abstract = AbstractSystem(system)
        self.out = system.output(output)
        self.k = [v.name for v in system.inputs].index(along)
        self.unsupported = self._static_check()
        # (input, term, interval) -> (range, slope): boxes share most of their sides
        self._cache: dict[tuple[str, str, Interval, bool], tuple[Interval, Interval]] = {}

    def _term(self, variable: ir.InputVariable, term: ir.Term, x: Interval, along: bool):  # type: ignore[no-untyped-def]
        key = (variable.name, term.name, x, along)
        found = self._cache.get(key)
        if found is None:
            if len(self._cache) > 65536:
                self._cache.clear()
            found = (_value_range(term, x), derivative_range(term, x) if along else ZERO)
            self._cache[key] = found
        return found

    def _static_check(self) -> str | None:
        if self.abstract.unsupported:
            return self.abstract.unsupported
        out = self.out
        if not out.enabled:
            return f"output {out.name!r} is disabled"
        d = out.defuzzifier
        if d is None or d.kind not in ir.WEIGHTED_DEFUZZIFIERS:
            kind = d.kind if d else "none"
            return f"the slope of a {kind} output (weighted average and sum only)"
        if self.abstract.engine.weighted_types.get(out.name) == "tsukamoto":
            return f"Tsukamoto output {out.name!r}"
        for term in out.terms:
            if term.kind not in ("constant", "linear"):
                return f"output term {term.name!r} is a {term.kind} (constant and linear only)"
        if out.aggregation not in (None, "maximum", "unbounded_sum", "algebraic_sum"):
            return f"the slope of aggregation {out.aggregation!r}"
        for block in self.system.rule_blocks:
            if block.enabled and block.activation.kind != "general":
                return f"activation {block.activation.kind!r} in block {block.name!r}"
        return None

    def _proposition(self, p: ir.Proposition, locked: Box) -> Dual:
        if p.variable not in self.abstract.index:
            raise Unsupported(f"a rule reads output {p.variable!r}")
        index = self.abstract.index[p.variable]
        variable = self.system.inputs[index]
        if not variable.enabled:
            return Dual(ZERO, ZERO)
        if p.hedges and p.hedges[-1] == "any":
            return _hedges(p.hedges[:-1], Dual(Interval(1.0, 1.0), ZERO))
        term = term_of(variable, p.term or "")
        value, slope = self._term(variable, term, locked[index], index == self.k)
        return _hedges(p.hedges, Dual(value, slope))

    def _degree(self, node: ir.Expression, locked: Box, block: ir.RuleBlock) -> Dual:
        if isinstance(node, ir.Proposition):
            return self._proposition(node, locked)
        if isinstance(node, ir.Not):
            inner = self._degree(node.operand, locked, block)
            return Dual(Interval(1.0 - inner.value.hi, 1.0 - inner.value.lo), _negate(inner.slope))
        left = self._degree(node.left, locked, block)
        right = self._degree(node.right, locked, block)
        if isinstance(node, ir.And):
            return _tnorm(block.conjunction or "", left, right)
        return _snorm(block.disjunction or "", left, right)

    def _groups(self, locked: Box) -> dict[str, tuple[ir.Term, Dual]]:
        """Each concluded term's aggregated degree with its slope (`AbstractSystem._groups`)."""
        aggregation = self.out.aggregation or "unbounded_sum"
        groups: dict[str, tuple[ir.Term, Dual]] = {}
        for block in self.system.rule_blocks:
            if not block.enabled:
                continue
            for rule in block.rules:
                if not rule.enabled:
                    continue
                concluded = [p for p in rule.consequents if p.variable == self.out.name]
                if not concluded:
                    continue
                d = self._degree(rule.antecedent, locked, block)
                d = Dual(d.value.scale(rule.weight), d.slope.scale(rule.weight))
                for p in concluded:
                    a = _hedges(p.hedges, d)
                    term = term_of(self.out, p.term or "")
                    if term.name in groups:
                        a = _snorm(aggregation, groups[term.name][1], a)
                    groups[term.name] = (term, a)
        return groups

    def _consequent(self, term: ir.Term, locked: Box) -> tuple[Interval, float]:
        """The consequent's value on the box and its slope along x_k (a constant)."""
        if term.kind == "constant":
            return Interval.point(term.params[0]), 0.0
        total = Interval.point(term.params[-1])
        for c, x in zip(term.params[:-1], locked, strict=False):
            total = total + x.scale(c)
        return total, term.params[self.k]

    def slope(self, box: Box) -> Interval:
        """Bounds on every one-sided derivative of the output along x_k on `box`."""
        if self.unsupported:
            raise Unsupported(self.unsupported)
        locked = self.abstract._locked(box)
        if locked[self.k].lo == locked[self.k].hi:
            return ZERO  # the input is locked to one value here: the output cannot move
        total = self._slope(locked)
        # beyond a locked universe the output stays put along x_k
        return total.hull(ZERO) if locked[self.k] != box[self.k] else total

    def _slope(self, locked: Box) -> Interval:
        groups = self._groups(locked)
        if not groups:
            raise NoRuleMayFire("no rule concludes the output")
        weights, slopes, zs, cs = [], [], [], []
        for term, a in groups.values():
            if a.value.lo < 0:
                raise Unsupported(f"negative activation degrees on {self.out.name!r}")
            z, c = self._consequent(term, locked)
            weights.append(a.value)
            slopes.append(a.slope)
            zs.append(z)
            cs.append(c)
        w_lo = np.array([max(w.lo, 0.0) for w in weights])
        w_hi = np.array([w.hi for w in weights])
        total_lo = float(w_lo.sum())
        weighted_sum = self.out.defuzzifier.kind == "weighted_sum"  # type: ignore[union-attr]
        if all(s == ZERO for s in slopes):
            # No weight moves along x_k on this box, so along each line through it the firing
            # stays as it is: none (the default, flat) or some, where only linear consequents
            # move the output: by the sum of their weighted coefficients along x_k, or by a
            # weighted average of them.
            if weighted_sum:
                found = _sum([w.scale(c) for w, c in zip(weights, cs, strict=True)])
            else:
                moving = [c for c, w in zip(cs, w_hi, strict=True) if w > 0.0]
                found = Interval(min(moving, default=0.0), max(moving, default=0.0))
            return found.hull(ZERO) if total_lo <= 0.0 else found
        if total_lo <= 0.0:
            # the default takes over where no rule fires (both weighted kinds), a jump
            raise NoRuleMayFire("no rule may fire somewhere on the box")
        if weighted_sum:
            parts = [
                _times(s, z) + w.scale(c)
                for w, s, z, c in zip(weights, slopes, zs, cs, strict=True)
            ]
            return _sum(parts)
        z_lo = np.array([z.lo for z in zs])
        z_hi = np.array([z.hi for z in zs])
        # a weighted average lies within its consequents: the clamp undoes rounding outwards
        f = Interval(_ratio_min(z_lo, w_lo, w_hi), -_ratio_min(-z_hi, w_lo, w_hi))
        f = f.clamp(float(z_lo.min()), float(z_hi.max()))
        inverse_total = Interval(1.0 / float(w_hi.sum()), 1.0 / total_lo)
        parts = [
            _times(_times(s, Interval(z.lo - f.hi, z.hi - f.lo)), inverse_total)
            for s, z in zip(slopes, zs, strict=True)
        ]
        c = np.array(cs)
        if c.any():
            # sum(w_i c_i) / sum(w): a weighted average of the coefficients
            parts.append(Interval(_ratio_min(c, w_lo, w_hi), -_ratio_min(-c, w_lo, w_hi)))
        return _sum(parts)

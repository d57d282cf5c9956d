"""A fuzzy system evaluated on a box of inputs: sound bounds on every output (exact semantics).

`AbstractSystem(system).outputs(box)` mirrors `fuzzc.compiler.inference.ExactInference` step by
step with intervals instead of numbers: locked inputs, memberships, hedges, norms, rule weights,
activation methods (a rule whose firing is undecided on the box is "maybe" triggered), per-term
aggregation, weighted average / sum (bounded exactly over the degree intervals by the
Karnik-Mendel switch-point scan), integral defuzzifiers on the compiler's own grid (centroid by
the same scan over each grid point's interval of aggregated membership), default and lock-range.
Each output's bound says whether NaN is possible too (no rule fires and no default).

What it does not model raises `Unsupported` at construction or on a box: chained outputs read in
antecedents, `function` terms, Tsukamoto consequents at degree 0 where their inverse is infinite,
lock-previous, negative degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from fuzzc import ir
from fuzzc.analysis.intervals import (
    DEGREE_SLACK,
    UNIT_SLACK,
    Interval,
    Unsupported,
    apply_hedges,
    degree,
    hull,
    membership_range,
    snorm,
    tnorm,
)
from fuzzc.compiler.inference import ExactInference, sample_points, term_of
from fuzzc.compiler.membership import MONOTONIC, TAKAGI_SUGENO, membership, tsukamoto
from fuzzc.compiler.norms import SNORMS, TNORMS

Box = tuple[Interval, ...]

# Output bounds are widened by this fraction of their magnitude (plus as much absolutely): the
# compiler's float64 sums and divisions round, the interval scans here round differently.
VALUE_SLACK = 1e-9

# Presence of an activated term in the rows of a box: surely, maybe, or never.
YES, MAYBE, NO = "yes", "maybe", "no"


@dataclass(frozen=True)
class Bound:
    """What an output can be on a box: a value in `value` (None: only NaN), or NaN if `nan`."""

    value: Interval | None
    nan: bool = False

    def hull(self, other: Bound) -> Bound:
        if self.value is None or other.value is None:
            value = self.value or other.value
        else:
            value = self.value.hull(other.value)
        return Bound(value, self.nan or other.nan)


@dataclass
class _Activation:
    term: ir.Term
    degree: Interval
    implication: str | None
    present: str


def _slack(value: Interval) -> Interval:
    scale = max(abs(value.lo), abs(value.hi), 1.0)
    return value.widen(VALUE_SLACK * scale)


def _presence(lo_true: bool, hi_true: bool) -> str:
    """From whether the mask holds at the degree's low end and high end (monotone tests)."""
    if lo_true and hi_true:
        return YES
    if not lo_true and not hi_true:
        return NO
    return MAYBE


class AbstractSystem:
    """Interval evaluation of one system (see the module docstring)."""

    def __init__(self, system: ir.FuzzySystem) -> None:
        self.system = system
        self.engine = ExactInference(system)  # its checks, and the weighted types it infers
        self.outputs_by_name = {o.name: o for o in system.outputs}
        self.index = {v.name: i for i, v in enumerate(system.inputs)}
        self._grids: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]] = {}
        self._memberships: dict[tuple[str, str, Interval], Interval] = {}
        self.unsupported = self._static_check()

    # -- what is modelled --------------------------------------------------------------------
    def _static_check(self) -> str | None:
        system = self.system
        for out in system.outputs:
            if out.lock_previous:
                return f"output {out.name!r} keeps its previous value (lock-previous)"
            for term in out.terms:
                if term.kind == "function":
                    return f"output {out.name!r}: formula term {term.name!r}"
        for v in system.inputs:
            if not (math.isfinite(v.minimum) and math.isfinite(v.maximum)):
                return f"input {v.name!r} has an unbounded universe"
        for block, rule in system.rules():
            if not block.enabled:
                continue
            if rule.weight < 0:
                return f"a rule of block {block.name!r} has a negative weight"
            for p in ir.propositions(rule.antecedent):
                if p.variable in self.outputs_by_name:
                    return f"a rule of block {block.name!r} reads output {p.variable!r}"
        return None

    def root(self) -> Box:
        return tuple(Interval(v.minimum, v.maximum) for v in self.system.inputs)

    # -- antecedents ---------------------------------------------------------------------------
    def _locked(self, box: Box) -> Box:
        locked = []
        for v, x in zip(self.system.inputs, box, strict=True):
            locked.append(x.clamp(v.minimum, v.maximum) if v.lock_range else x)
        return tuple(locked)

    def degree(
        self, node: ir.Expression, locked: Box, conjunction: str | None, disjunction: str | None
    ) -> Interval:
        """An antecedent's degree on a box of (already locked) inputs."""
        if isinstance(node, ir.Proposition):
            return self._proposition(node, locked)
        if isinstance(node, ir.Not):
            inner = self.degree(node.operand, locked, conjunction, disjunction)
            return Interval(1.0 - inner.hi, 1.0 - inner.lo)
        left = self.degree(node.left, locked, conjunction, disjunction)
        right = self.degree(node.right, locked, conjunction, disjunction)
        if isinstance(node, ir.And):
            return tnorm(conjunction or "", left, right)
        return snorm(disjunction or "", left, right)

    def _proposition(self, p: ir.Proposition, locked: Box) -> Interval:
        if p.variable not in self.index:
            raise Unsupported(f"a rule reads output {p.variable!r}")
        variable = self.system.inputs[self.index[p.variable]]
        if not variable.enabled:
            return Interval(0.0, 0.0)
        if p.hedges and p.hedges[-1] == "any":
            return apply_hedges(p.hedges[:-1], Interval(1.0, 1.0))
        term = term_of(variable, p.term or "")
        if term.kind in TAKAGI_SUGENO or term.kind == "function":
            raise Unsupported(f"input {variable.name!r} has a {term.kind} term")
        x = locked[self.index[p.variable]]
        key = (variable.name, term.name, x)
        if key not in self._memberships:
            if len(self._memberships) > 65536:
                self._memberships.clear()
            self._memberships[key] = membership_range(term, x)
        return apply_hedges(p.hedges, self._memberships[key])

    def condition_degree(self, condition: ir.Expression, box: Box, operators: tuple) -> Interval:
        return self.degree(condition, self._locked(box), *operators)

    # -- rule blocks ---------------------------------------------------------------------------
    def _activate(self, block: ir.RuleBlock, locked: Box) -> list[tuple[ir.Rule, Interval, str]]:
        """Each rule's activation degree on the box and whether it triggers there."""
        degrees = [
            self.degree(r.antecedent, locked, block.conjunction, block.disjunction).scale(r.weight)
            for r in block.rules
        ]
        act = block.activation
        kind = act.kind
        if kind == "general":
            return [(r, d, YES) for r, d in zip(block.rules, degrees, strict=True)]
        if kind in ("first", "last", "highest", "lowest"):
            # Whether the count is reached depends on the other rules; only what rules out a
            # rule everywhere on the box is used, the rest may or may not trigger.
            threshold = act.threshold if act.threshold is not None else 0.0
            found = []
            for r, d in zip(block.rules, degrees, strict=True):
                possible = d.hi > 0.0 and (kind in ("highest", "lowest") or d.hi >= threshold)
                found.append((r, d, MAYBE if possible else NO))
            return found
        if kind == "threshold":
            t = act.threshold if act.threshold is not None else 0.0
            comparison = act.comparison or ">"
            found = []
            for r, d in zip(block.rules, degrees, strict=True):
                if comparison in ("==", "!="):
                    same = d.lo == d.hi == t
                    never = not (d.lo <= t <= d.hi)
                    equal = YES if same else (NO if never else MAYBE)
                    flip = {YES: NO, NO: YES, MAYBE: MAYBE}
                    present = equal if comparison == "==" else flip[equal]
                else:
                    test = {
                        "<": lambda a: a < t,
                        "<=": lambda a: a <= t,
                        ">=": lambda a: a >= t,
                        ">": lambda a: a > t,
                    }[comparison]
                    present = _presence(test(d.lo), test(d.hi))
                found.append((r, d, present))
            return found
        if kind == "proportional":
            found = []
            for i, (r, d) in enumerate(zip(block.rules, degrees, strict=True)):
                if d.lo < 0:
                    raise Unsupported("proportional activation with negative degrees")
                others = [e for j, e in enumerate(degrees) if j != i]
                rest_lo = sum(max(e.lo, 0.0) for e in others)
                rest_hi = sum(max(e.hi, 0.0) for e in others)
                lo = d.lo / (d.lo + rest_hi) if d.lo > 0 else 0.0
                hi = min(1.0, d.hi / (d.hi + rest_lo)) if d.hi + rest_lo > 0 else 1.0
                present = _presence(d.lo > 0, d.hi > 0)
                found.append((r, degree(Interval(lo, hi)), present))
            return found
        raise Unsupported(f"activation {kind!r}")

    # -- outputs ------------------------------------------------------------------------------
    def outputs(self, box: Box) -> list[Bound]:
        """A bound on every output of the system for inputs in `box` (one interval per input)."""
        if self.unsupported:
            raise Unsupported(self.unsupported)
        locked = self._locked(box)
        activated: dict[str, list[_Activation]] = {o.name: [] for o in self.system.outputs}
        for block in self.system.rule_blocks:
            if not block.enabled:
                continue
            for rule, d, present in self._activate(block, locked):
                if not rule.enabled or present == NO:
                    continue
                for p in rule.consequents:
                    out = self.outputs_by_name[p.variable]
                    if not out.enabled:
                        continue
                    d = apply_hedges(p.hedges, d)
                    if d.lo < -UNIT_SLACK:
                        raise Unsupported(f"negative activation degrees on {out.name!r}")
                    term = term_of(out, p.term or "")
                    activated[out.name].append(_Activation(term, d, block.implication, present))
        bounds = []
        for out in self.system.outputs:
            raw = (
                self._defuzzify(out, activated[out.name], locked)
                if out.enabled
                else Bound(None, True)
            )
            bounds.append(self._finalise(out, raw))
        return bounds

    def _finalise(self, out: ir.OutputVariable, raw: Bound) -> Bound:
        value, nan = raw.value, raw.nan
        if value is not None:
            value = _slack(value)
        if nan and not math.isnan(out.default):
            value = (
                Interval.point(out.default)
                if value is None
                else value.hull(Interval.point(out.default))
            )
            nan = False
        if out.lock_range and value is not None:
            value = value.clamp(out.minimum, out.maximum)
        return Bound(value, nan)

    def _defuzzify(self, out: ir.OutputVariable, terms: list[_Activation], locked: Box) -> Bound:
        d = out.defuzzifier
        assert d is not None
        if d.kind in ir.WEIGHTED_DEFUZZIFIERS:
            return self._weighted(out, d.kind, terms, locked)
        return self._integral(out, d, terms)

    def _groups(self, out: ir.OutputVariable, terms: list[_Activation]):  # type: ignore[no-untyped-def]
        """Per term name, its aggregated degree and presence (`_Fuzzy.grouped`)."""
        name = out.aggregation or "unbounded_sum"
        groups: dict[str, tuple[ir.Term, Interval, str]] = {}
        for a in terms:
            if a.term.name not in groups:
                groups[a.term.name] = (a.term, a.degree, a.present)
                continue
            term, g, has = groups[a.term.name]
            options = []
            if has != NO and a.present != NO:
                options.append(snorm(name, g, a.degree))
            if has != YES and a.present != NO:
                options.append(a.degree)
            if has != NO and a.present != YES:
                options.append(g)
            present = YES if YES in (has, a.present) else MAYBE
            groups[term.name] = (term, hull(options), present)
        return groups

    def _consequent(
        self, out: ir.OutputVariable, term: ir.Term, w: Interval, locked: Box
    ) -> Interval:
        if self.engine.weighted_types.get(out.name) == "tsukamoto":
            return _tsukamoto(term, w)
        if term.kind == "constant":
            return Interval.point(term.params[0])
        if term.kind == "linear":
            total = Interval.point(term.params[-1])
            for c, x in zip(term.params[:-1], locked, strict=False):
                total = total + x.scale(c)
            return total
        if term.kind == "function":
            raise Unsupported(f"formula term {term.name!r}")
        # A shaped consequent under a weighted defuzzifier: its membership at the degree.
        return membership_range(term, w)

    def _weighted(
        self, out: ir.OutputVariable, kind: str, terms: list[_Activation], locked: Box
    ) -> Bound:
        groups = self._groups(out, terms)
        if not groups:
            return Bound(None, True)
        w_lo, w_hi, z_lo, z_hi = [], [], [], []
        for term, g, present in groups.values():
            if g.lo < -UNIT_SLACK:
                raise Unsupported(f"negative activation degrees on {out.name!r}")
            z = self._consequent(out, term, g, locked)
            # An absent term adds nothing to either sum: the same as a weight of 0.
            lo = 0.0 if present != YES else max(g.lo, 0.0)
            w_lo.append(lo)
            w_hi.append(max(g.hi, 0.0))
            z_lo.append(z.lo)
            z_hi.append(z.hi)
        wl, wh = np.array(w_lo), np.array(w_hi)
        zl, zh = np.array(z_lo), np.array(z_hi)
        nan = float(wl.sum()) <= 0.0
        if float(wh.sum()) <= 0.0:
            return Bound(None, True)
        if kind == "weighted_sum":
            products = np.stack([wl * zl, wl * zh, wh * zl, wh * zh])
            return Bound(Interval(float(products.min(0).sum()), float(products.max(0).sum())), nan)
        return Bound(Interval(_ratio_min(zl, wl, wh), -_ratio_min(-zh, wl, wh)), nan)

    def _grid(self, out: ir.OutputVariable, d: ir.Defuzzifier, terms: list[ir.Term]):  # type: ignore[no-untyped-def]
        if out.name not in self._grids:
            x = sample_points(d, out.minimum, out.maximum, torch.float64, torch.device("cpu"))
            self._grids[out.name] = (x.numpy(), {})
        x, cache = self._grids[out.name]
        for term in terms:
            if term.name not in cache:
                mu = membership(
                    term.kind,
                    torch.from_numpy(x)[None, :],
                    [torch.tensor(p, dtype=torch.float64) for p in term.params],
                    torch.tensor(term.height, dtype=torch.float64),
                )[0]
                values = mu.numpy()
                if np.isnan(values).any() or values.min() < 0 or values.max() > 1:
                    raise Unsupported(f"output term {term.name!r} leaves [0, 1] on the grid")
                cache[term.name] = values
        return x, cache

    def _integral(
        self, out: ir.OutputVariable, d: ir.Defuzzifier, terms: list[_Activation]
    ) -> Bound:
        if not terms:  # nothing aggregated: the empty set has no centroid nor maximum
            return Bound(None, True)
        if out.aggregation is None:
            raise Unsupported(f"output {out.name!r} integrates without an aggregation")
        x, cache = self._grid(out, d, [a.term for a in terms])
        s = SNORMS[out.aggregation]
        lower = torch.zeros(len(x), dtype=torch.float64)
        upper = torch.zeros(len(x), dtype=torch.float64)
        for a in terms:
            t = TNORMS[a.implication or ""]
            mu = torch.from_numpy(cache[a.term.name])
            monotone_above_1 = out.aggregation == "maximum" and a.implication in (
                "minimum",
                "algebraic_product",
            )
            if a.degree.hi > 1.0 + 2 * DEGREE_SLACK and not monotone_above_1:
                raise Unsupported(f"activation degrees above 1 on {out.name!r}")
            # Within the slack of 1 the true degree is at most 1, as the norms take it: past 1
            # the drastic product and nilpotent minimum are no longer monotone (drastic(1 + e,
            # mu) is 0, drastic(1, mu) is mu), so the slack must not carry a degree there.
            top = math.inf if monotone_above_1 else 1.0
            dl = torch.tensor(min(max(a.degree.lo, 0.0), top), dtype=torch.float64)
            dh = torch.tensor(min(max(a.degree.hi, 0.0), top), dtype=torch.float64)
            # An s-norm never lowers what it aggregates (S(y, b) >= y on [0, 1]): a term that
            # may be absent counts in the upper envelope only.
            if a.present == YES:
                lower = s(lower, t(dl, mu))
            upper = s(upper, t(dh, mu))
        lo = np.maximum(lower.numpy() - DEGREE_SLACK, 0.0)
        # T(d, 0) and S(0, 0) are exactly 0: where the upper envelope is 0, so is every row.
        upper_values = upper.numpy()
        hi = np.where(upper_values > 0, upper_values + DEGREE_SLACK, 0.0)
        nan = float(lo.max()) <= 0.0
        if d.kind == "centroid":
            if float(hi.sum()) <= 0.0:
                return Bound(None, True)
            return Bound(Interval(_ratio_min(x, lo, hi), -_ratio_min(-x, lo, hi)), nan)
        if d.kind == "bisector":
            return Bound(Interval(float(x[0]), float(x[-1])), nan)
        # Maxima: the points whose membership may reach the largest sure membership.
        candidates = np.nonzero((hi > 0) & (hi >= lo.max()))[0]
        if candidates.size == 0:
            return Bound(None, True)
        return Bound(Interval(float(x[candidates[0]]), float(x[candidates[-1]])), nan)


def _tsukamoto(term: ir.Term, w: Interval) -> Interval:
    """Where a monotonic term reaches each degree in `w`: the inverse is monotone in the degree,
    so its ends bound it, as long as both are finite (at degree 0 some inverses are infinite)."""
    if term.kind not in MONOTONIC:
        raise Unsupported(f"Tsukamoto consequent {term.name!r} is not monotonic")
    if w.hi > term.height + UNIT_SLACK:
        raise Unsupported(f"Tsukamoto consequent {term.name!r} beyond its height")
    h = term.height
    # The slack may carry a degree past the height, which no true degree reaches.
    ends = torch.tensor([min(max(w.lo, 0.0), h), min(max(w.hi, 0.0), h)], dtype=torch.float64)
    params = [torch.tensor(p, dtype=torch.float64) for p in term.params]
    z = tsukamoto(term.kind, ends, params, torch.tensor(term.height, dtype=torch.float64))
    a, b = z.tolist()
    if not (math.isfinite(a) and math.isfinite(b)):
        raise Unsupported(f"Tsukamoto consequent {term.name!r} is unbounded on these degrees")
    return _slack(Interval(min(a, b), max(a, b)))


def _ratio_min(z: np.ndarray, w_lo: np.ndarray, w_hi: np.ndarray) -> float:
    """min of sum(w z) / sum(w) over w_lo <= w <= w_hi with sum(w) > 0 (Karnik-Mendel).

    The minimiser gives the smallest values their largest weights and the rest their smallest:
    a switch point in z's ascending order, found by scanning every one with prefix sums.
    """
    order = np.argsort(z, kind="stable")
    z, w_lo, w_hi = z[order], w_lo[order], w_hi[order]
    zero = np.zeros(1)
    num_hi = np.concatenate([zero, np.cumsum(w_hi * z)])
    den_hi = np.concatenate([zero, np.cumsum(w_hi)])
    num_lo = np.concatenate([np.cumsum((w_lo * z)[::-1])[::-1], zero])
    den_lo = np.concatenate([np.cumsum(w_lo[::-1])[::-1], zero])
    num, den = num_hi + num_lo, den_hi + den_lo
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.inf)
    return float(ratio.min())

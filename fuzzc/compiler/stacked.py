"""Exact inference in stacked form: fuzzylite's semantics in a few tensor operations per batch.

`ExactInference` (inference.py) walks the system as fuzzylite does, term by term and rule by
rule: about ten (N,) operations per term, per proposition and per rule, each paying torch's
dispatch and a pass over memory. The plan here computes the same values with the work laid out
as (rows of the same kind, N) matrices, terms and rules in rows, points along the contiguous axis:

- input memberships: the terms that rules read, one membership call per kind on a (terms, N)
  matrix of the inputs they read, with (terms, 1) parameters; common kinds with finite
  parameters in short forms that are fuzzylite's formula branch for branch (`_fused`: e.g. a
  trapezoid as min((x - a) / (b - a), (d - x) / (d - c)) clamped to [0, 1], exact because
  rounding is monotonic, so each arm is on its side of 1 exactly where fuzzylite's comparisons
  put it);
- antecedents: rules of the same shape (operators, hedges, in the same tree) evaluate together,
  each proposition one row selection of the membership matrix (for a grid of rules, each
  input's few terms, broadcast), each operator one call;
- Takagi-Sugeno outputs: the degrees grouped by consequent term (fuzzylite's `grouped_terms`:
  first appearance order, the aggregation or the sum folded in rule order), then one product
  per output: weights times the (terms, N) consequent values, linear ones summed left to right
  (by one matrix product from `_PRODUCT_TERMS` terms on);
- integral outputs: `inference.PreparedIntegral`, built once per set of parameter values.

It holds what does not change between calls: the structure here, the parameter-dependent part in
`Prepared`, rebuilt only when the module's parameters change (`FuzzyModule` keys it on their
version counters). Systems it cannot express (outputs read by antecedents or formulas, any
activation method but General) are left to `ExactInference`; `StackedExact.build` says None.
Results equal `ExactInference`'s up to the order of a few sums (one or two units in the last
place); the fused memberships are bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from fuzzc import ir
from fuzzc.compiler import expression
from fuzzc.compiler.inference import (
    ExactInference,
    PreparedIntegral,
    finalise,
    nan_rows_to_default,
    term_of,
)
from fuzzc.compiler.membership import Context, membership, tsukamoto
from fuzzc.compiler.norms import SNORMS, TNORMS, apply_hedges

# Kinds evaluated many terms per call, with (terms, 1) parameters; the others term by term.
_STACKABLE = frozenset(
    {"triangle", "trapezoid", "rectangle", "gaussian", "gaussian_product", "bell", "sigmoid",
     "sigmoid_difference", "sigmoid_product", "s_shape", "z_shape", "pi_shape", "ramp", "cosine",
     "concave", "spike", "binary", "arc", "semi_ellipse"}
)  # fmt: skip

# Values per row block: every (rows, points) matrix of a block stays within about 512 KiB in
# float64, so a block's dozens of temporaries live in a core's L2 cache (2 MiB here). Systems
# without integral outputs of at most `_NARROW` rows (terms, rules) take twice that: at 10,000
# rows, alternating A/B, 11% faster for grids of 8 and 16 rules (one block instead of two), 3%
# for 25, but 22% slower for 27 rules (3 blocks of 3,334 instead of 5 of 2,000).
_BLOCK_VALUES = 1 << 16
_WEIGHTED_BLOCK_VALUES = 1 << 17
_NARROW = 16
_MIN_BLOCK_ROWS = 256

# Rows from which inputs locked to finite ranges are checked by their extremes before clamping
# (see `StackedExact.__call__`): bench_peers --sections phases, alternating with the clamp and
# sum, 22 against 26 us for the 2 x 2 grid at 10,000 rows, 9.5 against 8.4 us at 2 rows (two
# `tolist` and the comparisons in Python cost more than the passes they save on few rows).
_EXTREMES_ROWS = 2048

# (variable, term) -> (parameter values, height), as Python floats.
FloatValues = dict[tuple[str, str], tuple[list[float], float]]

Shape = tuple  # type: ignore[type-arg]  # an antecedent's tree with the term rows left out


@dataclass
class _Leaf:
    """A proposition on an input's term: a row of the membership matrix."""

    input: int
    term: int  # index in the input's terms


@dataclass
class _RuleGroup:
    """Rules of one block with the same antecedent shape: evaluated as (rules, N) matrices."""

    block: ir.RuleBlock
    shape: Shape
    leaves: list[list[_Leaf]]  # per rule, its term leaves in pre-order
    rules: list[int]  # global rule indices (weights)


@dataclass
class _Activation:
    """A rule's conclusion on an output: fuzzylite's `Activated`, without its degree yet."""

    output: int
    term: ir.Term
    implication: str | None
    rule: int  # position in the rule order of the plan
    hedges: tuple[tuple[str, ...], ...]  # the conclusion's hedges and those before it


@dataclass
class _MembershipGroup:
    kind: str
    form: str  # "fused" | "general" | "single"
    terms: list[tuple[int, int]]
    inputs: Tensor
    params: list[Tensor]
    height: Tensor | None  # None: every height is 1
    formula: expression.Node | None = None
    # How the group reads the input columns: the columns [lo, hi) with `repeat` terms each, in
    # order (a view, (hi - lo, 1, N) against (hi - lo, repeat, 1) parameters), or a selection.
    span: tuple[int, int, int] | None = None


@dataclass
class _LeafRows:
    """Membership rows of one leaf position of a rule group: a selection (one row per rule), or
    for a grid of rules (every combination of the positions' rows, in order) the distinct rows,
    a slice lo:hi where they are consecutive, viewed along the position's own axis."""

    index: Tensor | None
    lo: int
    hi: int
    view: tuple[int, ...] | None


@dataclass
class _RuleStep:
    shape: Shape
    block: ir.RuleBlock
    leaves: list[_LeafRows]  # per leaf position
    weights: Tensor | None  # (rules, 1), None when every weight is 1
    count: int
    # (memberships, columns) -> degrees: `_evaluate` of shape and leaves, resolved once
    evaluate: Callable[[Tensor | None, Tensor], Tensor] | None = None


@dataclass
class _WeightedOutput:
    first: Tensor  # activation rows that open each group
    contiguous: tuple[int, int] | None  # first is the range lo..hi and no group has more
    # (group positions, activation rows, (group, row) when there is one), in rule order
    steps: list[tuple[Tensor, Tensor, tuple[int, int] | None]]
    snorm: Callable[[Tensor, Tensor], Tensor]
    parts: list[tuple[str, Tensor, object]]  # (kind, group positions, data)
    all_kind: str | None  # "constant" | "linear" when every group is of that kind
    constants: Tensor | None
    coefficients: Tensor | None
    weighted_sum: bool
    used_inputs: list[int]  # inputs some linear consequent has a nonzero coefficient for
    # (activation row, the consequent's coefficients of `used_inputs`, its constant) per
    # activation, where one matrix product may compute the weighted sum (see `Prepared.dense`),
    # else None
    dense: list[tuple[int, list[float], float]] | None = None
    # For linear consequents of inputs: (terms, max_r |c_ri| per input, max_r |d_r|), what
    # `_fits` bounds a matrix product's difference from fuzzylite's order by; else None.
    bound: tuple[int, list[float], float] | None = None


@dataclass
class Prepared:
    """The parameter-dependent part of the plan: stacked parameters, index rows, integrals."""

    groups: list[_MembershipGroup]
    rules: list[_RuleStep]
    extra: list[tuple[int, tuple[tuple[str, ...], ...]]]
    outputs: list[object]  # _WeightedOutput | PreparedIntegral | None (disabled/no rules)
    lower: Tensor | None
    upper: Tensor | None
    n_terms: int
    values: FloatValues = field(default_factory=dict)
    # Every membership, hedge, norm and weight maps [0, 1] into [0, 1] for inputs that are not
    # NaN: then rows whose inputs are all finite have finite degrees, and fuzzylite's
    # nan_to_num of them changes nothing.
    unit_safe: bool = False
    # About how many element operations a row costs (what `threads` weighs a call by).
    cost_per_row: int = 1
    # Every output a weighted average or sum of constant values (constant terms, linear terms
    # that read no input) whose grouped degrees are plain sums: with finite inputs and
    # unit-safe degrees, one product of this matrix by the (activations, N) degrees gives per
    # output the rows sum_r w_r c_r and sum_r w_r (from `dense_layout[j]` on), the output their
    # quotient: one pass over the degrees instead of a selection, the grouping sums, the
    # products and two sums.
    # Linear consequents of inputs join it factored: sum_r w_r (c_r . x + d_r) as
    # sum_i x_i (sum_r w_r c_ri) + sum_r w_r d_r, rows of the product too; used only where
    # `_fits` allows (else the grouped path).
    dense: Tensor | None = None
    dense_layout: list[int] = field(default_factory=list)
    # The outputs' `_WeightedOutput.bound`s (those with linear consequents of inputs).
    bounds: list[tuple[int, list[float], float]] = field(default_factory=list)
    # max |x_i| per input where every input is locked to a finite range, else None
    largest: list[float] | None = None
    static_fits: int | None = None  # `_fits` of `largest`, once computed
    dense_reads_inputs: bool = False  # some output's rows of `dense` multiply inputs
    # (minimum, maximum) per input where every input is locked to a finite range, else None
    ranges: list[tuple[float, float]] | None = None
    block_rows: int = 0  # rows per block, once computed


class StackedExact:
    """The stacked plan of a system for `ExactInference`'s semantics (see the module docstring)."""

    def __init__(self, engine: ExactInference) -> None:
        self.engine = engine
        system = self.system = engine.system
        self.input_index = {v.name: i for i, v in enumerate(system.inputs)}
        self.rule_groups: list[_RuleGroup] = []
        self.rule_count = 0
        groups: dict[tuple, _RuleGroup] = {}  # type: ignore[type-arg]
        self.activations: list[_Activation] = []
        index = -1
        order = 0
        for block in system.rule_blocks:
            for rule in block.rules:
                index += 1
                if not (block.enabled and rule.enabled):
                    continue
                leaves: list[_Leaf] = []
                shape = self._shape(rule.antecedent, leaves)
                key = (id(block), shape)
                if key not in groups:
                    groups[key] = _RuleGroup(block, shape, [], [])
                    self.rule_groups.append(groups[key])
                groups[key].leaves.append(leaves)
                groups[key].rules.append(index)
                hedges: tuple[tuple[str, ...], ...] = ()
                for p in rule.consequents:
                    out = system.output(p.variable)
                    if not out.enabled:
                        continue
                    hedges = (*hedges, p.hedges) if p.hedges else hedges
                    self.activations.append(
                        _Activation(
                            system.outputs.index(out),
                            term_of(out, p.term or ""),
                            block.implication,
                            -1,
                            hedges,
                        )
                    )
                    self.activations[-1].rule = order
                order += 1
        # Rules are numbered in plan order: group by group, in each group in system order.
        position = {}
        for group in self.rule_groups:
            for r in group.rules:
                position[r] = len(position)
        plan_of_order = []
        index = -1
        for block in system.rule_blocks:
            for rule in block.rules:
                index += 1
                if block.enabled and rule.enabled:
                    plan_of_order.append(position[index])
        for a in self.activations:
            a.rule = plan_of_order[a.rule]
        self.rule_count = len(position)
        self.locked = [j for j, o in enumerate(system.outputs) if o.lock_previous]
        self.read_terms = sorted(
            {(leaf.input, leaf.term) for g in self.rule_groups for ls in g.leaves for leaf in ls}
        )

    @staticmethod
    def build(engine: ExactInference) -> StackedExact | None:
        """The plan, or None where the system needs `ExactInference` itself."""
        system = engine.system
        outputs = {o.name for o in system.outputs}
        if any(b.activation.kind != "general" for b in system.rule_blocks if b.enabled):
            return None
        for _, rule in system.rules():
            if any(p.variable in outputs for p in ir.propositions(rule.antecedent)):
                return None  # chained: rules read aggregated outputs while others fire
        for formula in engine.formulas.values():
            if set(expression.variables(formula)) & outputs:
                return None
        for out in system.outputs:
            d = out.defuzzifier
            if d is None or d.kind not in ir.INTEGRAL_DEFUZZIFIERS:
                continue
            for term in out.terms:  # a grid membership that depends on the row's inputs
                formula = engine.formulas.get((out.name, term.name))
                if term.kind == "linear" or (
                    formula is not None and any(expression.variables(formula))
                ):
                    return None
        if any(o.lock_previous for o in system.outputs) and len(system.outputs) == 0:
            return None
        return StackedExact(engine)

    def _shape(self, node: ir.Expression, leaves: list[_Leaf]) -> Shape:
        if isinstance(node, ir.Proposition):
            variable = self.system.variable(node.variable)
            if not variable.enabled:
                return ("zero",)
            if node.hedges and node.hedges[-1] == "any":
                return ("any", node.hedges)
            term = term_of(variable, node.term or "")
            terms = variable.terms
            t = max(k for k, candidate in enumerate(terms) if candidate is term)
            leaves.append(_Leaf(self.input_index[variable.name], t))
            return ("term", node.hedges)
        if isinstance(node, ir.Not):
            return ("not", self._shape(node.operand, leaves))
        kind = "and" if isinstance(node, ir.And) else "or"
        return (kind, self._shape(node.left, leaves), self._shape(node.right, leaves))

    # -- per set of parameter values ----------------------------------------------------------
    def prepare(
        self, values: FloatValues, weights: list[float], dtype: torch.dtype, device: torch.device
    ) -> Prepared:
        system = self.system

        def tensor(data: object, kind: torch.dtype = dtype) -> Tensor:
            return torch.tensor(data, dtype=kind, device=device)

        # Memberships: one group per kind and form; rows numbered group after group.
        by_kind: dict[tuple[str, str], list[tuple[int, int]]] = {}
        singles: list[tuple[int, int]] = []
        for i, t in self.read_terms:
            variable = system.inputs[i]
            term = variable.terms[t]
            params, _ = values[(variable.name, term.name)]
            if term.kind not in _STACKABLE:
                singles.append((i, t))
                continue
            form = _fusable(term.kind, params) or "general"
            by_kind.setdefault((term.kind, form), []).append((i, t))
        row_of: dict[tuple[int, int], int] = {}
        groups = []
        for (kind, form), terms in by_kind.items():
            params = [values[self._key(i, t)] for i, t in terms]
            columns = list(zip(*(p for p, _ in params), strict=True))
            heights = [h for _, h in params]
            if form.startswith("fused"):
                form, columns = _fused_parameters(kind, columns, form)
            span = _span([i for i, _ in terms])
            shape = (-1, 1) if span is None else (span[1] - span[0], span[2], 1)
            groups.append(
                _MembershipGroup(
                    kind,
                    form,
                    terms,
                    tensor([i for i, _ in terms], torch.long),
                    [tensor(c).reshape(shape) for c in columns],
                    None if all(h == 1.0 for h in heights) else tensor(heights).reshape(shape),
                    span=span,
                )
            )
            for term_ref in terms:
                row_of[term_ref] = len(row_of)
        for i, t in singles:
            variable = system.inputs[i]
            term = variable.terms[t]
            params, height = values[(variable.name, term.name)]
            groups.append(
                _MembershipGroup(
                    term.kind,
                    "single",
                    [(i, t)],
                    tensor([i], torch.long),
                    [tensor(p) for p in params],
                    tensor(height),
                    self.engine.formulas.get((variable.name, term.name)),
                )
            )
            row_of[(i, t)] = len(row_of)

        rules = []
        for group in self.rule_groups:
            positions = len(group.leaves[0])
            rows = [
                [row_of[(ls[k].input, ls[k].term)] for ls in group.leaves] for k in range(positions)
            ]
            leaves = _grid_leaves(rows, tensor)
            if leaves is None:
                leaves = [_LeafRows(tensor(r, torch.long), 0, 0, None) for r in rows]
            w = [weights[r] for r in group.rules]
            rules.append(
                _RuleStep(
                    group.shape,
                    group.block,
                    leaves,
                    None if all(v == 1.0 for v in w) else tensor(w).reshape(-1, 1),
                    len(group.rules),
                    _compiled(group.shape, group.block, iter(leaves)),
                )
            )

        extra = [(a.rule, a.hedges) for a in self.activations if a.hedges]
        rows_of_activation: list[int] = []
        extra_row = self.rule_count
        for a in self.activations:
            if a.hedges:
                rows_of_activation.append(extra_row)
                extra_row += 1
            else:
                rows_of_activation.append(a.rule)

        outputs: list[object] = []
        for j, out in enumerate(system.outputs):
            mine = [
                (rows_of_activation[k], a) for k, a in enumerate(self.activations) if a.output == j
            ]
            if not out.enabled or not mine:
                outputs.append(None)
                continue
            d = out.defuzzifier
            assert d is not None
            if d.kind in ir.WEIGHTED_DEFUZZIFIERS:
                outputs.append(self._weighted(j, out, mine, values, tensor))
            else:
                outputs.append(
                    PreparedIntegral(
                        self.engine,
                        out,
                        [(row, a.term, a.implication) for row, a in mine],
                        values,
                        dtype,
                        device,
                    )
                )

        dense, dense_layout = _dense(outputs, extra_row, tensor)
        bounds = [o.bound for o in outputs if isinstance(o, _WeightedOutput) and o.bound]
        clamp = self.engine.clamp
        locks = [v.lock_range if clamp is None else clamp for v in system.inputs]
        lower = upper = None
        if any(locks):
            lower = tensor([v.minimum if lock else -math.inf for v, lock in
                            zip(system.inputs, locks, strict=True)]).reshape(-1, 1)  # fmt: skip
            upper = tensor([v.maximum if lock else math.inf for v, lock in
                            zip(system.inputs, locks, strict=True)]).reshape(-1, 1)  # fmt: skip
        largest = ranges = None
        if all(locks) and all(math.isfinite(v.minimum + v.maximum) for v in system.inputs):
            largest = [max(abs(v.minimum), abs(v.maximum)) for v in system.inputs]
            ranges = [(v.minimum, v.maximum) for v in system.inputs]
        return Prepared(
            groups,
            rules,
            extra,
            outputs,
            lower,
            upper,
            len(row_of),
            values,
            self._unit_safe(groups, weights, values),
            _cost(groups, rules, outputs),
            dense,
            dense_layout,
            bounds,
            largest,
            dense_reads_inputs=any(
                isinstance(o, _WeightedOutput) and o.used_inputs for o in outputs
            ),
            ranges=ranges,
        )

    def _unit_safe(
        self, groups: list[_MembershipGroup], weights: list[float], values: FloatValues
    ) -> bool:
        for group in groups:
            if not group.form.startswith("fused"):
                return False
            for term_ref in group.terms:
                _, height = values[self._key(*term_ref)]
                if not 0.0 <= height <= 1.0:
                    return False

        for group in self.rule_groups:
            if not all(0.0 <= weights[r] <= 1.0 for r in group.rules):
                return False
            if _UNIT_NORMS.isdisjoint({group.block.conjunction}) and _uses(group.shape, "and"):
                return False
            if _UNIT_NORMS.isdisjoint({group.block.disjunction}) and _uses(group.shape, "or"):
                return False
        return True

    def _key(self, i: int, t: int) -> tuple[str, str]:
        variable = self.system.inputs[i]
        return (variable.name, variable.terms[t].name)

    def _weighted(self, j, out, mine, values, tensor) -> _WeightedOutput:  # type: ignore[no-untyped-def]
        first_rows: list[int] = []
        position: dict[str, int] = {}
        members: list[list[int]] = []
        terms: list[ir.Term] = []
        for row, a in mine:
            if a.term.name not in position:
                position[a.term.name] = len(first_rows)
                first_rows.append(row)
                members.append([])
                terms.append(a.term)
            else:
                members[position[a.term.name]].append(row)
        steps = []
        depth = max(len(m) for m in members)
        for s in range(depth):
            gs = [g for g, m in enumerate(members) if len(m) > s]
            rs = [members[g][s] for g in gs]
            single = (gs[0], rs[0]) if len(gs) == 1 else None
            steps.append((tensor(gs, torch.long), tensor(rs, torch.long), single))
        contiguous = None
        if not steps and first_rows == list(range(first_rows[0], first_rows[0] + len(first_rows))):
            contiguous = (first_rows[0], first_rows[0] + len(first_rows))
        ts_type = self.engine.weighted_types[out.name]
        n_inputs = len(self.system.inputs)
        kinds: dict[str, list[int]] = {}
        for g, term in enumerate(terms):
            count = len(values[(out.name, term.name)][0])
            stacks = term.kind == "constant" or (term.kind == "linear" and count == n_inputs + 1)
            kind = term.kind if stacks else "single"
            if ts_type == "tsukamoto":
                kind = "tsukamoto"
            kinds.setdefault(kind, []).append(g)
        parts: list[tuple[str, Tensor, object]] = []
        constants = coefficients = None
        used = sorted(
            {
                i
                for term in terms
                if term.kind == "linear"
                for i, c in enumerate(values[(out.name, term.name)][0][:n_inputs])
                if c != 0.0
            }
        )
        for kind, gs in kinds.items():
            index = tensor(gs, torch.long)
            if kind == "constant":
                data: object = tensor([values[(out.name, terms[g].name)][0][0] for g in gs])
                constants = data.reshape(-1, 1)  # type: ignore[attr-defined]
                data = constants
            elif kind == "linear":
                data = tensor([values[(out.name, terms[g].name)][0] for g in gs])
                coefficients = data  # type: ignore[assignment]
            else:
                data = [
                    (
                        terms[g],
                        [tensor(p) for p in values[(out.name, terms[g].name)][0]],
                        tensor(values[(out.name, terms[g].name)][1]),
                        self.engine.formulas.get((out.name, terms[g].name)),
                    )
                    for g in gs
                ]
            parts.append((kind, index, data))
        all_kind = None
        if len(parts) == 1 and parts[0][0] in ("constant", "linear"):
            all_kind = parts[0][0]
        dense = None
        plain_sums = not steps or (out.aggregation or "unbounded_sum") == "unbounded_sum"
        values_only = all(kind in ("constant", "linear") for kind, _, _ in parts)
        if values_only and plain_sums:
            # Constant values: the product sums w_r c_r in BLAS's order, which differs from
            # fuzzylite's by at most about (rules) ulps of max |c| (measured on the reference
            # set: within 1e-13). Linear terms of inputs factored (see `Prepared.dense`) only
            # where the bound allows: unconditionally it moved cancelling outputs of
            # `invkine1.fll` (49 rules, large coefficients) by 1e-13 to 5e-13.
            dense = []
            for row, a in mine:
                p = values[(out.name, a.term.name)][0]
                dense.append((row, [p[i] if a.term.kind == "linear" else 0.0 for i in used], p[-1]))
        bound = None
        if used:
            linear = [values[(out.name, t.name)][0] for t in terms if t.kind == "linear"]
            largest = [max((abs(p[i]) for p in linear if i < len(p) - 1), default=0.0)
                       for i in range(n_inputs)]  # fmt: skip
            bound = (len(mine), largest, max(abs(p[-1]) for p in linear))
        d = out.defuzzifier
        return _WeightedOutput(
            tensor(first_rows, torch.long),
            contiguous,
            steps,
            SNORMS[out.aggregation or "unbounded_sum"],
            parts,
            all_kind,
            constants,
            coefficients,
            d is not None and d.kind == "weighted_sum",
            used,
            dense,
            bound,
        )

    # -- evaluation ------------------------------------------------------------------------------
    def __call__(self, x: Tensor, prepared: Prepared, previous: Tensor) -> tuple[Tensor, Tensor]:
        """Outputs (N, n_outputs) and the lock-previous state, as ExactInference computes them."""
        n = x.shape[0]
        rows = prepared.block_rows
        if rows == 0:
            width = max(prepared.n_terms, self.rule_count + len(prepared.extra), 1)
            if any(isinstance(o, PreparedIntegral) for o in prepared.outputs):
                rows = max(_MIN_BLOCK_ROWS, _BLOCK_VALUES // width)
                rows = max(rows, 1 << 14)  # integrals block their own grids
            else:
                values = _WEIGHTED_BLOCK_VALUES if width <= _NARROW else _BLOCK_VALUES
                rows = max(_MIN_BLOCK_ROWS, values // width)
            prepared.block_rows = rows
        columns, copied = _columns(x)
        inside = False
        if n >= _EXTREMES_ROWS and prepared.ranges is not None:
            # Every input locked to a finite range: its extremes (two reading passes) say
            # whether clamping would change anything and whether every input is finite (NaN
            # reaches them and fails the comparisons), where the clamp and a sum are three
            # passes, two of them writing. An extreme on a zero bound is clamped all the same
            # (clamp gives the bound's sign of zero).
            lows, highs = columns.amin(dim=1).tolist(), columns.amax(dim=1).tolist()
            inside = all(
                lo <= a and b <= hi and not (a == lo == 0.0 or b == hi == 0.0)
                for (lo, hi), a, b in zip(prepared.ranges, lows, highs, strict=True)
            )
        if prepared.lower is not None and not inside:
            # clamp(x, lower, upper) as two passes: its (n, 1)-bounds kernel takes 2x as long;
            # in place on this call's own copy
            if copied:
                columns.clamp_min_(prepared.lower).clamp_max_(prepared.upper)
            else:
                columns = columns.clamp_min(prepared.lower).clamp_max_(prepared.upper)
        fits = 2
        if n and prepared.bounds and prepared.largest is None:
            # Each input's extremes say whether every input is finite (NaN and infinities
            # reach them) and bound the linear consequents' products (`_fits`). (amax and
            # amin: aminmax takes 4x as long.)
            lows, highs = columns.amin(dim=1).tolist(), columns.amax(dim=1).tolist()
            finite = all(math.isfinite(v) for v in (*lows, *highs))
            largest = [max(-a, b) for a, b in zip(lows, highs, strict=True)]
            fits = _fits(prepared, largest) if finite else 0
        else:
            # One sum says whether every input is finite (a NaN or an infinity makes it NaN or
            # infinite, as does an overflow: then the careful path, which is right either way).
            finite = n == 0 or inside or math.isfinite(float(columns.sum()))
            if prepared.bounds and prepared.largest is not None:  # inputs within their ranges
                if prepared.static_fits is None:
                    prepared.static_fits = _fits(prepared, prepared.largest)
                fits = prepared.static_fits if finite else 0
        if n > rows:  # equal blocks: 10,000 rows as 2 x 5,000, not 8,192 and 1,808
            rows = -(-n // -(-n // rows))
        if n <= rows:
            y, state = self._block(columns, prepared, previous, finite, fits)
        else:
            pieces, state = [], previous
            for start in range(0, n, rows):
                block = columns[:, start : start + rows]
                y, state = self._block(block, prepared, state, finite, fits)
                pieces.append(y)
            y = torch.cat(pieces)
        locked = self.locked
        if n and locked:
            # Between calls fuzzylite carries the last value as stored (after default and range).
            state = previous.clone()
            state[locked] = y[-1, locked]
        else:
            state = previous
        if self.engine.nan_policy == "default" and not finite:
            y = nan_rows_to_default(self.engine, x, y, stacklevel=7)
        return y, state

    def _block(
        self, columns: Tensor, prepared: Prepared, previous: Tensor, finite: bool, fits: int
    ) -> tuple[Tensor, Tensor]:
        system = self.system
        n = columns.shape[1]
        memberships = self._memberships(columns, prepared)
        degrees = self._degrees(memberships, prepared, n, columns)
        rows = []
        for rule, hedges in prepared.extra:  # conclusions' hedges act on the rule's raw degree
            d = degrees[rule]
            for h in hedges:
                d = apply_hedges(h, d)
            rows.append(d[None])
        # fuzzylite's Activated.degree setter; degrees is this call's own tensor (or a slice of
        # the memberships, which nothing reads after this), so in place.
        activated = torch.cat([degrees, *rows]) if rows else degrees
        safe = finite and prepared.unit_safe
        if not safe:
            activated.nan_to_num_(nan=0.0, posinf=1.0, neginf=0.0)
        results, states = [], []
        nan = None
        dense = safe and prepared.dense is not None and fits == 2
        sums = torch.mm(prepared.dense, activated).unbind(0) if dense else None
        rows_of_columns = columns.unbind(0) if dense and prepared.dense_reads_inputs else ()
        for j, out in enumerate(system.outputs):
            plan = prepared.outputs[j]
            if sums is not None:
                assert isinstance(plan, _WeightedOutput)
                raw = _dense_value(plan, sums, prepared.dense_layout[j], rows_of_columns)
            elif plan is None:
                if nan is None:
                    nan = columns.new_full((n,), math.nan)
                raw = nan
            elif isinstance(plan, PreparedIntegral):
                raw = plan(activated)
            else:
                raw = self._weighted_value(plan, activated, columns, finite, safe, fits)  # type: ignore[arg-type]
            if out.lock_previous:
                value, last = finalise(out, raw, previous[j])
                states.append(last)
            else:  # this call's own quotient: default and range in place, two passes at most
                own = sums is not None or isinstance(plan, _WeightedOutput)
                value = _default_and_range(out, raw, own)
                states.append(None)
            results.append(value)
        if len(results) == 1 and results[0].is_contiguous():  # a view: no copy of the column
            y = results[0].unsqueeze(1)
        else:
            y = torch.stack(results, dim=1) if results else columns.new_zeros((n, 0))
        if not self.locked:
            return y, previous
        states = [previous[j] if s is None else s for j, s in enumerate(states)]
        return y, torch.stack(states)

    def _memberships(self, columns: Tensor, prepared: Prepared) -> Tensor | None:
        pieces = []
        context = None
        for group in prepared.groups:
            if group.form == "single":
                x = columns[group.terms[0][0] : group.terms[0][0] + 1]
            elif group.span is not None:
                lo, hi, _ = group.span
                # every input in order (a grid's usual group): one view instead of two
                x = (columns if lo == 0 and hi == len(columns) else columns[lo:hi]).unsqueeze(1)
            else:
                x = columns.index_select(0, group.inputs)
            if group.form.startswith("fused"):
                y = _fused(group.kind, group.form, x, group.params, group.height)
            elif group.form == "general":
                height = group.height if group.height is not None else _one(x)
                y = membership(group.kind, x, group.params, height)
            else:
                if context is None:
                    context = _context(self.system, columns)
                y = membership(
                    group.kind, x[0], group.params, group.height, group.formula, context
                ).reshape(1, -1)
            pieces.append(y.reshape(-1, y.shape[-1]))
        if not pieces:
            return None
        return pieces[0] if len(pieces) == 1 else torch.cat(pieces)

    def _degrees(
        self, memberships: Tensor | None, prepared: Prepared, n: int, columns: Tensor
    ) -> Tensor:
        pieces = []
        for step in prepared.rules:
            if step.evaluate is not None:
                d = step.evaluate(memberships, columns)
            else:
                d = _evaluate(step.shape, step.block, iter(step.leaves), memberships, columns)
            if d.dim() > 2:  # a grid: (rows of position 1, ..., rows of position L, N)
                d = d.reshape(step.count, n)
            if step.weights is not None:
                d = step.weights * d
            if d.shape != (step.count, n):  # antecedents of constants only (any, disabled)
                d = d.expand(step.count, n).clone()  # its own memory: nan_to_num_ writes it
            pieces.append(d)
        if not pieces:
            return columns.new_zeros((0, n))
        return pieces[0] if len(pieces) == 1 else torch.cat(pieces)

    def _weighted_value(
        self,
        plan: _WeightedOutput,
        activated: Tensor,
        columns: Tensor,
        finite: bool,
        safe: bool,
        fits: int,
    ) -> Tensor:
        """fuzzylite's WeightedAverage/WeightedSum over the grouped terms. `finite`: every input
        is finite, so the inputs that only zero coefficients multiply add nothing (x * 0 is
        +-0: at most the sign of an exact zero result differs); `safe`: degrees stay finite
        when combined, so no nan_to_num is needed; `fits` (`_fits`) from 1 on: linear terms'
        values may be one matrix product."""
        if plan.contiguous is not None:
            lo, hi = plan.contiguous
            w = activated[lo:hi]
        else:
            w = activated.index_select(0, plan.first)
            for groups, rows, single in plan.steps:
                if single is not None:  # one group: rows as views, no selections
                    g, r = single
                    combined = plan.snorm(w[g], activated[r])
                    if not safe:
                        combined.nan_to_num_(nan=0.0, posinf=1.0, neginf=0.0)
                    w[g] = combined
                    continue
                combined = plan.snorm(w.index_select(0, groups), activated.index_select(0, rows))
                if not safe:
                    combined.nan_to_num_(nan=0.0, posinf=1.0, neginf=0.0)
                w.index_copy_(0, groups, combined)
        used = plan.used_inputs if finite else None
        if plan.all_kind == "constant":
            products = w * plan.constants
        elif plan.all_kind == "linear":
            products = _linear(plan.coefficients, columns, used, fits > 0)  # type: ignore[arg-type]
            products = products.mul_(w) if products.shape == w.shape else products * w
        else:
            z = torch.empty_like(w)
            for kind, groups, data in plan.parts:
                if kind == "constant":
                    z.index_copy_(0, groups, data.expand(-1, w.shape[1]))  # type: ignore[attr-defined]
                elif kind == "linear":
                    values = _linear(data, columns, used, fits > 0)  # type: ignore[arg-type]
                    z.index_copy_(0, groups, values.expand(-1, w.shape[1]))
                else:
                    context = _context(self.system, columns)
                    for g, (term, params, height, formula) in zip(
                        groups.tolist(),
                        data,  # type: ignore[arg-type]
                        strict=True,
                    ):
                        if kind == "tsukamoto":
                            z[g] = tsukamoto(term.kind, w[g], params, height)
                        else:
                            z[g] = membership(term.kind, w[g], params, height, formula, context)
            products = w * z
        weighted_sum = products.sum(dim=0)
        weights = w.sum(dim=0)
        y = weighted_sum / weights
        if plan.weighted_sum:
            y = y * weights
        return y


def _default_and_range(out: ir.OutputVariable, raw: Tensor, own: bool) -> Tensor:
    """`inference.finalise` for an output without lock-previous, with no gradient to keep: NaN
    to the default by one nan_to_num (infinities kept), then the range; in place where `raw`
    is this call's own tensor (`own`)."""
    value = raw
    if not math.isnan(out.default):
        if own:
            value = value.nan_to_num_(nan=out.default, posinf=math.inf, neginf=-math.inf)
        else:
            value = torch.nan_to_num(value, nan=out.default, posinf=math.inf, neginf=-math.inf)
        own = True
    if out.lock_range:
        clamp = value.clamp_ if own else value.clamp
        value = clamp(out.minimum, out.maximum)
    return value


def _dense(
    outputs: list[object], width: int, tensor: Callable[..., Tensor]
) -> tuple[Tensor | None, list[int]]:
    """`Prepared.dense` and its layout, or (None, []) where some output cannot use it. Per
    output the rows: sum_r w_r c_ri for each input it reads, sum_r w_r d_r, sum_r w_r."""
    if not outputs or not all(isinstance(o, _WeightedOutput) and o.dense for o in outputs):
        return None, []
    matrix: list[list[float]] = []
    layout = []
    for plan in outputs:
        assert isinstance(plan, _WeightedOutput) and plan.dense is not None
        used = plan.used_inputs
        rows = [[0.0] * width for _ in range(len(used) + 2)]
        for row, coefficients, constant in plan.dense:  # two conclusions of a rule add up
            for k, c in enumerate(coefficients):
                rows[k][row] += c
            rows[-2][row] += constant
            rows[-1][row] += 1.0
        layout.append(len(matrix))
        matrix.extend(rows)
    return tensor(matrix), layout


# The largest difference from fuzzylite's order of sums that a matrix product of linear
# consequents may make (see `_fits`): exact mode agrees with fuzzylite to about 1e-14.
_PRODUCT_ERROR = 1e-14


def _fits(prepared: Prepared, largest: list[float]) -> int:
    """Which matrix products may compute the linear consequents for inputs of at most
    `largest` magnitude (per input): 2, the weighted sums factored, sum_r w_r (c_r . x + d_r)
    as sum_i x_i (sum_r w_r c_ri) + sum_r w_r d_r (`Prepared.dense`); 1, the values
    c_r . x + d_r alone (BLAS's order, fused multiply-adds); 0, neither. With S the largest
    |c_r| . |x| + |d_r|, the values differ from fuzzylite's left-to-right sums by at most
    about 2 (n + 1) ulps of S for n inputs, the factored output by 2 (k + n + 2) ulps of S for
    k activations (either order's own rounding error); each is used where that is at most
    `_PRODUCT_ERROR`. Coefficients that cancel at a large scale keep fuzzylite's order (1e6
    coefficients moved a 0.5 output by 9e-10 otherwise)."""
    n = len(largest)
    fits = 2
    for count, coefficients, constant in prepared.bounds:
        scale = constant + sum(c * v for c, v in zip(coefficients, largest, strict=True))
        if 2 * (n + 1) * 2.0**-52 * scale > _PRODUCT_ERROR:
            return 0
        if 2 * (count + n + 2) * 2.0**-52 * scale > _PRODUCT_ERROR:
            fits = 1
    return fits


def _dense_value(
    plan: _WeightedOutput, sums: tuple[Tensor, ...], first: int, columns: tuple[Tensor, ...]
) -> Tensor:
    """An output from its rows of `Prepared.dense` times the degrees (see there): `sums` and
    `columns` as rows (`unbind`: one call for all the views)."""
    used = plan.used_inputs
    weights = sums[first + len(used) + 1]
    numerator = sums[first + len(used)]
    if used:  # the first product a new tensor, the others added in place (the same roundings)
        numerator = torch.addcmul(numerator, columns[used[0]], sums[first])
        for k in range(1, len(used)):
            numerator.addcmul_(columns[used[k]], sums[first + k])
        y = numerator.div_(weights)
    else:
        y = numerator / weights
    return y.mul_(weights) if plan.weighted_sum else y


def _fusable(kind: str, p: list[float]) -> str | None:
    """The short form that computes a term's fuzzylite value exactly (see `_fused`), if any:
    "fused", or for a triangle or trapezoid with a vertical side "fused_left" (a == b) or
    "fused_right" (b == c, c == d)."""
    if not all(math.isfinite(v) for v in p):
        return None
    simple = {
        "gaussian": lambda: p[1] != 0.0,
        "ramp": lambda: p[0] != p[1],
        "sigmoid": lambda: True,
        "bell": lambda: p[1] != 0.0 and p[2] != 0.0,
        "s_shape": lambda: p[0] < p[1],
        "z_shape": lambda: p[0] < p[1],
        "pi_shape": lambda: p[0] < p[1] and p[2] < p[3],
    }
    if kind in simple:
        return "fused" if simple[kind]() else None
    if kind == "triangle":
        a, b, c = p
        return ("fused" if a < b < c else "fused_left" if a == b < c
                else "fused_right" if a < b == c else None)  # fmt: skip
    if kind == "trapezoid":
        a, b, c, d = p
        if not b <= c:
            return None
        return ("fused" if a < b and c < d else "fused_left" if a == b and c < d
                else "fused_right" if a < b and c == d else None)  # fmt: skip
    return None


def _fused_parameters(
    kind: str, columns: list[tuple[float, ...]], form: str = "fused"
) -> tuple[str, list[tuple[float, ...]]]:
    """The parameters `_fused` reads, computed once: the same floats fuzzylite's formula
    computes on the way (b - a, 2 sigma^2, ...), and reciprocals where they are exact."""
    if kind == "gaussian":
        # exp(-(x - mean)^2 / (2 sigma^2)), the quotient's sign moved to the divisor:
        # (-a) / b == a / (-b) exactly; sigma ** 2 rounds like torch's sigma * sigma.
        divisors = tuple(-(2.0 * v**2) for v in columns[1])
        if all(_power_of_two(abs(v)) for v in divisors):  # a / 2^k == a * 2^-k: no division
            return "fused_reciprocal", [columns[0], tuple(1.0 / v for v in divisors)]
        return "fused", [columns[0], divisors]
    if kind == "sigmoid":
        return "fused", [columns[0], tuple(-v for v in columns[1])]
    if kind == "bell":
        return "fused", [columns[0], columns[1], tuple(2.0 * v for v in columns[2])]
    if kind in ("s_shape", "z_shape"):
        return "fused", _shape_parameters(*columns)
    if kind == "pi_shape":
        return "fused", _shape_parameters(*columns[:2]) + _shape_parameters(*columns[2:])
    if kind == "ramp":
        # (s - x) / (s - e) is (x - s) / (e - s) exactly: both signs flip. One formula for
        # both directions, clamped to [0, 1] where fuzzylite has its 0 and 1 branches.
        spans = [tuple(e - s for s, e in zip(columns[0], columns[1], strict=True))]
        if all(_power_of_two(abs(v)) for v in spans[0]):
            return "fused_reciprocal", [columns[0], tuple(1.0 / v for v in spans[0])]
        return "fused", [columns[0], spans[0]]
    # triangle (a, b, c) / trapezoid (a, b, c, d): a, b - a, last, last - before
    first, second = columns[0], columns[1]
    last, before = columns[-1], columns[-2]
    rise = tuple(b - a for a, b in zip(first, second, strict=True))
    fall = tuple(d - c for c, d in zip(before, last, strict=True))
    if form == "fused_left":  # the vertical side's span (0) is never read: 1 keeps it harmless
        rise = tuple(1.0 for _ in rise)
    elif form == "fused_right":
        fall = tuple(1.0 for _ in fall)
    if all(_power_of_two(v) for v in (*rise, *fall)):
        # x / 2^k and x * 2^-k round the same exact value: the cheaper operation. Scaling by
        # 2^-k is exact, so (x - a) 2^-k == x 2^-k - a 2^-k as rounded: each arm is one
        # multiply-add, x r + (-a r) and x (-r') + last r' (exact products: a fused multiply-add
        # rounds the same sum).
        rise = tuple(1.0 / v for v in rise)
        fall = tuple(1.0 / v for v in fall)
        form += "_reciprocal"
        offsets = (
            tuple(-a * r for a, r in zip(first, rise, strict=True)),
            tuple(-r for r in fall),
            tuple(e * r for e, r in zip(last, fall, strict=True)),
        )
        return form, [first, rise, last, fall, *offsets]
    return form, [first, rise, last, fall]


def _shape_parameters(
    starts: tuple[float, ...], ends: tuple[float, ...]
) -> list[tuple[float, ...]]:
    pairs = list(zip(starts, ends, strict=True))
    return [starts, ends, tuple(e - s for s, e in pairs), tuple(0.5 * (s + e) for s, e in pairs)]


def _fused(kind: str, form: str, x: Tensor, params: list[Tensor], height: Tensor | None) -> Tensor:
    """Memberships of terms with `_fusable` parameters, bit for bit fuzzylite's.

    NaN inputs propagate through each formula, which is what fuzzylite's NaN guard gives;
    infinite inputs reach the same 0 or 1. `height` None: every height is 1.
    """
    if kind == "pi_shape":  # h * s_shape(bl, tl) * z_shape(tr, br), in that order
        y = _fused("s_shape", form, x, params[:4], height)
        return y.mul_(_fused("z_shape", form, x, params[4:], None))
    if kind == "sigmoid":  # h / (1 + exp(-slope (x - inflection))): the height divides
        inflection, negative_slope = params
        y = x - inflection
        y.mul_(negative_slope).exp_().add_(1.0)
        return torch.div(1.0 if height is None else height, y, out=y)
    y = _fused_unit(kind, form, x, params)
    return y if height is None else y.mul_(height)


def _fused_unit(kind: str, form: str, x: Tensor, params: list[Tensor]) -> Tensor:
    reciprocal = form.endswith("_reciprocal")
    if kind == "gaussian":
        mean, divisor = params
        y = _squared_difference(x, mean)
        return (y.mul_ if reciprocal else y.div_)(divisor).exp_()
    if kind == "bell":  # 1 / (1 + |(x - c) / w| ^ 2s)
        center, width, exponent = params
        y = x - center
        y.div_(width).abs_().pow_(exponent).add_(1.0)
        return torch.div(1.0, y, out=y)
    if kind in ("s_shape", "z_shape"):
        # fuzzylite's branches: 0 (1) up to s, 2 r^2 (1 - 2 r^2) up to the middle with
        # r = (x - s) / (e - s), then 1 - 2 r^2 (2 r^2) with r = (x - e) / (e - s), 1 (0) from e
        # on. Clamping r to its side of 0 gives the outer branches' 0 and 1 exactly.
        start, end, span, middle = params
        low = x - start
        low.div_(span).clamp_(min=0.0)
        low.mul_(low).mul_(2.0)
        high = x - end
        high.div_(span).clamp_(max=0.0)
        high.mul_(high).mul_(2.0)
        if kind == "s_shape":
            return torch.where(x <= middle, low, high.neg_().add_(1.0))
        return torch.where(x < middle, low.neg_().add_(1.0), high)
    if kind == "ramp":  # clamp((x - s) / (e - s), 0, 1)
        start, span = params
        y = x - start
        (y.mul_ if reciprocal else y.div_)(span)
        return y.clamp_(0.0, 1.0)
    # triangle, trapezoid: min((x - a) / (b - a), (last - x) / (last - before)) in [0, 1]; with
    # a vertical side, the other arm in [0, 1] and 0 beyond the vertical side (fuzzylite's
    # x < a and x > last branches come first)
    reciprocal = form.endswith("_reciprocal")
    if reciprocal:
        a, rise, end, _, offset, negative_fall, fall_offset = params
        if form.startswith("fused_left"):
            y = torch.addcmul(fall_offset, x, negative_fall)
            return y.clamp_(0.0, 1.0).masked_fill_(x < a, 0.0)
        y = torch.addcmul(offset, x, rise)
        if form.startswith("fused_right"):
            return y.clamp_(0.0, 1.0).masked_fill_(x > end, 0.0)
        torch.minimum(y, torch.addcmul(fall_offset, x, negative_fall), out=y)
        return y.clamp_(0.0, 1.0)
    a, rise, end, fall = params
    if form.startswith("fused_left"):
        y = end - x
        (y.mul_ if reciprocal else y.div_)(fall)
        return y.clamp_(0.0, 1.0).masked_fill_(x < a, 0.0)
    y = x - a
    (y.mul_ if reciprocal else y.div_)(rise)
    if form.startswith("fused_right"):
        return y.clamp_(0.0, 1.0).masked_fill_(x > end, 0.0)
    down = end - x
    (down.mul_ if reciprocal else down.div_)(fall)
    torch.minimum(y, down, out=y)
    return y.clamp_(0.0, 1.0)


def _squared_difference(x: Tensor, mean: Tensor) -> Tensor:
    """(x - mean)^2 broadcast, in one pass: mse_loss without reduction computes each value as
    d * d with d = x - mean, the same two roundings as the two operations (NaN and infinities
    alike), where a subtraction then a square are two passes over the (terms, N) matrix."""
    if _MSE is not None:
        return _MSE(x, mean, 0)  # 0: no reduction
    y = x - mean
    return y.mul_(y)


_MSE = getattr(torch._C._nn, "mse_loss", None)


def _grid_leaves(rows: list[list[int]], tensor: Callable[..., Tensor]) -> list[_LeafRows] | None:
    """Leaves as broadcast views when the rules are every combination of the positions' rows
    in lexicographic order (a grid partition, ANFIS-style): each proposition is then evaluated
    on its input's few terms instead of once per rule."""
    if not rows:
        return None
    distinct = [list(dict.fromkeys(r)) for r in rows]
    sizes = [len(d) for d in distinct]
    if math.prod(sizes) != len(rows[0]):
        return None
    for r in range(len(rows[0])):
        rest = r
        for k in reversed(range(len(rows))):
            if distinct[k][rest % sizes[k]] != rows[k][r]:
                return None
            rest //= sizes[k]
    leaves = []
    for k, d in enumerate(distinct):
        view = tuple(size if j == k else 1 for j, size in enumerate(sizes))
        if d == list(range(d[0], d[0] + len(d))):
            leaves.append(_LeafRows(None, d[0], d[0] + len(d), view))
        else:
            leaves.append(_LeafRows(tensor(d, torch.long), 0, 0, view))
    return leaves


def _cost(groups: list[_MembershipGroup], rules: list[_RuleStep], outputs: list[object]) -> int:
    """Element operations per row, roughly: a dozen per membership (fused forms fewer), two
    per proposition, a grid's resolution per activation for the integrals that sweep it."""
    cost = sum(len(g.terms) * (8 if g.form.startswith("fused") else 25) for g in groups)
    cost += sum(2 * step.count * max(len(step.leaves), 1) for step in rules)
    for plan in outputs:
        if isinstance(plan, PreparedIntegral):
            terms = len(plan.parts)
            if plan.levels is not None:
                cost += 20 * terms * (1 << terms)
            elif plan.plan is not None and plan.plan.disjoint() and plan.d.kind == "centroid":
                cost += 20 * terms
            else:
                cost += 4 * plan.x.shape[1] * terms
        elif plan is not None:
            cost += 8 * plan.first.numel()  # type: ignore[attr-defined]
    return cost


# Norms that map [0, 1] x [0, 1] into [0, 1] (so finite degrees stay finite): all but the sum.
_UNIT_NORMS = frozenset((*ir.TNORMS, *ir.SNORMS)) - {"unbounded_sum"}


def _uses(shape: Shape, operator: str) -> bool:
    if shape[0] == operator:
        return True
    if shape[0] == "not":
        return _uses(shape[1], operator)
    if shape[0] in ("and", "or"):
        return _uses(shape[1], operator) or _uses(shape[2], operator)
    return False


def _power_of_two(v: float) -> bool:
    mantissa, exponent = math.frexp(v)
    return mantissa == 0.5 and -1000 < exponent < 1000


def _span(inputs: list[int]) -> tuple[int, int, int] | None:
    """(lo, hi, repeat) when `inputs` is lo repeated `repeat` times, then lo + 1, ... hi - 1."""
    if not inputs:
        return None
    lo = inputs[0]
    repeat = inputs.count(lo)
    if len(inputs) % repeat:
        return None
    hi = lo + len(inputs) // repeat
    expected = [i for i in range(lo, hi) for _ in range(repeat)]
    return (lo, hi, repeat) if inputs == expected else None


def _one(x: Tensor) -> Tensor:
    return torch.ones((), dtype=x.dtype, device=x.device)


def _columns(x: Tensor) -> tuple[Tensor, bool]:
    """(N, n) -> (n, N), contiguous, and whether that is a copy (False: it shares `x`'s memory,
    for one input or one row). numpy transposes small inner dimensions several times faster
    than torch's strided copy on the CPU."""
    if x.is_cpu and x.dtype in (torch.float64, torch.float32):
        array = (x.detach() if x.requires_grad else x).numpy().T
        columns = np.ascontiguousarray(array)
        return torch.from_numpy(columns), columns is not array
    columns = x.t()
    return columns.contiguous(), not columns.is_contiguous()


def _context(system: ir.FuzzySystem, columns: Tensor) -> Context:
    values = {v.name: columns[i] for i, v in enumerate(system.inputs)}
    nan = columns.new_full((columns.shape[1],), math.nan)
    for out in system.outputs:
        values[out.name] = nan  # fuzzylite restarts: outputs hold NaN until defuzzified
    return Context(columns.t(), values)


# Linear consequents from which one matrix product computes them: the 2n passes over (terms, N)
# cost 4-5x the product with many terms (measured at 16 to 625 terms) and 1.8x with 4 terms of
# 2 inputs (37 against 20 us at 10,000 rows). The product sums in BLAS's order (with fused
# multiply-adds): within an ulp or two of each value's fuzzylite's left-to-right sum, used where
# `_fits` bounds that by 1e-14.
_PRODUCT_TERMS = 1


def _linear(
    coefficients: Tensor, columns: Tensor, used: list[int] | None, product: bool = False
) -> Tensor:
    """(terms, N) values of linear terms, each summed left to right as `membership.linear`
    (or, with `product` (`_fits` allows it) for `_PRODUCT_TERMS` terms and more, by one matrix
    product); `used`: the only inputs to read (the rest have zero coefficients and finite
    values), and (terms, 1) constants when that is none."""
    n = columns.shape[0]
    inputs = range(n) if used is None else used
    constant = coefficients[:, n : n + 1]
    if not inputs:
        return constant if used is not None else constant.expand(-1, columns.shape[1])
    if product and coefficients.shape[0] >= _PRODUCT_TERMS:
        return torch.addmm(constant, coefficients[:, :n], columns)
    first, *rest = inputs
    z = columns[first : first + 1] * coefficients[:, first : first + 1]
    for i in rest:
        z.add_(columns[i : i + 1] * coefficients[:, i : i + 1])
    z.add_(constant)
    return z


def _compiled(
    shape: Shape, block: ir.RuleBlock, leaves
) -> Callable[[Tensor | None, Tensor], Tensor]:  # type: ignore[no-untyped-def]
    """`_evaluate` of one shape as closures, its branches chosen once instead of every call."""
    kind = shape[0]
    if kind == "term":
        leaf = next(leaves)
        hedges = shape[1]
        view = None if leaf.view is None else (*leaf.view, -1)
        lo, hi, index = leaf.lo, leaf.hi, leaf.index

        def term(memberships, columns):  # type: ignore[no-untyped-def]
            d = memberships[lo:hi] if index is None else memberships.index_select(0, index)
            if view is not None:
                d = d.view(view)
            return apply_hedges(hedges, d) if hedges else d

        return term
    if kind in ("any", "zero"):
        return lambda memberships, columns: _evaluate(shape, block, iter(()), None, columns)
    if kind == "not":
        operand = _compiled(shape[1], block, leaves)
        return lambda memberships, columns: 1 - operand(memberships, columns)
    left = _compiled(shape[1], block, leaves)
    right = _compiled(shape[2], block, leaves)
    norm = TNORMS[block.conjunction or ""] if kind == "and" else SNORMS[block.disjunction or ""]
    return lambda memberships, columns: norm(
        left(memberships, columns), right(memberships, columns)
    )


def _evaluate(shape: Shape, block: ir.RuleBlock, leaves, memberships, columns) -> Tensor:  # type: ignore[no-untyped-def]
    kind = shape[0]
    if kind == "term":
        leaf = next(leaves)
        if leaf.index is None:
            d = memberships[leaf.lo : leaf.hi]
        else:
            d = memberships.index_select(0, leaf.index)
        if leaf.view is not None:
            d = d.view(*leaf.view, d.shape[-1])
        return apply_hedges(shape[1], d) if shape[1] else d
    if kind == "any":
        nan = columns.new_full((1, 1), math.nan)
        return apply_hedges(shape[1], nan)
    if kind == "zero":
        return columns.new_zeros((1, 1))
    if kind == "not":
        return 1 - _evaluate(shape[1], block, leaves, memberships, columns)
    left = _evaluate(shape[1], block, leaves, memberships, columns)
    right = _evaluate(shape[2], block, leaves, memberships, columns)
    if kind == "and":
        return TNORMS[block.conjunction or ""](left, right)
    return SNORMS[block.disjunction or ""](left, right)

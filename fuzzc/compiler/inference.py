"""Inference: how fuzzy rules turn inputs into outputs, in the two modes the compiler offers.

`ExactInference` follows pyfuzzylite 8.0.6's `Engine.process` to the letter: rule blocks in order,
every activation method, implication and aggregation operators, outputs chained into later
antecedents (a rule reads an output's aggregated activation degree of a term, including rules
earlier in the same block, as fuzzylite's sequential activation does), integral defuzzifiers on
a grid evaluated for the whole batch at once, weighted defuzzifiers with Takagi-Sugeno and
Tsukamoto consequents, lock-previous, default and lock-range, in that order.

`SmoothInference` is the fast differentiable form used for learning; see its docstring for how
it differs from exact.

Both receive the current (constrained) term parameters and rule weights from the compiled module
(`fuzzc.compiler.compile.FuzzyModule`) at each call, so gradients reach the module's parameters.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import torch
from torch import Tensor

from fuzzc import ir
from fuzzc.compiler import expression
from fuzzc.compiler.membership import MONOTONIC, TAKAGI_SUGENO, Context, membership, tsukamoto
from fuzzc.compiler.norms import HEDGES, SNORMS, TNORMS, Norm, apply_hedges
from fuzzc.errors import FuzzcError

# (variable, term) -> (parameters in kind order, height)
TermValues = Mapping[tuple[str, str], tuple[list[Tensor], Tensor]]

# Rows of one chunk of an integral defuzzification: rows x resolution stays around 8M values.
_GRID_BUDGET = 1 << 23


@dataclass
class Trace:
    """Why the outputs are what they are, for every row of the batch.

    `memberships[input]` is (N, n_terms) in declaration order; `firing` is (N, n_rules) with the
    activation degree of every rule (weight times antecedent; normalised under proportional
    activation), columns in system order and labelled by `rules`; `fell_back` is (N, n_outputs):
    True where an output took its default (or the previous value) because no rule fired or an
    input it reads was NaN.
    """

    memberships: dict[str, Tensor]
    firing: Tensor
    rules: tuple[str, ...]
    fell_back: Tensor
    outputs: tuple[str, ...] = ()

    @staticmethod
    def concat(traces: list[Trace]) -> Trace:
        first = traces[0]
        if len(traces) == 1:
            return first
        return Trace(
            {k: torch.cat([t.memberships[k] for t in traces]) for k in first.memberships},
            torch.cat([t.firing for t in traces]),
            first.rules,
            torch.cat([t.fell_back for t in traces]),
            first.outputs,
        )


def rule_labels(system: ir.FuzzySystem) -> tuple[str, ...]:
    labels = []
    for b, block in enumerate(system.rule_blocks):
        for r, rule in enumerate(block.rules):
            labels.append(rule.name or f"{block.name or b}.{r}")
    return tuple(labels)


def engine_type(system: ir.FuzzySystem) -> str:
    """The engine type fuzzylite infers (`Engine.infer_type`), from the outputs' defuzzifiers."""
    outputs = system.outputs
    if not outputs:
        return "Unknown"
    kinds = [o.defuzzifier.kind if o.defuzzifier else None for o in outputs]
    if all(k in ir.INTEGRAL_DEFUZZIFIERS for k in kinds):
        blocks = system.rule_blocks
        if blocks and all(b.implication == "algebraic_product" for b in blocks):
            return "Larsen"
        return "Mamdani"
    weighted = all(k in ir.WEIGHTED_DEFUZZIFIERS for k in kinds)
    if weighted:
        types = {_variable_weighted_type(o) for o in outputs}
        if types == {"takagi_sugeno"}:
            return "TakagiSugeno"
        if types == {"tsukamoto"}:
            return "Tsukamoto"
        if types == {"automatic"}:
            return "InverseTsukamoto"
    if all(kinds):
        return "Hybrid"
    return "Unknown"


def _term_type(kind: str) -> str:
    if kind in TAKAGI_SUGENO:
        return "takagi_sugeno"
    if kind in MONOTONIC:
        return "tsukamoto"
    return "automatic"


def _variable_weighted_type(output: ir.OutputVariable) -> str | None:
    # WeightedDefuzzifier.infer_type(variable) as Engine.infer_type calls it: an explicit type
    # only counts when it matches the terms (fuzzylite compares the inferred type).
    types = {_term_type(t.kind) for t in output.terms}
    if len(types) == 1:
        return types.pop()
    return "automatic" if not types else None


def term_of(variable: ir.InputVariable | ir.OutputVariable, name: str) -> ir.Term:
    """The term a rule means by `name`: with repeated names, the last (fuzzylite's lookup)."""
    for term in reversed(variable.terms):
        if term.name == name:
            return term
    raise FuzzcError(f"variable {variable.name!r} has no term {name!r}", variable.span)


def _nan_to_num(degree: Tensor) -> Tensor:
    # fuzzylite's Activated.degree setter.
    return torch.nan_to_num(degree, nan=0.0, posinf=1.0, neginf=0.0)


@dataclass
class _Activated:
    """A term of an output activated by a rule: fuzzylite's `Activated`, with a row mask."""

    term: ir.Term
    degree: Tensor  # (N,)
    implication: str | None
    mask: Tensor | None  # (N,) bool: rows where the rule triggered; None = every row


@dataclass
class _Fuzzy:
    """An output's fuzzy value while rules fire: fuzzylite's `Aggregated` term."""

    output: ir.OutputVariable
    terms: list[_Activated] = field(default_factory=list)

    def grouped(self) -> dict[str, tuple[ir.Term, Tensor, Tensor | None]]:
        """Degrees per term name, combined with the aggregation (or the unbounded sum).

        The third value is the rows where some rule activated the term; None means every row
        (rules without a mask, as under general activation), which spares the row selections.
        """
        snorm = SNORMS[self.output.aggregation or "unbounded_sum"]
        groups: dict[str, tuple[ir.Term, Tensor, Tensor | None]] = {}
        for activated in self.terms:
            d, mask = activated.degree, activated.mask
            if activated.term.name not in groups:
                first = d if mask is None else torch.where(mask, d, 0.0)
                groups[activated.term.name] = (activated.term, first, mask)
                continue
            term, g, has = groups[activated.term.name]
            combined = _nan_to_num(snorm(g, d))
            if has is not None:
                combined = torch.where(has, combined, d)
            if mask is not None:
                combined = torch.where(mask, combined, g)
            both = None if has is None or mask is None else has | mask
            groups[term.name] = (term, combined, both)
        return groups

    def activation_degree(self, term: str, like: Tensor) -> Tensor:
        group = self.grouped().get(term)
        return group[1] if group is not None else torch.zeros_like(like)


class ExactInference:
    """pyfuzzylite 8.0.6's engine, batched over rows (see the module docstring).

    `clamp` overrides every input's lock-range when not None. `nan_policy`: "default" replaces the
    outputs of rows whose inputs hold NaN by the declared default and warns (fuzzc's semantics);
    "propagate" keeps what fuzzylite computes (NaN or inf where the reference has them).
    """

    def __init__(
        self, system: ir.FuzzySystem, clamp: bool | None = None, nan_policy: str = "default"
    ) -> None:
        if nan_policy not in ("default", "propagate"):
            raise ValueError(f"nan_policy must be 'default' or 'propagate', not {nan_policy!r}")
        self.system = system
        self.clamp = clamp
        self.nan_policy = nan_policy
        self.rules = rule_labels(system)
        self.formulas: dict[tuple[str, str], expression.Node] = {}
        for variable in (*system.inputs, *system.outputs):
            for term in variable.terms:
                if term.kind == "function":
                    self.formulas[(variable.name, term.name)] = expression.parse_formula(
                        term.formula or "", term.span
                    )
        self.weighted_types = {o.name: self._weighted_type(o) for o in system.outputs}
        self._check_operators()
        self.dependencies = _input_dependencies(system)

    # -- compile-time checks -------------------------------------------------------------------
    def _weighted_type(self, output: ir.OutputVariable) -> str:
        d = output.defuzzifier
        if d is None or d.kind not in ir.WEIGHTED_DEFUZZIFIERS:
            return ""
        if d.ts_type in ("takagi_sugeno", "tsukamoto"):
            return d.ts_type
        if d.ts_type == "inverse_tsukamoto":
            return "automatic"
        # Automatic: fuzzylite infers from the activated terms, i.e. the consequents that fire.
        kinds = {
            _term_type(term_of(output, p.term).kind)
            for block in self.system.rule_blocks
            if block.enabled
            for rule in block.rules
            if rule.enabled
            for p in rule.consequents
            if p.variable == output.name and p.term is not None
        }
        if len(kinds) > 1:
            raise FuzzcError(
                f"output {output.name!r}: its weighted defuzzifier cannot infer one type from "
                f"consequent terms of mixed kinds ({', '.join(sorted(kinds))})",
                output.span,
                hint="declare the type, e.g. `weighted_average takagi_sugeno`",
            )
        return kinds.pop() if kinds else "automatic"

    def _check_operators(self) -> None:
        for block in self.system.rule_blocks:
            for rule in block.rules:
                for node in _operators(rule.antecedent):
                    if isinstance(node, ir.And) and block.conjunction is None:
                        raise FuzzcError(
                            f"rule block {block.name!r} uses 'and' but declares no conjunction",
                            node.span or rule.span,
                        )
                    if isinstance(node, ir.Or) and block.disjunction is None:
                        raise FuzzcError(
                            f"rule block {block.name!r} uses 'or' but declares no disjunction",
                            node.span or rule.span,
                        )
                for p in rule.consequents:
                    out = self.system.output(p.variable)
                    integral = out.defuzzifier and out.defuzzifier.kind in ir.INTEGRAL_DEFUZZIFIERS
                    if integral and block.implication is None and block.enabled:
                        raise FuzzcError(
                            f"rule block {block.name!r} concludes on {out.name!r}, whose "
                            "defuzzifier integrates, but declares no implication",
                            rule.span or block.span,
                        )
                    if integral and out.aggregation is None and block.enabled:
                        raise FuzzcError(
                            f"output {out.name!r} integrates its fuzzy set but has no aggregation",
                            out.span,
                        )
        for out in self.system.outputs:
            if out.enabled and out.defuzzifier is None:
                raise FuzzcError(f"output {out.name!r} has no defuzzifier", out.span)

    # -- evaluation ----------------------------------------------------------------------------
    def __call__(
        self,
        x: Tensor,
        terms: TermValues,
        weights: Tensor,
        previous: Tensor,
    ) -> tuple[Tensor, Trace, Tensor]:
        """Evaluate a batch; `previous` (n_outputs,) carries lock-previous state between calls.

        Returns outputs (N, n_outputs), the trace and the new lock-previous state.
        """
        outputs = self.system.outputs
        rows = _GRID_BUDGET // max([_resolution(o) for o in outputs] + [1])
        ys, traces, state = [], [], previous
        for start in range(0, max(x.shape[0], 1), max(rows, 1)):
            y, trace, state = self._chunk(x[start : start + rows], terms, weights, state)
            ys.append(y)
            traces.append(trace)
        y = torch.cat(ys) if len(ys) > 1 else ys[0]
        trace = Trace.concat(traces)
        if y.shape[0]:
            # Between calls fuzzylite carries the last value as stored (after default and range).
            locked = torch.tensor([o.lock_previous for o in outputs], device=y.device)
            state = torch.where(locked, y[-1].detach(), previous) if outputs else previous
        if self.nan_policy == "default":
            y, trace = self._nan_inputs(x, y, trace)
        return y, trace, state

    def _nan_inputs(self, x: Tensor, y: Tensor, trace: Trace) -> tuple[Tensor, Trace]:
        y, hits = _nan_rows(self, x, y)
        if hits is not None:
            fell_back = trace.fell_back.clone()
            for j, hit in hits.items():
                fell_back[:, j] |= hit
            trace.fell_back = fell_back
        return y, trace

    def _chunk(
        self, x: Tensor, terms: TermValues, weights: Tensor, previous: Tensor
    ) -> tuple[Tensor, Trace, Tensor]:
        system = self.system
        n = x.shape[0]
        nan = torch.full((n,), math.nan, dtype=x.dtype, device=x.device)
        values: dict[str, Tensor] = {}
        columns = []
        for i, variable in enumerate(system.inputs):
            v = x[:, i]
            lock = variable.lock_range if self.clamp is None else self.clamp
            if lock:
                v = torch.clamp(v, variable.minimum, variable.maximum)
            values[variable.name] = v
            columns.append(v)
        inputs = torch.stack(columns, dim=1) if columns else x[:, :0]
        for out in system.outputs:
            values[out.name] = nan  # fuzzylite restarts: outputs hold NaN until defuzzified
        context = Context(inputs, values)
        evaluator = _Evaluator(self, terms, context, nan)

        fuzzy = {out.name: _Fuzzy(out) for out in system.outputs}
        firing: list[Tensor] = []
        index = 0
        for block in system.rule_blocks:
            count = len(block.rules)
            block_weights = weights[index : index + count]
            index += count
            if not block.enabled:
                firing.extend(torch.zeros_like(nan) for _ in block.rules)
                continue
            firing.extend(evaluator.activate(block, block_weights, fuzzy))

        results, fell_back, state = [], [], []
        for j, out in enumerate(system.outputs):
            raw = self._defuzzify(out, fuzzy[out.name], evaluator) if out.enabled else nan
            fell_back.append(torch.isnan(raw))
            value, last = finalise(out, raw, previous[j])
            values[out.name] = value
            results.append(value)
            state.append(last)
        memberships = {
            v.name: torch.stack([evaluator.input_membership(v, t) for t in v.terms], dim=1)
            if v.terms
            else inputs[:, :0]
            for v in system.inputs
        }
        trace = Trace(
            memberships,
            torch.stack(firing, dim=1) if firing else inputs[:, :0],
            self.rules,
            torch.stack(fell_back, dim=1)
            if fell_back
            else torch.zeros((n, 0), dtype=torch.bool, device=x.device),
            tuple(o.name for o in system.outputs),
        )
        y = torch.stack(results, dim=1) if results else x[:, :0]
        return y, trace, torch.stack(state) if state else previous

    def _defuzzify(self, out: ir.OutputVariable, fuzzy: _Fuzzy, ev: _Evaluator) -> Tensor:
        d = out.defuzzifier
        assert d is not None
        if d.kind in ir.WEIGHTED_DEFUZZIFIERS:
            return _weighted(d.kind, self.weighted_types[out.name], out, fuzzy, ev)
        return _integral(d, out, fuzzy, ev)


class _Evaluator:
    """Antecedents, consequents and activation methods for one batch."""

    def __init__(
        self, engine: ExactInference, terms: TermValues, context: Context, nan: Tensor
    ) -> None:
        self.engine = engine
        self.system = engine.system
        self.terms = terms
        self.context = context
        self.nan = nan
        self._input_cache: dict[tuple[str, str], Tensor] = {}

    def term_membership(self, variable: str, term: ir.Term, x: Tensor) -> Tensor:
        params, height = self.terms[(variable, term.name)]
        formula = self.engine.formulas.get((variable, term.name))
        return membership(term.kind, x, params, height, formula, self.context)

    def input_membership(self, variable: ir.InputVariable, term: ir.Term) -> Tensor:
        key = (variable.name, term.name)
        if key not in self._input_cache:
            x = self.context.values[variable.name]
            self._input_cache[key] = self.term_membership(variable.name, term, x)
        return self._input_cache[key]

    # antecedent ---------------------------------------------------------------------------
    def degree(self, node: ir.Expression, block: ir.RuleBlock, fuzzy: dict[str, _Fuzzy]) -> Tensor:
        if isinstance(node, ir.Proposition):
            return self.proposition(node, fuzzy)
        if isinstance(node, ir.Not):
            return 1 - self.degree(node.operand, block, fuzzy)
        left = self.degree(node.left, block, fuzzy)
        right = self.degree(node.right, block, fuzzy)
        if isinstance(node, ir.And):
            return TNORMS[block.conjunction or ""](left, right)
        return SNORMS[block.disjunction or ""](left, right)

    def proposition(self, p: ir.Proposition, fuzzy: dict[str, _Fuzzy]) -> Tensor:
        variable = self.system.variable(p.variable)
        if not variable.enabled:
            return torch.zeros_like(self.nan)
        if p.hedges and p.hedges[-1] == "any":
            return apply_hedges(p.hedges, self.nan)
        term = term_of(variable, p.term or "")
        if isinstance(variable, ir.InputVariable):
            degree = self.input_membership(variable, term)
        else:
            degree = fuzzy[variable.name].activation_degree(term.name, self.nan)
        return apply_hedges(p.hedges, degree)

    # consequent ---------------------------------------------------------------------------
    def trigger(
        self,
        rule: ir.Rule,
        degree: Tensor,
        block: ir.RuleBlock,
        fuzzy: dict[str, _Fuzzy],
        mask: Tensor | None,
    ) -> None:
        if not rule.enabled:
            return
        for p in rule.consequents:
            variable = self.system.output(p.variable)
            if not variable.enabled:
                continue
            # fuzzylite applies a conclusion's hedges to the degree itself, so they carry over to
            # the rule's later conclusions too.
            degree = apply_hedges(p.hedges, degree)
            term = term_of(variable, p.term or "")
            fuzzy[variable.name].terms.append(
                _Activated(term, _nan_to_num(degree), block.implication, mask)
            )

    # activation methods -------------------------------------------------------------------
    def activate(
        self, block: ir.RuleBlock, weights: Tensor, fuzzy: dict[str, _Fuzzy]
    ) -> list[Tensor]:
        kind = block.activation.kind
        rules = block.rules
        act = block.activation
        if kind == "general":
            degrees = []
            for rule, w in zip(rules, weights, strict=True):
                d = w * self.degree(rule.antecedent, block, fuzzy)
                self.trigger(rule, d, block, fuzzy, None)
                degrees.append(d)
            return degrees
        if kind in ("first", "last"):
            limit = act.count if act.count is not None else 1
            threshold = act.threshold if act.threshold is not None else 0.0
            activated = torch.zeros_like(self.nan, dtype=torch.int64)
            order = range(len(rules)) if kind == "first" else reversed(range(len(rules)))
            degrees: dict[int, Tensor] = {}
            for i in order:
                d = weights[i] * self.degree(rules[i].antecedent, block, fuzzy)
                fire = (activated < limit) & (d > 0.0) & (d >= threshold)
                self.trigger(rules[i], d, block, fuzzy, fire)
                activated = activated + fire.to(torch.int64)  # counts disabled rules too
                degrees[i] = d
            return [degrees[i] for i in range(len(rules))]
        # The rest evaluate every antecedent before any rule triggers.
        all_degrees = [
            w * self.degree(rule.antecedent, block, fuzzy)
            for rule, w in zip(rules, weights, strict=True)
        ]
        if not all_degrees:
            return []
        stacked = torch.stack(all_degrees, dim=1)
        if kind == "proportional":
            active = stacked > 0.0
            total = torch.where(active, stacked, 0.0).sum(dim=1, keepdim=True)
            # A row where nothing is active keeps its degrees; dividing them by its total of 0
            # would still send NaN backward through the branch torch.where discards.
            total = torch.where(total > 0, total, 1.0)
            stacked = torch.where(active, stacked / total, stacked)
            masks = active
        elif kind == "threshold":
            comparison = _COMPARATORS[act.comparison or ">"]
            masks = comparison(stacked, act.threshold if act.threshold is not None else 0.0)
        elif kind in ("highest", "lowest"):
            limit = act.count if act.count is not None else 1
            masks = _rank_select(stacked, limit, highest=kind == "highest")
        else:
            raise FuzzcError(f"unknown activation method {kind!r}", block.span)
        for i, rule in enumerate(rules):
            self.trigger(rule, stacked[:, i], block, fuzzy, masks[:, i])
        return list(stacked.unbind(dim=1))


_COMPARATORS: dict[str, Callable[[Tensor, float], Tensor]] = {
    "<": lambda a, b: a < b,
    "<=": lambda a, b: a <= b,
    "==": lambda a, b: a == b,
    "!=": lambda a, b: a != b,
    ">=": lambda a, b: a >= b,
    ">": lambda a, b: a > b,
}


def _rank_select(degrees: Tensor, limit: int, highest: bool) -> Tensor:
    """Rules among the `limit` highest (lowest) positive degrees per row; ties by rule order."""
    n_rules = degrees.shape[1]
    key = -degrees if highest else degrees
    index = torch.arange(n_rules, device=degrees.device)
    before = (key[:, None, :] < key[:, :, None]) | (
        (key[:, None, :] == key[:, :, None]) & (index[None, :] < index[:, None])[None]
    )
    positive = degrees > 0.0
    rank = (before & positive[:, None, :]).sum(dim=2)
    return positive & (rank < limit)


def _operators(node: ir.Expression):  # type: ignore[no-untyped-def]
    if isinstance(node, ir.And | ir.Or):
        yield node
        yield from _operators(node.left)
        yield from _operators(node.right)
    elif isinstance(node, ir.Not):
        yield from _operators(node.operand)


def _input_dependencies(system: ir.FuzzySystem) -> dict[str, set[str]]:
    """The inputs each output reads, through its rules, chained outputs and TSK consequents."""
    inputs = {v.name for v in system.inputs}
    direct: dict[str, set[str]] = {o.name: set() for o in system.outputs}
    for out in system.outputs:
        if any(t.kind in ("linear", "function") for t in out.terms):
            direct[out.name] |= inputs
    for _, rule in system.rules():
        read = {p.variable for p in ir.propositions(rule.antecedent)}
        for c in rule.consequents:
            direct.setdefault(c.variable, set()).update(read)
    resolved = {}
    for name in direct:
        seen, stack, found = set(), [name], set()
        while stack:
            current = stack.pop()
            if current in seen:
                continue
            seen.add(current)
            for dep in direct.get(current, ()):
                if dep in inputs:
                    found.add(dep)
                else:
                    stack.append(dep)
        resolved[name] = found
    return resolved


def _resolution(out: ir.OutputVariable) -> int:
    d = out.defuzzifier
    return d.resolution if d is not None and d.kind in ir.INTEGRAL_DEFUZZIFIERS else 1


def sample_points(
    d: ir.Defuzzifier, minimum: float, maximum: float, dtype: torch.dtype, device: torch.device
) -> Tensor:
    """Where an integral defuzzifier samples the universe.

    "midpoint": fuzzylite's `Op.midpoints` (start + (i + 0.5) * (end - start) / resolution);
    "linspace": MATLAB evalfis's `resolution` points from the minimum to the maximum inclusive.
    """
    if d.sampling == "linspace":
        return torch.linspace(minimum, maximum, d.resolution, dtype=dtype, device=device)
    i = torch.arange(d.resolution, dtype=dtype, device=device)
    return minimum + (i + 0.5) * ((maximum - minimum) / d.resolution)


def _integral(d: ir.Defuzzifier, out: ir.OutputVariable, fuzzy: _Fuzzy, ev: _Evaluator) -> Tensor:
    nan = ev.nan
    x = sample_points(d, out.minimum, out.maximum, nan.dtype, nan.device)[None, :]
    activated_terms, merged = _merge_by_term(out, fuzzy.terms)
    # The output terms' memberships on the grid do not depend on the batch: (1, resolution) each,
    # computed once per call and broadcast against the (rows, 1) degrees.
    cache: dict[str, Tensor] = {}
    for activated in activated_terms:
        name = activated.term.name
        if name not in cache:
            cache[name] = ev.term_membership(out.name, activated.term, x)
    if not _needs_grad(activated_terms, cache):
        return _integral_no_grad(d, out, x, activated_terms, merged, cache, nan.shape[0])
    y = torch.zeros((nan.shape[0], x.shape[1]), dtype=nan.dtype, device=nan.device)
    # No aggregation is only valid where nothing activates the output (the compiler checks):
    # then the loop never runs, and the empty set's centroid is NaN, as in fuzzylite.
    snorm = SNORMS.get(out.aggregation or "", SNORMS["maximum"])
    for activated in activated_terms:
        implied = TNORMS[activated.implication or ""](
            activated.degree[:, None], cache[activated.term.name]
        )
        aggregated = snorm(y, implied)
        y = (
            aggregated
            if activated.mask is None
            else torch.where(activated.mask[:, None], aggregated, y)
        )
    return _INTEGRALS[d.kind](x, y)


def _needs_grad(terms: list[_Activated], cache: dict[str, Tensor]) -> bool:
    if not torch.is_grad_enabled():
        return False
    return any(a.degree.requires_grad for a in terms) or any(
        m.requires_grad for m in cache.values()
    )


# Values per (rows, resolution) block of the no-gradient integral: 32K float64 values are 256 KiB,
# so the block and the few temporaries of an s-norm stay in a core's L2 cache (1 MiB here) instead
# of streaming (N, resolution) tensors through memory once per operation. The merged path does
# only one or two cheap operations per value, in place, so there larger blocks win: fewer calls.
_BLOCK_VALUES = 1 << 15
_MERGED_BLOCK_VALUES = 1 << 17


def _integral_no_grad(
    d: ir.Defuzzifier,
    out: ir.OutputVariable,
    x: Tensor,
    terms: list[_Activated],
    merged: bool,
    cache: dict[str, Tensor],
    n: int,
) -> Tensor:
    """The integral in row blocks that fit in cache: per row the same operations in the same
    order as the differentiable path (so the same values), on far less memory traffic; Einstein
    product and sum with one division per step instead of two (`_einstein_sweep`: within a few
    ulps)."""
    parts = [(cache[a.term.name], TNORMS[a.implication or ""]) for a in terms]
    plan = _SupportPlan(parts, x[0]) if merged else None
    degrees = [a.degree for a in terms]
    masks = [a.mask for a in terms]
    return _blocked_integral(d, out, x, plan, parts, degrees, masks, n)


def _blocked_integral(
    d: ir.Defuzzifier,
    out: ir.OutputVariable,
    x: Tensor,
    plan: _SupportPlan | None,
    parts: list[tuple[Tensor, Norm]],
    degrees: list[Tensor],
    masks: list[Tensor | None],
    n: int,
) -> Tensor:
    """`_integral_no_grad` once its grid memberships (`parts`: membership, implication per
    activation) and support plan are known; `degrees` are (N,) per activation."""
    resolution = x.shape[1]
    budget = _MERGED_BLOCK_VALUES if plan is not None else _BLOCK_VALUES
    rows = max(1, min(n, budget // max(resolution, 1)))
    # None only where nothing activates the output (the compiler checks): the loop never runs
    snorm = SNORMS.get(out.aggregation or "", SNORMS["maximum"])
    integral = _INTEGRALS[d.kind]
    centroid = d.kind == "centroid"
    if centroid and plan is not None and plan.disjoint():
        return plan.centroid(degrees, n)
    # Centroid: numerator (a matrix-vector product) and denominator of every row per block,
    # divided once at the end. (A product with [x, 1] would be one pass, but gemm with two
    # columns is several times slower than mv plus sum.)
    numerator = torch.empty((n,), dtype=x.dtype, device=x.device)
    denominator = torch.empty((n,), dtype=x.dtype, device=x.device)
    result = torch.empty((n,), dtype=x.dtype, device=x.device)
    block = torch.empty((rows, resolution), dtype=x.dtype, device=x.device)
    einstein = plan is None and _einstein_in_unit_range(out, parts, degrees, masks, resolution)
    if einstein:
        # 2 - b and 1 - b per grid value, -a per row: T = ab / q with q = (2 - b) + (-a)(1 - b)
        grid = [(2.0 - mu, 1.0 - mu, mu) for mu, _ in parts]
        negated = [degree.neg()[:, None] for degree in degrees]
        sweep = [torch.empty_like(block) for _ in range(3)]
    elif plan is not None:
        clamped = [degree.clamp_min(0.0)[:, None] for degree in degrees]
    else:
        # Three (rows, resolution) buffers reused block after block: the aggregated set, the
        # implied term and a temporary, updated in place where the operators allow.
        implied_block, scratch = torch.empty_like(block), torch.empty_like(block)
        name = out.aggregation or ""
        # S(0, t) == t for finite t: the first activation needs no aggregation with the zeros
        # (min and product of finite degrees and memberships are finite).
        skip_first = name in _ZERO_IDENTITY and all(
            bool(torch.isfinite(mu).all()) for mu, _ in parts
        )
    for start in range(0, n, rows):
        stop = min(n, start + rows)
        if einstein:
            y = block[: stop - start]
            _einstein_sweep(y, grid, degrees, negated, start, stop, sweep)
        elif plan is not None:
            y = block[: stop - start]
            plan.aggregate(y, clamped, start, stop)
        else:
            y = None
            for (mu, tnorm), degree, mask in zip(parts, degrees, masks, strict=True):
                implied = implied_block[: stop - start]
                tmp = scratch[: stop - start]
                if mu.shape == (1, resolution):
                    _tnorm_into(tnorm, degree[start:stop, None], mu, implied, tmp)
                else:  # a membership that depends on the row (linear, function of inputs)
                    rows_mu = mu[start:stop] if mu.shape[0] == n else mu
                    implied.copy_(tnorm(degree[start:stop, None], rows_mu))
                if y is None:
                    finite = tnorm is torch.minimum or tnorm is TNORMS["algebraic_product"]
                    if skip_first and mask is None and finite:
                        block, implied_block = implied_block, block
                        y = implied
                        continue
                    y = block[: stop - start].zero_()
                if mask is None and _aggregate_into(name, y, implied, tmp):
                    continue
                aggregated = snorm(y, implied)
                if mask is not None:
                    aggregated = torch.where(mask[start:stop, None], aggregated, y)
                y.copy_(aggregated)
            if y is None:
                y = block[: stop - start].zero_()
        if centroid:
            torch.mv(y, x[0], out=numerator[start:stop])
            torch.sum(y, dim=1, out=denominator[start:stop])
        else:
            result[start:stop] = integral(x, y)
    if centroid:
        torch.div(numerator, denominator, out=result)
    return result


class SortedLookup:
    """`torch.searchsorted(values, d, side="left")` for a fixed ascending `values`, in O(1).

    A binary search over a few hundred values costs ~45 ns a query on this CPU (its branches
    are unpredictable); instead the query's bucket in a uniform partition of [values[0],
    values[-1]] gives the count below the bucket's lower edge, and a few steps of
    `count += values[count] < d` finish it: exactly searchsorted's answer, since each step
    moves by at most one and stops at the first value not below d. The partition is 4 to 16
    buckets per value; where values crowd (more than `_STEPS - 1` in three neighbouring buckets,
    e.g. a gaussian's long tail), `searchsorted` itself. Queries must not be NaN.
    """

    _STEPS = 8

    def __init__(self, values: Tensor) -> None:
        self.values = values.contiguous()
        self.buckets: Tensor | None = None
        w = values.shape[0]
        if w < 8 or not bool(torch.isfinite(values).all()):
            return
        lo, hi = float(values[0]), float(values[-1])
        if not hi > lo:
            return
        for per_value in (4, 16):
            count = per_value * w
            edges = lo + (hi - lo) * torch.arange(count + 1, dtype=torch.float64) / count
            base = torch.searchsorted(values, edges.to(values.dtype).to(values.device), side="left")
            per_bucket = base[1:] - base[:-1]
            crowd = per_bucket[:-2] + per_bucket[1:-1] + per_bucket[2:] if count > 2 else per_bucket
            if int(crowd.max()) < self._STEPS:
                self.lo, self.scale, self.count = lo, count / (hi - lo), count
                # counts below each bucket's edge, one bucket lower (rounding of the bucket
                # index may put a query one bucket too high)
                self.buckets = torch.cat([base[:1], base[:-1]])
                self.steps = int(crowd.max()) + 1
                self.extended = torch.cat([self.values, values.new_full((1,), math.inf)])
                return

    def __call__(self, d: Tensor) -> Tensor:
        if self.buckets is None:
            return torch.searchsorted(self.values, d.contiguous(), side="left")
        index = (d.to(torch.float64) - self.lo).mul_(self.scale).clamp_(0, self.count - 1)
        count = self.buckets[index.long()]
        for _ in range(self.steps):
            count += self.extended[count] < d
        return count


class _SupportPlan:
    """max-aggregation of merged terms, touching only the grid columns where a term is nonzero.

    Exact: with degrees d >= 0 and memberships mu >= 0 (never NaN), max(0, T(d, mu)) == T(d, mu)
    for the minimum and the product, and outside a term's support T(d, 0) == 0 leaves the maximum
    as it is. So a term whose support no earlier term touched writes T(d, mu) straight into the
    block, later overlapping ones take the maximum in place, and only columns no such first term
    covers are zeroed. Degrees are clamped at 0 first: max(0, T(d, mu)) == T(max(d, 0), mu) for
    mu >= 0, which is what the maximum with the initial zeros gives for a negative weight.

    Built from the merged terms' grid memberships and implications alone, so a caller that keeps
    those (`PreparedIntegral`) builds it once; the degrees come with each call, one per term.
    """

    def __init__(self, parts: list[tuple[Tensor, Norm]], x: Tensor):
        resolution = x.shape[0]
        self.x = x
        self.windows: list[tuple[int, Tensor, Norm, int, int, bool]] = []
        covered = torch.zeros(resolution, dtype=torch.bool)
        written = torch.zeros(resolution, dtype=torch.bool)  # by a first (fresh) term
        for k, (mu, tnorm) in enumerate(parts):
            nonzero = torch.nonzero(mu.reshape(-1) != 0)
            if nonzero.numel() == 0:
                continue
            lo, hi = int(nonzero[0]), int(nonzero[-1]) + 1
            fresh = not bool(covered[lo:hi].any())
            covered[lo:hi] = True
            if fresh:
                written[lo:hi] = True
            self.windows.append((k, mu[:, lo:hi], tnorm, lo, hi, fresh))
        self.zero = _runs(~written)
        self._sums: list[tuple[int, bool, tuple[Tensor, ...]]] | None = None

    def disjoint(self) -> bool:
        """No two supports share a column (tipper's triangles on the midpoints, for instance)."""
        return all(fresh for *_, fresh in self.windows) and all(
            tnorm is torch.minimum or tnorm is TNORMS["algebraic_product"]
            for _, _, tnorm, *_ in self.windows
        )

    def _prefix_sums(self) -> list[tuple[int, bool, tuple[Tensor, ...]]]:
        if self._sums is not None:
            return self._sums
        wide = torch.float64
        x = self.x
        sums = []
        for k, mu, tnorm, lo, hi, _ in self.windows:
            xs, m = x[lo:hi].to(wide), mu[0].to(wide)
            if tnorm is not torch.minimum:  # algebraic product
                sums.append((k, False, ((m * xs).sum(), m.sum())))
                continue
            order = torch.argsort(mu[0], stable=True)
            sorted_mu = mu[0][order].contiguous()
            zero = torch.zeros((1,), dtype=wide, device=x.device)
            below_mu = torch.cat([zero, m[order].cumsum(0)])  # sum of the k smallest
            below_xmu = torch.cat([zero, (m * xs)[order].cumsum(0)])
            above_x = torch.cat([xs[order].flip(0).cumsum(0).flip(0), zero])  # sum of x from k
            width = torch.tensor(float(hi - lo), dtype=wide, device=x.device)
            sums.append((k, True, (sorted_mu, below_mu, below_xmu, above_x, width,
                                   SortedLookup(sorted_mu))))  # fmt: skip
        self._sums = sums
        return sums

    def centroid(self, degrees: list[Tensor], n: int) -> Tensor:
        """The centroid without the (N, resolution) grid, when the supports are disjoint.

        Then y is T(d_t, mu_t) on term t's window and 0 elsewhere, so the sums split by window:
        with the product, sum(d mu) = d sum(mu); with the minimum, over the window's memberships
        sorted ascending, sum(min(d, mu)) = (sum of the k below d) + d (w - k), k found by binary
        search, and likewise for sum(x min(d, mu)). The same sums in another order: O(log w)
        per row and term instead of O(w). Prefix sums are taken in float64, so float32 results
        are no less accurate than summing the grid.
        """
        wide = torch.float64
        x = self.x
        numerator = torch.zeros((n,), dtype=wide, device=x.device)
        denominator = torch.zeros((n,), dtype=wide, device=x.device)
        for k, minimum, data in self._prefix_sums():
            d = degrees[k][:n].clamp_min(0.0)
            if not minimum:
                sum_xmu, sum_mu = data
                dw = d.to(wide)
                numerator += dw * sum_xmu
                denominator += dw * sum_mu
                continue
            sorted_mu, below_mu, below_xmu, above_x, width, lookup = data
            index = lookup(d)
            dw = d.to(wide)
            denominator += below_mu[index] + dw * (width - index)
            numerator += below_xmu[index] + dw * above_x[index]
        return (numerator / denominator).to(x.dtype)

    def aggregate(self, y: Tensor, degrees: list[Tensor], start: int, stop: int) -> None:
        """One row block of the aggregated set; `degrees` (N, 1) per term, clamped at 0."""
        for lo, hi in self.zero:
            y[:, lo:hi].zero_()
        for k, mu, tnorm, lo, hi, fresh in self.windows:
            window = y[:, lo:hi]
            degree = degrees[k][start:stop]
            if fresh:
                _tnorm_into(tnorm, degree, mu, window)
            else:
                torch.maximum(window, tnorm(degree, mu), out=window)


def _einstein_in_unit_range(
    out: ir.OutputVariable,
    parts: list[tuple[Tensor, Norm]],
    degrees: list[Tensor],
    masks: list[Tensor | None],
    resolution: int,
) -> bool:
    """Einstein product implication, Einstein sum aggregation, grid memberships and degrees in
    [0, 1], no masks: where `_einstein_sweep` applies (q = 2 - (a + b - ab) >= 1 there)."""
    if out.aggregation != "einstein_sum" or not parts or any(m is not None for m in masks):
        return False
    if any(t is not TNORMS["einstein_product"] or mu.shape != (1, resolution) for mu, t in parts):
        return False
    values = torch.cat([torch.cat([mu[0] for mu, _ in parts]), *degrees])
    low, high = torch.aminmax(values)
    return bool(low >= 0.0) and bool(high <= 1.0)


def _einstein_sweep(
    y: Tensor,
    grid: list[tuple[Tensor, Tensor, Tensor]],
    degrees: list[Tensor],
    negated: list[Tensor],
    start: int,
    stop: int,
    sweep: list[Tensor],
) -> None:
    """y = S(...S(T(a1, b1), T(a2, b2))..., T(ak, bk)) with T the Einstein product and S the
    Einstein sum, one division per activation and grid value instead of two: with
    T = p / q (p = ab, q = 2 - (a + b - ab)), S(y, T) = (y q + p) / (q + y p).

    The same function of the same floats, rounded differently: within a few units in the last
    place of fuzzylite's two divisions per step (measured: see the tests; the centroid of such a
    set agrees to about 1e-15 relative). q >= 1 for a and b in [0, 1], so nothing divides by 0.
    """
    rows = stop - start
    p, q, denominator = (buffer[:rows] for buffer in sweep)
    first = True
    for (two_minus_b, one_minus_b, b), degree, minus_a in zip(grid, degrees, negated, strict=True):
        torch.mul(degree[start:stop, None], b, out=p)
        torch.addcmul(two_minus_b, minus_a[start:stop], one_minus_b, out=q)
        if first:  # S(0, t) == t
            torch.div(p, q, out=y)
            first = False
            continue
        torch.addcmul(q, y, p, out=denominator)
        torch.addcmul(p, y, q, out=y)
        y.div_(denominator)


def _tnorm_into(tnorm: Norm, a: Tensor, b: Tensor, out: Tensor, tmp: Tensor | None = None) -> None:
    """out = T(a, b), the same operations as norms.TNORMS, in place where they are known."""
    if tnorm is torch.minimum:
        torch.minimum(a, b, out=out)
    elif tnorm is TNORMS["algebraic_product"]:
        torch.mul(a, b, out=out)
    elif tnorm is TNORMS["einstein_product"] and tmp is not None:
        torch.mul(a, b, out=out)  # ab / (2 - (a + b - ab))
        torch.add(a, b, out=tmp)
        tmp.sub_(out).neg_().add_(2.0)
        out.div_(tmp)
    else:
        out.copy_(tnorm(a, b))


# S-norms with S(0, t) == t for every finite t.
_ZERO_IDENTITY = frozenset({"algebraic_sum", "einstein_sum", "hamacher_sum", "unbounded_sum"})


def _aggregate_into(name: str, y: Tensor, t: Tensor, tmp: Tensor) -> bool:
    """y = S(y, t) in place with the operations of norms.SNORMS[name]; False where not known."""
    if name == "maximum":
        torch.maximum(y, t, out=y)
    elif name == "algebraic_sum":  # (a + b) - (a * b)
        torch.mul(y, t, out=tmp)
        y.add_(t).sub_(tmp)
    elif name == "einstein_sum":  # (a + b) / (1 + a * b)
        torch.mul(y, t, out=tmp)
        tmp.add_(1.0)
        y.add_(t).div_(tmp)
    elif name == "bounded_sum":  # min(1, a + b)
        y.add_(t).clamp_(max=1.0)
    elif name == "unbounded_sum":
        y.add_(t)
    else:
        return False
    return True


def _runs(mask: Tensor) -> list[tuple[int, int]]:
    """The [lo, hi) runs of True in a 1-d mask."""
    runs, start = [], None
    for i, value in enumerate(mask.tolist()):
        if value and start is None:
            start = i
        elif not value and start is not None:
            runs.append((start, i))
            start = None
    if start is not None:
        runs.append((start, len(mask)))
    return runs


# Memberships that are never negative (nor NaN on a grid): the merge below is exact for them.
_NON_NEGATIVE = frozenset(
    {"triangle", "trapezoid", "rectangle", "gaussian", "gaussian_product", "bell", "sigmoid",
     "sigmoid_difference", "sigmoid_product", "s_shape", "z_shape", "pi_shape", "cosine", "spike",
     "binary", "semi_ellipse"}
)  # fmt: skip


def _mergeable(out: ir.OutputVariable, terms: list[tuple[ir.Term, str | None, float]]) -> bool:
    """Whether max-aggregated activations may merge per term: (term, implication, height)."""
    if out.aggregation != "maximum":
        return False
    return all(
        implication in ("minimum", "algebraic_product")
        and term.kind in _NON_NEGATIVE
        and height >= 0
        for term, implication, height in terms
    )


def _merge_by_term(
    out: ir.OutputVariable, terms: list[_Activated]
) -> tuple[list[_Activated], bool]:
    """Fewer passes over the (N, resolution) grid: one per term instead of one per rule.

    With the maximum as aggregation and the minimum or product as implication,
    max_r T(d_r, mu(x)) == T(max_r d_r, mu(x)) exactly (both are monotonic in d, and rounding is
    monotonic too), and a rule that did not trigger in a row counts as degree 0 there, which
    changes nothing while memberships are never negative and the aggregation starts from 0.
    """
    if not _mergeable(out, [(a.term, a.implication, a.term.height) for a in terms]):
        return terms, False
    merged: dict[tuple[str, str | None], _Activated] = {}
    for a in terms:
        degree = a.degree if a.mask is None else torch.where(a.mask, a.degree, 0.0)
        key = (a.term.name, a.implication)
        if key in merged:
            degree = torch.maximum(merged[key].degree, degree)
        merged[key] = _Activated(a.term, degree, a.implication, None)
    return list(merged.values()), True


class PreparedIntegral:
    """An integral output for `stacked.StackedExact`: the grid, the activated terms' memberships
    on it, their merge and support plan are built once per set of parameter values, so a call
    only brings the activation degrees, rows of one (activations, N) matrix."""

    def __init__(
        self,
        engine: ExactInference,
        out: ir.OutputVariable,
        activations: list[tuple[int, ir.Term, str | None]],
        values: Mapping[tuple[str, str], tuple[list[float], float]],
        dtype: torch.dtype,
        device: torch.device,
    ) -> None:
        d = out.defuzzifier
        assert d is not None
        self.d, self.out = d, out
        self.x = sample_points(d, out.minimum, out.maximum, dtype, device)[None, :]
        cache: dict[str, Tensor] = {}
        for _, term, _ in activations:
            if term.name not in cache:
                params, height = values[(out.name, term.name)]
                cache[term.name] = membership(
                    term.kind,
                    self.x,
                    [torch.tensor(p, dtype=dtype, device=device) for p in params],
                    torch.tensor(height, dtype=dtype, device=device),
                    engine.formulas.get((out.name, term.name)),
                    Context(None, {}),
                )
        # The merge is exact where the memberships on the grid are never negative nor NaN,
        # which the grid itself tells (whatever the kinds).
        self.merged = (
            out.aggregation == "maximum"
            and all(i in ("minimum", "algebraic_product") for _, _, i in activations)
            and all(bool((mu >= 0).all()) for mu in cache.values())
        )
        self.steps: list[tuple[Tensor, Tensor]] = []
        if self.merged:
            keys: dict[tuple[str, str | None], int] = {}
            first: list[int] = []
            members: list[list[int]] = []
            parts = []
            for row, term, implication in activations:
                key = (term.name, implication)
                if key in keys:
                    members[keys[key]].append(row)
                    continue
                keys[key] = len(first)
                first.append(row)
                members.append([])
                parts.append((cache[term.name], TNORMS[implication or ""]))
            for s in range(max(len(m) for m in members)):
                groups = [g for g, m in enumerate(members) if len(m) > s]
                rows = [members[g][s] for g in groups]
                self.steps.append(
                    (
                        torch.tensor(groups, dtype=torch.long, device=device),
                        torch.tensor(rows, dtype=torch.long, device=device),
                    )
                )
            self.plan: _SupportPlan | None = _SupportPlan(parts, self.x[0])
            if d.kind == "centroid" and self.plan.disjoint():
                self.plan._prefix_sums()
            elif (
                d.kind == "centroid"
                and len(parts) <= _LEVEL_SET_TERMS
                and all(tnorm is torch.minimum for _, tnorm in parts)
            ):
                self.levels = LevelSetCentroid([mu[0] for mu, _ in parts], self.x[0])
        else:
            first = [row for row, _, _ in activations]
            parts = [(cache[t.name], TNORMS[i or ""]) for _, t, i in activations]
            self.plan = None
        self.parts = parts
        self.first = torch.tensor(first, dtype=torch.long, device=device)

    levels: LevelSetCentroid | None = None

    def __call__(self, activated: Tensor) -> Tensor:
        degrees = activated.index_select(0, self.first)
        for groups, rows in self.steps:
            merged = torch.maximum(degrees.index_select(0, groups), activated.index_select(0, rows))
            degrees.index_copy_(0, groups, merged)
        if self.levels is not None:
            return self.levels(degrees)
        n = activated.shape[1]
        rows = list(degrees.unbind(0))
        return _blocked_integral(
            self.d, self.out, self.x, self.plan, self.parts, rows, [None] * len(rows), n
        )


# Merged terms up to which LevelSetCentroid's 2^K - 1 tables beat the grid.
_LEVEL_SET_TERMS = 4


class LevelSetCentroid:
    """The centroid of max-min aggregated terms, overlapping or not, without the grid.

    With y_i = max_t min(d_t, mu_t(x_i)), sum_i y_i = integral over lambda of #{i : y_i > lambda}.
    For lambda between the k-th and (k+1)-th largest degree, y_i > lambda exactly where some of
    the k terms of highest degree, A_k, has mu_t(x_i) > lambda, i.e. where M_A(x_i) =
    max_{t in A} mu_t(x_i) exceeds lambda. So with the degrees sorted, d_(1) >= ... >= d_(K) and
    d_(K+1) = 0,

        sum_i y_i     = sum_k F_{A_k}(d_(k)) - F_{A_k}(d_(k+1)),  F_A(l) = sum_i min(l, M_A(x_i)),
        sum_i x_i y_i = likewise with G_A(l) = sum_i x_i min(l, M_A(x_i)),

    and F, G come from M_A's values sorted ascending, as for disjoint supports: the sum of the
    c values below l plus l times the count (or the x's) of the rest, c by binary search. The
    same sums in another order, one table per subset of terms (2^K - 1 of them), prefix sums in
    float64: O(K 2^K log R) per row instead of O(K R).
    """

    def __init__(self, memberships: list[Tensor], x: Tensor) -> None:
        wide = torch.float64
        self.dtype = x.dtype
        self.k = len(memberships)
        xs = x.to(wide)
        zero = torch.zeros((1,), dtype=wide, device=x.device)
        self.tables: dict[int, tuple[SortedLookup, Tensor, Tensor, Tensor]] = {}
        for subset in range(1, 1 << self.k):
            members = [mu for t, mu in enumerate(memberships) if subset >> t & 1]
            m = torch.stack(members).amax(dim=0)
            order = torch.argsort(m, stable=True)
            sorted_m = m[order].contiguous()
            mw = m.to(wide)[order]
            below = torch.cat([zero, mw.cumsum(0)])
            below_x = torch.cat([zero, (mw * xs[order]).cumsum(0)])
            above_x = torch.cat([xs[order].flip(0).cumsum(0).flip(0), zero])
            self.tables[subset] = (SortedLookup(sorted_m), below, below_x, above_x)
        self.count = float(x.shape[0])

    def _sums(self, subset: int, level: Tensor) -> tuple[Tensor, Tensor]:
        lookup, below, below_x, above_x = self.tables[subset]
        c = lookup(level.to(lookup.values.dtype))
        wide = level.to(torch.float64)
        return below[c] + wide * (self.count - c), below_x[c] + wide * above_x[c]

    def __call__(self, degrees: Tensor) -> Tensor:
        """(K, N) merged degrees -> (N,) centroids."""
        d = degrees.clamp_min(0.0)
        levels, order = d.sort(dim=0, descending=True, stable=True)
        subsets = torch.ones_like(order).bitwise_left_shift_(order).cumsum_(dim=0)
        n = d.shape[1]
        numerator = torch.zeros((n,), dtype=torch.float64, device=d.device)
        denominator = torch.zeros((n,), dtype=torch.float64, device=d.device)
        for k in range(self.k):
            high = levels[k]
            low = levels[k + 1] if k + 1 < self.k else None
            present = torch.unique(subsets[k]).tolist() if self.k > 1 else [1]
            for subset in present:
                f_high, g_high = self._sums(subset, high)
                if low is not None:
                    f_low, g_low = self._sums(subset, low)
                    f_high, g_high = f_high - f_low, g_high - g_low
                if len(present) > 1:
                    mine = subsets[k] == subset
                    f_high = torch.where(mine, f_high, 0.0)
                    g_high = torch.where(mine, g_high, 0.0)
                denominator += f_high
                numerator += g_high
        return (numerator / denominator).to(self.dtype)


def _centroid(x: Tensor, y: Tensor) -> Tensor:
    return (y @ x[0]) / y.sum(dim=1)  # a matrix-vector product: one pass over the grid


def _bisector(x: Tensor, y: Tensor) -> Tensor:
    area = torch.nan_to_num(y, nan=0.0).cumsum(dim=1)  # np.nancumsum
    area = torch.abs(area / area[:, -1:] - 0.5)
    index = area == area.amin(dim=1, keepdim=True)
    return torch.nanmean(torch.where(index, x, math.nan), dim=1)


def _maxima(y: Tensor) -> Tensor:
    return (y > 0) & (y == y.amax(dim=1, keepdim=True))


def _mean_of_maximum(x: Tensor, y: Tensor) -> Tensor:
    return torch.nanmean(torch.where(_maxima(y), x, math.nan), dim=1)


def _smallest_of_maximum(x: Tensor, y: Tensor) -> Tensor:
    mask = _maxima(y)
    z = torch.where(mask, x, math.inf).amin(dim=1)
    return torch.where(mask.any(dim=1), z, math.nan)


def _largest_of_maximum(x: Tensor, y: Tensor) -> Tensor:
    mask = _maxima(y)
    z = torch.where(mask, x, -math.inf).amax(dim=1)
    return torch.where(mask.any(dim=1), z, math.nan)


_INTEGRALS: dict[str, Callable[[Tensor, Tensor], Tensor]] = {
    "centroid": _centroid,
    "bisector": _bisector,
    "mean_of_maximum": _mean_of_maximum,
    "smallest_of_maximum": _smallest_of_maximum,
    "largest_of_maximum": _largest_of_maximum,
}


def _weighted(
    kind: str, ts_type: str, out: ir.OutputVariable, fuzzy: _Fuzzy, ev: _Evaluator
) -> Tensor:
    nan = ev.nan
    weighted_sum = torch.zeros_like(nan)
    weights = torch.zeros_like(nan)
    any_term = torch.zeros_like(nan, dtype=torch.bool)
    for term, w, has in fuzzy.grouped().values():
        if ts_type == "tsukamoto":
            params, height = ev.terms[(out.name, term.name)]
            z = tsukamoto(term.kind, w, params, height)
        else:
            z = ev.term_membership(out.name, term, w)
        if has is None:  # activated in every row
            weighted_sum = weighted_sum + w * z
            weights = weights + w
            any_term = torch.ones_like(any_term)
        else:
            weighted_sum = torch.where(has, weighted_sum + w * z, weighted_sum)
            weights = torch.where(has, weights + w, weights)
            any_term = any_term | has
    weighted_sum = torch.where(any_term, weighted_sum, nan)
    # Where no rule fires the weights sum to 0 and fuzzylite's value is 0 / 0 (the default then
    # applies). Dividing by that 0 would send NaN backward through torch.where even though the
    # default wins, so those rows divide by 1 and take the undifferentiated 0 / 0 instead.
    nothing = weights == 0
    divisor = torch.where(nothing, 1.0, weights)
    y = weighted_sum / divisor
    degenerate = weighted_sum.detach() / weights.detach()
    if kind == "weighted_sum":
        y = y * divisor
        degenerate = degenerate * weights.detach()
    return torch.where(nothing, degenerate, y)


def finalise(out: ir.OutputVariable, raw: Tensor, previous: Tensor) -> tuple[Tensor, Tensor]:
    """lock-previous, then default, then lock-range (fuzzylite's OutputVariable.defuzzify).

    Returns the values and the lock-previous state for the next rows: the last value that was
    not NaN before the default applied (what fuzzylite carries from row to row).
    """
    value = raw
    state = previous
    if out.lock_previous:
        extended = torch.cat([previous.reshape(1).to(raw.dtype), raw])
        valid = ~torch.isnan(extended)
        valid[0] = True
        positions = torch.arange(extended.shape[0], device=raw.device)
        source = torch.where(valid, positions, 0).cummax(dim=0).values
        filled = extended[source]
        value = filled[1:]
        state = filled[-1]
    if not math.isnan(out.default):
        value = torch.where(torch.isnan(value), out.default, value)
    if out.lock_range:
        value = torch.clamp(value, out.minimum, out.maximum)
    if not out.lock_previous:
        state = previous
    return value, state


def nan_rows_to_default(engine: ExactInference, x: Tensor, y: Tensor, stacklevel: int) -> Tensor:
    """nan_policy "default": outputs of rows whose inputs (those the output reads) hold NaN take
    the output's declared default, with a warning `stacklevel` frames up from here."""
    return _nan_rows(engine, x, y, stacklevel + 1)[0]


def _nan_rows(
    engine: ExactInference, x: Tensor, y: Tensor, stacklevel: int = 7
) -> tuple[Tensor, dict[int, Tensor] | None]:
    nan_rows = torch.isnan(x)
    if not bool(nan_rows.any()):
        return y, None
    system = engine.system
    columns, hits = [], {}
    affected_names = set()
    for j, out in enumerate(system.outputs):
        reads = [
            system.inputs.index(v) for v in system.inputs if v.name in engine.dependencies[out.name]
        ]
        hit = nan_rows[:, reads].any(dim=1) if reads else torch.zeros_like(nan_rows[:, 0])
        if bool(hit.any()):
            affected_names.add(out.name)
        columns.append(torch.where(hit, torch.full_like(y[:, j], out.default), y[:, j]))
        hits[j] = hit
    if affected_names:
        count = int(nan_rows.any(dim=1).sum())
        warnings.warn(
            f"{count} input row(s) hold NaN: {', '.join(sorted(affected_names))} set to "
            "the declared default there",
            RuntimeWarning,
            stacklevel=stacklevel,  # the caller of module(x), past torch's Module.__call__
        )
    return torch.stack(columns, dim=1), hits


__all__ = [
    "ExactInference",
    "Trace",
    "engine_type",
    "rule_labels",
    "sample_points",
    "HEDGES",
]

"""Smooth inference: the fast differentiable form of a fuzzy system, for learning.

From the same IR as exact mode, but built for gradients and speed:

- memberships of all terms of one kind are evaluated together (one call per kind), and kept as
  log-memberships: analytically for gaussian, bell and sigmoid (so a narrow set never underflows
  to zero), `log` elsewhere with exact zeros mapped to a large negative floor;
- the conjunction is the product t-norm in log space: the firing strengths of all rules are ONE
  matrix product of the (N, literals) log-memberships by a (literals x rules) incidence matrix;
  hedges are powers there (`very` doubles, `somewhat` halves a log-membership; `not`, `extremely`
  and `seldom` are computed from the membership, then logged);
- rules whose antecedent holds OR or NOT(...) take a slower path, evaluated rule by rule with the
  product t-norm and the probabilistic sum (a + b - ab), NOT as 1 - x;
- each output is a weighted average normalised in log space (softmax over its rules):
  Takagi-Sugeno consequents (constant, linear, function, and Tsukamoto inverses) weighted by
  firing strength; Mamdani consequents by firing strength times the term's area, at the term's
  centroid, which is the centroid of the product-implication, sum-aggregation fuzzy set;
- inputs are clamped to their universes by default.

What differs from exact mode: the declared conjunction, disjunction, implication, aggregation
and activation method are not used (product / probabilistic sum / sum, all rules active); integral
defuzzifiers are all treated as the centroid of the sum-product set; lock-previous is not
applied; outputs cannot be read by antecedents (compile such chained systems in exact mode).
A row where no rule fires (every rule has a membership that is exactly zero) or an input is NaN
takes the output's default, as in exact mode.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from fuzzc import ir
from fuzzc.compiler import expression
from fuzzc.compiler.inference import Trace, rule_labels, sample_points, term_of
from fuzzc.compiler.membership import MONOTONIC, Context, membership, tsukamoto
from fuzzc.compiler.norms import HEDGES
from fuzzc.compiler.parameters import (
    FREE,
    LOCATION,
    POSITIVE,
    TermParameters,
    is_bounded,
    map_parameters,
)
from fuzzc.errors import FuzzcError

# Log-membership of an exact zero. Finite so that 0 * floor stays 0 in the incidence product.
LOG_ZERO = -1e30
_FIRED = LOG_ZERO / 1e3  # a rule whose log firing is below this has a zero membership
_CENTROID_POINTS = 1000


def _safe_log(mu: Tensor) -> Tensor:
    positive = mu > 0
    return torch.where(positive, torch.log(torch.where(positive, mu, 1.0)), LOG_ZERO)


def _log_membership(
    kind: str, x: Tensor, params: list[Tensor], height: Tensor, log_h: Tensor | None = None
) -> Tensor:
    """log(membership), analytically where fuzzylite's formula allows it, without underflow.
    `log_h` is `_safe_log(height)` when the caller has it already."""
    if log_h is None:
        log_h = _safe_log(height)
    if kind == "gaussian":
        mean, sigma = params
        return _GaussianLog.apply(x, mean, sigma, log_h)
    if kind == "bell":
        center, width, slope = params
        return log_h - torch.log1p(torch.pow(torch.abs((x - center) / width), 2.0 * slope))
    if kind == "sigmoid":
        inflection, slope = params
        return log_h - nn.functional.softplus(-slope * (x - inflection))
    return _safe_log(membership(kind, x, params, height))


def _log1m(log_mu: Tensor) -> Tensor:
    """log(1 - mu) from log(mu)."""
    one_minus = -torch.expm1(log_mu)
    return _safe_log(one_minus)


@dataclass(frozen=True)
class _Literal:
    """`input is [hedges] term` as a column of the literal matrix."""

    input: int
    term: int  # index in the input's terms; -1 for `any`
    hedges: tuple[str, ...]


@dataclass
class _KindGroup:
    """Input terms of one kind whose parameters map alike, evaluated in one call."""

    kind: str
    keys: list[tuple[str, str]]
    columns: list[int]  # column of each term in the base log-membership matrix
    inputs: list[int]  # input index of each term


class SmoothInference(nn.Module):
    """The smooth form of a system (see the module docstring). Holds buffers, no parameters."""

    def __init__(self, system: ir.FuzzySystem, clamp: bool = True) -> None:
        super().__init__()
        self.system = system
        self.clamp = clamp
        self.rules_labels = rule_labels(system)
        input_index = {v.name: i for i, v in enumerate(system.inputs)}
        outputs = {o.name for o in system.outputs}
        self._build_inputs(system)
        self._stacks: dict[tuple, _Stack] = {}  # type: ignore[type-arg]
        self._picks: dict[str, Tensor] = {}
        self._consequent_plans: dict[str, _Consequents] = {}
        self.register_buffer(
            "lower", torch.tensor([v.minimum for v in system.inputs]), persistent=False
        )
        self.register_buffer(
            "upper", torch.tensor([v.maximum for v in system.inputs]), persistent=False
        )
        literals: dict[_Literal, int] = {}
        self.fast: list[tuple[int, dict[int, int]]] = []  # (rule index, literal -> count)
        self.slow: list[tuple[int, ir.Expression]] = []
        self.active: list[int] = []
        self.consequents: list[tuple[int, ir.Proposition]] = []
        index = -1
        for block in system.rule_blocks:
            for rule in block.rules:
                index += 1
                if not (block.enabled and rule.enabled):
                    continue
                for p in ir.propositions(rule.antecedent):
                    if p.variable in outputs:
                        raise FuzzcError(
                            f"smooth mode cannot read the output {p.variable!r} in an antecedent",
                            p.span or rule.span,
                            hint="compile chained systems with mode='exact'",
                        )
                self.active.append(index)
                counts = self._conjunction(rule.antecedent, input_index, literals)
                if counts is None:
                    self.slow.append((index, rule.antecedent))
                else:
                    self.fast.append((index, counts))
                for c in rule.consequents:
                    self.consequents.append((index, c))
        self.literals = list(literals)
        self.n_rules = index + 1
        # Plain literals read their base column directly; hedged ones (and `any`) get extra
        # columns after the base ones, so the literal matrix is usually the base matrix itself.
        self.extras = [lit for lit in self.literals if lit.hedges or lit.term < 0]
        column_of = {
            lit: self.base_columns[(lit.input, lit.term)]
            for lit in self.literals
            if not (lit.hedges or lit.term < 0)
        }
        column_of.update({lit: self.n_base + k for k, lit in enumerate(self.extras)})
        incidence = torch.zeros(self.n_base + len(self.extras), len(self.fast))
        for j, (_, counts) in enumerate(self.fast):
            for literal, count in counts.items():
                incidence[column_of[self.literals[literal]], j] += float(count)
        self.register_buffer("incidence", incidence, persistent=False)
        fast_order = [r for r, _ in self.fast]
        self.fast_is_all = not self.slow and fast_order == list(range(self.n_rules))
        self.outputs_rules: list[list[tuple[int, ir.Proposition]]] = []
        self.term_lists: list[list[ir.Term]] = []
        self.identity_rules: list[bool] = []
        for j, out in enumerate(system.outputs):
            rules = [(r, p) for r, p in self.consequents if p.variable == out.name]
            self.outputs_rules.append(rules)
            self.term_lists.append([term_of(out, p.term or "") for _, p in rules])
            self.identity_rules.append(
                len(rules) == self.n_rules and all(r == k for k, (r, _) in enumerate(rules))
            )
            picks = torch.tensor([r for r, _ in rules], dtype=torch.long)
            self.register_buffer(f"output_rules_{j}", picks, persistent=False)
        self.grid = self._grid(system)
        self.grid_sizes = [len(v.terms) for v in system.inputs]
        self._build_grid_cells()
        self.grid_outputs = [self._grid_output(j, out) for j, out in enumerate(system.outputs)]
        self.output_index = {out.name: j for j, out in enumerate(system.outputs)}
        self.formulas = {
            (v.name, t.name): expression.parse_formula(t.formula or "", t.span)
            for v in (*system.inputs, *system.outputs)
            for t in v.terms
            if t.kind == "function"
        }
        for (variable, term), formula in self.formulas.items():
            read = set(expression.variables(formula)) & outputs
            if read:
                raise FuzzcError(
                    f"smooth mode cannot evaluate term {term!r} of {variable!r}: its formula "
                    f"reads the output {sorted(read)[0]!r}",
                    system.variable(variable).term(term).span,
                    hint="compile chained systems with mode='exact'",
                )

    # -- structure -----------------------------------------------------------------------------
    def _build_inputs(self, system: ir.FuzzySystem) -> None:
        self.base_columns: dict[tuple[int, int], int] = {}
        groups: dict[str, _KindGroup] = {}
        column = 0
        for i, variable in enumerate(system.inputs):
            for t, term in enumerate(variable.terms):
                self.base_columns[(i, t)] = column
                if term.kind in ("discrete", "linear", "function"):
                    kind = f"{term.kind}:{variable.name}:{term.name}"  # one term per call
                else:
                    kind = term.kind
                group = groups.setdefault(kind, _KindGroup(term.kind, [], [], []))
                group.keys.append((variable.name, term.name))
                group.columns.append(column)
                group.inputs.append(i)
                column += 1
        self.n_base = column
        self.groups = list(groups.values())
        order = [c for g in self.groups for c in g.columns]
        inverse = torch.empty(len(order), dtype=torch.long)
        inverse[torch.tensor(order, dtype=torch.long)] = torch.arange(len(order))
        self.register_buffer("base_order", inverse, persistent=False)
        self.base_in_order = order == list(range(len(order)))
        for g, group in enumerate(self.groups):
            self.register_buffer(
                f"group_inputs_{g}", torch.tensor(group.inputs, dtype=torch.long), persistent=False
            )

    def _grid(self, system: ir.FuzzySystem) -> list[int] | None:
        """For a grid partition (ANFIS's: one rule per combination of the inputs' terms, each a
        plain conjunction over every input) the rule of each combination, in row-major order;
        None otherwise. Such a rule base's firing strengths sum to the product over the inputs
        of their memberships' sums, so they normalise per input (see `_GridTakagiSugeno`)."""
        if not self.fast_is_all or self.extras or not self.fast or not system.inputs:
            return None
        sizes = [len(v.terms) for v in system.inputs]
        if math.prod(sizes) != len(self.fast):
            return None
        strides = [math.prod(sizes[i + 1 :]) for i in range(len(sizes))]
        order = [-1] * len(self.fast)
        for rule, counts in self.fast:
            literals = [self.literals[c] for c in counts]
            if sorted(lit.input for lit in literals) != list(range(len(sizes))):
                return None
            if any(count != 1 for count in counts.values()):
                return None
            cell = sum(lit.term * strides[lit.input] for lit in literals)
            if order[cell] != -1:
                return None
            order[cell] = rule
        return order

    def _build_grid_cells(self) -> None:
        """For a grid: which base column each cell (row-major combination of the inputs'
        terms) reads, as a 0/1 (cells, base columns) matrix, and the rule of each cell."""
        self.grid_identity = self.grid is not None and self.grid == list(range(len(self.grid)))
        if self.grid is None:
            return
        cells = torch.zeros(len(self.grid), self.n_base)
        for cell, combination in enumerate(itertools.product(*map(range, self.grid_sizes))):
            for i, t in enumerate(combination):
                cells[cell, self.base_columns[(i, t)]] = 1.0
        self.register_buffer("grid_cells", cells, persistent=False)
        self.register_buffer(
            "grid_rules", torch.tensor(self.grid, dtype=torch.long), persistent=False
        )

    def _grid_output(self, j: int, out: ir.OutputVariable) -> bool:
        """Whether output j can be computed from the grid's factorised firing strengths: a
        Takagi-Sugeno weighted average of linear or constant consequents over every rule."""
        d = out.defuzzifier
        if self.grid is None or d is None or d.kind != "weighted_average" or not out.enabled:
            return False
        rules = self.outputs_rules[j]
        if not self.identity_rules[j] or any(p.hedges for _, p in rules):
            return False
        kinds = {t.kind for t in self.term_lists[j]}
        ts_type = d.ts_type
        if ts_type is None or ts_type == "automatic":
            ts_type = "tsukamoto" if kinds <= MONOTONIC else "takagi_sugeno"
        return ts_type == "takagi_sugeno" and kinds <= {"linear", "constant"}

    def _literal(self, p: ir.Proposition, input_index: dict[str, int]) -> _Literal:
        i = input_index[p.variable]
        if p.hedges and p.hedges[-1] == "any":
            return _Literal(i, -1, p.hedges)
        variable = self.system.inputs[i]
        term = term_of(variable, p.term or "")
        t = max(k for k, candidate in enumerate(variable.terms) if candidate is term)
        return _Literal(i, t, p.hedges)

    def _conjunction(
        self, node: ir.Expression, input_index: dict[str, int], literals: dict[_Literal, int]
    ) -> dict[int, int] | None:
        """Literal counts of a pure conjunction, or None when OR / NOT need the slow path."""
        if isinstance(node, ir.Proposition):
            literal = self._literal(node, input_index)
            column = literals.setdefault(literal, len(literals))
            return {column: 1}
        if isinstance(node, ir.And):
            left = self._conjunction(node.left, input_index, literals)
            right = self._conjunction(node.right, input_index, literals)
            if left is None or right is None:
                return None
            for k, v in right.items():
                left[k] = left.get(k, 0) + v
            return left
        return None

    def _stack(self, key: tuple, terms: dict, keys: list) -> _Stack:  # type: ignore[type-arg]
        """The stack of the terms `keys` of `terms` (a module's term dict, built once when it
        is compiled): looked up by that dict's identity, so a forward pass does not walk the
        terms; a copied module (its own dict) builds its own stacks."""
        cached = self._stacks.get(key)
        if cached is not None and cached[0] is terms:
            return cached[1]
        modules = [terms[k] for k in keys]
        if cached is None or any(
            a is not b for a, b in zip(cached[1].modules, modules, strict=True)
        ):
            cached = (terms, _Stack(modules))
        else:
            cached = (terms, cached[1])
        self._stacks[key] = cached
        return cached[1]

    # -- evaluation ----------------------------------------------------------------------------
    def forward(
        self, x: Tensor, module: nn.Module, trace: bool = False
    ) -> tuple[Tensor, Trace | None]:
        system = self.system
        terms = module._terms  # type: ignore[attr-defined]
        if self.clamp:
            lower, upper = self._buffers["lower"], self._buffers["upper"]
            if x.requires_grad:  # min/max: their gradient at a bound is what it always was
                x = torch.maximum(torch.minimum(x, upper.to(x.dtype)), lower.to(x.dtype))
            else:
                x = torch.clamp(x, lower.to(x.dtype), upper.to(x.dtype))
        base = self._base_log_memberships(x, terms)
        log_weights = module.rules.log_weights()  # type: ignore[attr-defined]
        grid = self.grid is not None and log_weights is None and not trace
        log_firing: Tensor | None = None
        context: Context | None = None
        ys, fell_back = [], []
        for j, out in enumerate(system.outputs):
            if grid and self.grid_outputs[j]:
                y, none_fired = self._grid_output_value(out, base, terms, x)
            else:
                if context is None:
                    context = Context(x, {v.name: x[:, i] for i, v in enumerate(system.inputs)})
                if log_firing is None:
                    literals = self._literal_matrix(base)
                    log_firing = self._log_firing(x, literals, base, terms, log_weights)
                y, none_fired = self._output(j, out, x, log_firing, terms, context)
            ys.append(y)
            fell_back.append(none_fired)
        if len(ys) == 1:
            y, fell = ys[0][:, None], fell_back[0][:, None]
        else:
            y = torch.stack(ys, dim=1) if ys else x[:, :0]
            fell = (
                torch.stack(fell_back, dim=1)
                if fell_back
                else torch.zeros_like(y, dtype=torch.bool)
            )
        y, fell = self._nan_inputs(x, y, fell)
        if not trace:
            return y, None
        memberships = {}
        for i, variable in enumerate(system.inputs):
            cols = [self.base_columns[(i, t)] for t in range(len(variable.terms))]
            memberships[variable.name] = torch.exp(base[:, cols]) if cols else x[:, :0]
        return y, Trace(
            memberships,
            torch.exp(log_firing),
            self.rules_labels,
            fell,
            tuple(o.name for o in system.outputs),
        )

    def _grid_output_value(self, out, base, terms, x):  # type: ignore[no-untyped-def]
        """A grid partition's Takagi-Sugeno output: each input's memberships normalised, so the
        firing strengths, their products over the inputs, already sum to 1 and no row maximum,
        shift or sum over the rules is needed (see `_GridTakagiSugeno`)."""
        term_list = self.term_lists[self.output_index[out.name]]
        if self._consequents(out, term_list).kinds == {"constant"}:
            coefficients = self._constant_vector(out, term_list, terms)[:, None]
            inputs = None
        else:
            coefficients = self._consequent_matrix(out, term_list, terms, x)
            inputs = x
        if not self.grid_identity:  # rules in another order than the cells: reorder once
            coefficients = coefficients.index_select(0, self._buffers["grid_rules"])
        dtype = base.dtype
        y, none_fired = _GridTakagiSugeno.apply(
            base,
            coefficients,
            inputs,
            self._buffers["grid_cells"].to(dtype),
            tuple(self.grid_sizes),
            out.default,
        )
        if out.lock_range:
            y = torch.clamp(y, out.minimum, out.maximum)
        return y, none_fired

    def _base_log_memberships(self, x: Tensor, terms) -> Tensor:  # type: ignore[no-untyped-def]
        pieces = []
        by_input: Tensor | None = None
        for g, group in enumerate(self.groups):
            stack = self._stack(("in", g), terms, group.keys)
            picks = self._buffers[f"group_inputs_{g}"]
            if stack.mapped_gaussians:  # mapped inside the Function: no mapping ops here
                # term-major (see _MappedGaussianLog): the columns as a view of (terms, N)
                if by_input is None:
                    by_input = x.T.contiguous()
                columns = by_input.index_select(0, picks).T
                lower, upper = stack.bounds()
                args = (columns, stack.raw(), lower, upper, stack.log_heights())
                pieces.append(_MappedGaussianLog.apply(*args))
                continue
            columns = x.index_select(1, picks)
            values = stack()
            heights = stack.heights()
            params = list(values.unbind(dim=1))
            if group.kind == "discrete":
                mu = membership("discrete", columns, list(values[0].unbind()), heights[0])
                pieces.append(_safe_log(mu))
            elif group.kind in ("linear", "function"):
                key = group.keys[0]
                context = Context(x, {v.name: x[:, i] for i, v in enumerate(self.system.inputs)})
                mu = membership(
                    group.kind,
                    columns[:, 0],
                    list(values[0].unbind()),
                    heights[0],
                    self.formulas.get(key),
                    context,
                )
                pieces.append(_safe_log(mu)[:, None])
            else:
                # term-major columns here too: elementwise ops keep their input's layout, so
                # the membership formulas run along the batch
                if by_input is None:
                    by_input = x.T.contiguous()
                columns = by_input.index_select(0, picks).T
                log_h = stack.log_heights()
                pieces.append(_log_membership(group.kind, columns, params, heights, log_h))
        if not pieces:
            return x.new_zeros(x.shape[0], 0)
        base = torch.cat(pieces, dim=1) if len(pieces) > 1 else pieces[0]
        return base if self.base_in_order else base.index_select(1, self.base_order)

    def _literal_matrix(self, base: Tensor) -> Tensor:
        if not self.extras:
            return base
        columns = []
        for literal in self.extras:
            if literal.term < 0:
                value = base.new_zeros(base.shape[0])
                if literal.hedges[:-1]:
                    value = _safe_log(_apply(literal.hedges[:-1], torch.exp(value)))
                columns.append(value)
                continue
            value = base[:, self.base_columns[(literal.input, literal.term)]]
            columns.append(_log_hedges(literal.hedges, value))
        return torch.cat([base, torch.stack(columns, dim=1)], dim=1)

    def _log_firing(self, x, literals, base, terms, log_weights) -> Tensor:  # type: ignore[no-untyped-def]
        n = x.shape[0]
        if self.fast_is_all:  # every rule a conjunction, in order: one matrix product
            firing = literals @ self.incidence.to(literals.dtype)
            return firing if log_weights is None else firing + log_weights
        pieces, order = [], []
        if self.fast:
            pieces.append(literals @ self.incidence.to(literals.dtype))
            order.extend(r for r, _ in self.fast)
        for r, antecedent in self.slow:
            pieces.append(self._slow(antecedent, base)[:, None])
            order.append(r)
        full = torch.full((n, self.n_rules), LOG_ZERO, dtype=x.dtype, device=x.device)
        if pieces:
            index = torch.tensor(order, dtype=torch.long, device=x.device)
            full = full.index_copy(1, index, torch.cat(pieces, dim=1))
        return full if log_weights is None else full + log_weights

    def _slow(self, node: ir.Expression, base: Tensor) -> Tensor:
        if isinstance(node, ir.Proposition):
            i = next(k for k, v in enumerate(self.system.inputs) if v.name == node.variable)
            literal = self._literal(node, {node.variable: i})
            if literal.term < 0:
                return _safe_log(_apply(node.hedges, torch.zeros_like(base[:, 0])))
            return _log_hedges(node.hedges, base[:, self.base_columns[(i, literal.term)]])
        if isinstance(node, ir.Not):
            return _log1m(self._slow(node.operand, base))
        left, right = self._slow(node.left, base), self._slow(node.right, base)
        if isinstance(node, ir.And):
            return left + right
        # probabilistic sum: 1 - (1 - a)(1 - b), in log space
        return _log1m(_log1m(left) + _log1m(right))

    def _output(self, j, out, x, log_firing, terms, context):  # type: ignore[no-untyped-def]
        rules = self.outputs_rules[j]
        if not rules or not out.enabled:
            fallback = torch.full((x.shape[0],), out.default, dtype=x.dtype, device=x.device)
            return fallback, torch.ones_like(fallback, dtype=torch.bool)
        if self.identity_rules[j]:
            logits = log_firing
        else:
            logits = log_firing.index_select(1, getattr(self, f"output_rules_{j}"))
        for k, (_, p) in enumerate(rules):
            if p.hedges:  # hedges on a conclusion act on its firing strength
                logits = logits.clone()
                logits[:, k] = _log_hedges(p.hedges, logits[:, k])
        term_list = self.term_lists[j]
        d = out.defuzzifier
        integral = d is None or d.kind in ir.INTEGRAL_DEFUZZIFIERS
        if integral:
            centroids, log_areas = self._centroids(out, term_list, terms, x)
            logits = logits + log_areas
        # Normalise in log space: shift by the row maximum (a constant for the gradient, so it is
        # detached), exponentiate, and divide the weighted sums by the sum of weights at the end.
        top = logits.amax(dim=1, keepdim=True)
        none_fired = top[:, 0] <= _FIRED
        weights = torch.exp(logits - top.detach())
        if integral:
            y = (weights @ centroids) / weights.sum(dim=1)
        else:
            y = self._weighted(out, term_list, terms, context, logits, weights)
            if d.kind == "weighted_sum":
                y = y * torch.exp(top.detach()[:, 0])
            else:
                y = y / weights.sum(dim=1)
        y = torch.where(none_fired | torch.isnan(y), out.default, y)
        if out.lock_range:
            y = torch.clamp(y, out.minimum, out.maximum)
        return y, none_fired

    def _centroids(self, out, term_list, terms, x):  # type: ignore[no-untyped-def]
        d = out.defuzzifier or ir.Defuzzifier("centroid")
        grid_spec = ir.Defuzzifier(d.kind, min(d.resolution, _CENTROID_POINTS), d.sampling)
        grid = sample_points(grid_spec, out.minimum, out.maximum, x.dtype, x.device)
        unique: dict[str, int] = {}
        for term in term_list:
            unique.setdefault(term.name, len(unique))
        rows = []
        for name in unique:
            module = terms[(out.name, name)]
            term = term_of(out, name)
            rows.append(
                membership(
                    term.kind,
                    grid,
                    list(module.constrained().unbind()),
                    module.height,
                    self.formulas.get((out.name, name)),
                    Context(x, {}),
                )
            )
        # Negative memberships (formulas can give them) count as 0, as aggregation from 0 does.
        mu = torch.stack(rows).clamp_min(0.0)  # (terms, points)
        area = mu.sum(dim=1)
        centroid = (mu * grid).sum(dim=1) / area
        pick = torch.tensor([unique[t.name] for t in term_list], dtype=torch.long, device=x.device)
        return centroid.index_select(0, pick), _safe_log(area).index_select(0, pick)

    def _weighted(self, out, term_list, terms, context, logits, weights):  # type: ignore[no-untyped-def]
        """Sum over rules of weight times consequent value (weights not yet normalised)."""
        d = out.defuzzifier
        ts_type = d.ts_type if d is not None else None
        kinds = {t.kind for t in term_list}
        if ts_type is None or ts_type == "automatic":
            ts_type = "tsukamoto" if kinds <= MONOTONIC else "takagi_sugeno"
        if kinds <= {"linear", "constant"} and ts_type == "takagi_sugeno":
            # sum_r w_r (c_r . x + d_r) = ((w @ C) * x).sum(1) + w @ d: no (N, rules) matrix of
            # consequent values is ever built.
            if kinds == {"constant"}:  # zeroth order: the weighted constants
                return weights @ self._constant_vector(out, term_list, terms)
            coefficients = self._consequent_matrix(out, term_list, terms, context.inputs)
            augmented = torch.cat([context.inputs, context.inputs.new_ones(len(weights), 1)], 1)
            return ((weights @ coefficients) * augmented).sum(dim=1)
        columns = []
        for k, term in enumerate(term_list):
            module = terms[(out.name, term.name)]
            params = list(module.constrained().unbind())
            w = torch.exp(logits[:, k])
            if ts_type == "tsukamoto":
                columns.append(tsukamoto(term.kind, w, params, module.height))
            else:
                formula = self.formulas.get((out.name, term.name))
                columns.append(membership(term.kind, w, params, module.height, formula, context))
        return (weights * torch.stack(columns, dim=1)).sum(dim=1)

    def _consequents(self, out, term_list) -> _Consequents:  # type: ignore[no-untyped-def]
        """What the rules' consequent terms are, worked out once per output (not per pass)."""
        cached = self._consequent_plans.get(out.name)
        if cached is None or cached.term_list is not term_list:
            cached = _Consequents(out.name, term_list)
            self._consequent_plans[out.name] = cached
        return cached

    def _constant_vector(self, out, term_list, terms) -> Tensor:  # type: ignore[no-untyped-def]
        """(rules,): the constant of each rule's consequent."""
        plan = self._consequents(out, term_list)
        names, unique = plan.names, plan.unique
        values = self._stack(("const", out.name), terms, plan.unique_keys)()[:, 0]
        if len(unique) == len(names):
            return values
        pick = self._picks.get(out.name)
        if pick is None or pick.device != values.device:
            index = [unique.index(n) for n in names]
            pick = self._picks[out.name] = torch.tensor(index, device=values.device)
        return values.index_select(0, pick)

    def _consequent_matrix(self, out, term_list, terms, inputs) -> Tensor:  # type: ignore[no-untyped-def]
        """(rules, inputs + 1): linear coefficients per rule; a constant is slopes 0."""
        plan = self._consequents(out, term_list)
        names, unique = plan.names, plan.unique
        if plan.all_linear_once:
            # one linear term per rule, in rule order: the stacked coefficients are the matrix
            return self._stack(("out", out.name), terms, plan.keys)()
        rows = {}
        for name in unique:
            row = terms[(out.name, name)].constrained()
            if term_of(out, name).kind == "constant":
                row = torch.cat([row.new_zeros(inputs.shape[1]), row])
            rows[name] = row
        return torch.stack([rows[n] for n in names])

    def _nan_inputs(self, x: Tensor, y: Tensor, fell: Tensor) -> tuple[Tensor, Tensor]:
        nan = torch.isnan(x)
        if not bool(nan.any()):  # the common case: one reduction, not two
            return y, fell
        rows = nan.any(dim=1)
        defaults = torch.tensor(
            [o.default for o in self.system.outputs], dtype=y.dtype, device=y.device
        )
        warnings.warn(
            f"{int(rows.sum())} input row(s) hold NaN: outputs set to the declared default there",
            RuntimeWarning,
            stacklevel=8,  # the caller of module(x), past both modules' __call__
        )
        return torch.where(rows[:, None], defaults, y), fell | rows[:, None]


class _GaussianLog(torch.autograd.Function):
    """log of gaussian memberships, log h - (x - mean)^2 / (2 sigma^2), and its gradient by x,
    mean and sigma in a handful of ops (autograd's graph of the same formula has six nodes, a
    division's backward among them). The log-height is a constant (heights never learn)."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: torch.autograd.function.FunctionCtx,
        x: Tensor,
        mean: Tensor,
        sigma: Tensor,
        log_h: Tensor,
    ) -> Tensor:
        diff = x - mean
        ctx.save_for_backward(diff, sigma)
        ctx.shapes = (x.shape, mean.shape)  # type: ignore[attr-defined]
        # log_h - diff^2 / (2 sigma^2), in place on one fresh tensor
        return torch.square(diff).div_(2.0 * sigma**2).neg_().add_(log_h)

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: torch.autograd.function.FunctionCtx, grad: Tensor
    ) -> tuple[Tensor | None, ...]:
        diff, sigma = ctx.saved_tensors  # type: ignore[attr-defined]
        x_shape, mean_shape = ctx.shapes  # type: ignore[attr-defined]
        need_x, need_mean, need_sigma = ctx.needs_input_grad[:3]  # type: ignore[attr-defined]
        # d/dx = -(x - mean) / sigma^2 = -d/dmean; d/dsigma = (x - mean)^2 / sigma^3
        pull = (grad * diff).div_(sigma**2)
        d_x = (-pull).sum_to_size(x_shape) if need_x else None
        d_mean = pull.sum_to_size(mean_shape) if need_mean else None
        d_sigma = (pull * diff).sum_to_size(sigma.shape) / sigma if need_sigma else None
        return d_x, d_mean, d_sigma, None


class _MappedGaussianLog(torch.autograd.Function):
    """`_GaussianLog` of learnable gaussians straight from their stored values, raw (n, 2):
    mean = lower + (upper - lower) * sigmoid(raw[:, 0]), sigma = softplus(raw[:, 1]), as
    `map_parameters` maps a bounded (location, positive) term; the gradient goes back to raw
    the way autograd takes it through those ops (sigmoid's grad * (1 - s) * s, softplus's
    threshold of 20), without a graph node per op (the mapping's nodes took a tenth of a grid's
    training step). tests/fuzzc/compiler/test_smooth_functions.py holds it to map_parameters.

    Works term-major: the (N, n) columns and the result are transposed views of (n, N)
    tensors when the caller builds them so (`_base_log_memberships` does), so every op runs
    along the batch, not along rows of n (short inner loops are what CPU kernels do worst).
    Any layout of `columns` and of the incoming gradient is accepted."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: torch.autograd.function.FunctionCtx,
        columns: Tensor,
        raw: Tensor,
        lower: Tensor,
        upper: Tensor,
        log_h: Tensor,
    ) -> Tensor:
        span = upper - lower
        unit = torch.sigmoid(raw[:, 0])
        mean = lower + span * unit
        sigma = nn.functional.softplus(raw[:, 1])
        diff = columns.T.sub(mean[:, None])  # (n, N)
        ctx.save_for_backward(diff, sigma, raw, span, unit)
        scale = (-0.5 / sigma**2)[:, None]
        return torch.square(diff).mul_(scale).add_(log_h[:, None]).T

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: torch.autograd.function.FunctionCtx, grad: Tensor
    ) -> tuple[Tensor | None, ...]:
        diff, sigma, raw, span, unit = ctx.saved_tensors  # type: ignore[attr-defined]
        need_x, need_raw = ctx.needs_input_grad[:2]  # type: ignore[attr-defined]
        pull = (grad.T * diff).mul_((1.0 / sigma**2)[:, None])  # (n, N)
        d_x = -pull.T if need_x else None
        d_raw = None
        if need_raw:
            d_mean = pull.sum(dim=1)
            d_sigma = (pull.mul_(diff)).sum(dim=1) / sigma
            d_unit = (d_mean * span) * (1 - unit) * unit
            z = torch.exp(raw[:, 1])
            d_width = torch.where(raw[:, 1] > 20.0, d_sigma, d_sigma * z / (z + 1))
            d_raw = torch.stack([d_unit, d_width], dim=1)
        return d_x, d_raw, None, None, None


def _outer_products(pieces: list[Tensor]) -> Tensor:
    """Row-major products over the pieces' rows, (prod of rows, N), pieces (rows_i, N): a grid's
    firing strengths from its inputs' memberships. Halves first, so the one full-size op is the
    last multiplication (twice as fast as exp of cells @ log-memberships, which writes the
    (cells, N) matrix twice and sums in a matrix product)."""
    if len(pieces) == 1:
        return pieces[0]
    half = len(pieces) // 2
    left, right = _outer_products(pieces[:half]), _outer_products(pieces[half:])
    return (left[:, None, :] * right[None, :, :]).view(-1, left.shape[1])


class _GridTakagiSugeno(torch.autograd.Function):
    """A Takagi-Sugeno output of a grid partition, forward and backward in few, large ops.

    Takes the log-memberships `base` (N, base columns, input by input), the consequents in cell
    order `c` ((cells, inputs + 1) linear, or (cells, 1) constant), the inputs x ((N, inputs),
    or None for constants), the 0/1 matrix `cells` (cells, base columns: the terms each cell
    reads) and `sizes`, the number of terms of each input (each input's terms are a contiguous
    range of base columns).

    Each input's log-memberships are shifted by their maximum (so a row far out in every set
    does not underflow; the output does not change when one input's are all shifted alike);
    a cell's firing strength is the product of its terms' shifted memberships, V (cells, N),
    built by outer products (`_outer_products`), and they sum to the product D over the inputs
    of their shifted memberships' sums (each at least 1). Then
    y = (sum_cells V * (c . [x, 1])) / D = ((c^T @ V) . [x, 1]) / D.

    The backward pass needs no graph: with q = dy / D and G = [q x, q, -q y] (the last row the
    normaliser's share), H = V * ([c, 1] @ G) is the gradient by the log firing strengths, the
    one by `base` is cells^T @ H, by c (G[:-1] @ V^T)^T, by x q (c^T @ V) without its last
    row. Everything is term-major, (cells, N) and (terms, N), so every elementwise op and
    reduction runs along the batch: (N, cells) row-major kernels with short rows and
    row-broadcasts were most of this step's time on a CPU.

    Returns y and the rows where no rule fires (an input with every membership exactly zero);
    those and rows where y is NaN take `default`.
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: torch.autograd.function.FunctionCtx,
        base: Tensor,
        coefficients: Tensor,
        inputs: Tensor | None,
        cells: Tensor,
        sizes: tuple[int, ...],
        default: float,
    ) -> tuple[Tensor, Tensor]:
        terms = base.T.contiguous()  # (base columns, N): free when base is term-major already
        n, k = terms.shape[1], len(sizes)
        width = sizes[0] if len(set(sizes)) == 1 else 0
        if width:
            by_input = terms.view(k, width, n)
            top = by_input.amax(dim=1)  # (inputs, N)
            memberships = torch.exp(by_input - top[:, None])
            sums = memberships.sum(dim=1)
            pieces = list(memberships.unbind(dim=0))
        else:
            split = terms.split(sizes, dim=0)
            top = torch.stack([piece.amax(dim=0) for piece in split])
            pieces = [torch.exp(piece - t) for piece, t in zip(split, top, strict=True)]
            sums = torch.stack([piece.sum(dim=0) for piece in pieces])
        total = sums.prod(dim=0)  # (N,): the sum of every cell's firing strength
        none_fired = top.sum(dim=0) + torch.log(total) <= _FIRED
        strengths = _outer_products(pieces)  # (cells, N)
        mixed = coefficients.T @ strengths  # (inputs + 1, N), or (1, N)
        if inputs is None:
            y = mixed[0] / total
        else:
            y = torch.linalg.vecdot(mixed[:-1], inputs.T, dim=0).add_(mixed[-1]).div_(total)
        fell_back = none_fired | torch.isnan(y)
        y = y.masked_fill_(fell_back, default)
        ctx.save_for_backward(strengths, coefficients, inputs, mixed, cells, total, y, fell_back)
        ctx.mark_non_differentiable(none_fired)
        return y, none_fired

    @staticmethod
    def backward(  # type: ignore[override]
        ctx: torch.autograd.function.FunctionCtx, dy: Tensor, _: Tensor | None
    ) -> tuple[Tensor | None, ...]:
        saved = ctx.saved_tensors  # type: ignore[attr-defined]
        strengths, coefficients, inputs, mixed, cells, total, y, fell_back = saved
        # the default does not depend on anything; 0 * a NaN default would not be 0
        q = dy.masked_fill(fell_back, 0.0).div_(total)
        width = coefficients.shape[1]
        g = q.new_empty(width + 1, q.shape[0])
        if inputs is not None:
            torch.mul(inputs.T, q, out=g[:-2])
        g[-2] = q
        torch.mul(y.masked_fill(fell_back, 0.0), q, out=g[-1]).neg_()
        need_base, need_c, need_x = ctx.needs_input_grad[:3]  # type: ignore[attr-defined]
        d_base = d_c = d_x = None
        if need_base:
            spread = torch.cat([coefficients, coefficients.new_ones(len(coefficients), 1)], 1)
            by_cell = (spread @ g).mul_(strengths)  # (cells, N)
            d_base = (cells.T @ by_cell).T
        if need_c:
            d_c = (g[:-1] @ strengths.T).T
        if need_x and inputs is not None:
            d_x = (mixed[:-1] * q).T
        return d_base, d_c, d_x, None, None, None


class _Consequents:
    """The consequent terms of one output's rules, in rule order, as the evaluation reads them."""

    def __init__(self, output: str, term_list: list[ir.Term]) -> None:
        self.term_list = term_list
        self.names = [t.name for t in term_list]
        self.unique = list(dict.fromkeys(self.names))
        self.keys = [(output, n) for n in self.names]
        self.unique_keys = [(output, n) for n in self.unique]
        self.kinds = {t.kind for t in term_list}
        self.all_linear_once = len(self.unique) == len(self.names) and self.kinds == {"linear"}


class _Stack:
    """Constrained (n, k) values of n terms, mapped in one go when they share a mapping.

    Built once per group of terms; what can be decided from the specs is decided here, so a
    forward pass does one stack of the stored values and one vectorised mapping.
    """

    def __init__(self, modules: list) -> None:  # type: ignore[type-arg]
        self.modules = modules
        specs = {stack_signature(m) for m in modules}
        self.shared = len(specs) == 1 and len(modules) > 1
        spec = modules[0].spec
        holders = [m._packed[0] if m._packed else None for m in modules]
        first = holders[0]
        self.packed = (
            first[0]
            if first is not None
            and all(h is not None and h[0] is first[0] and h[1] == i for i, h in enumerate(holders))
            and first[0].weight.shape[0] == len(modules)
            else None
        )
        self.identity = not spec.learnable or (
            not spec.chain and all(r == FREE for r in spec.roles)
        )
        # learnable gaussians stored as a logit of the mean within the bounds and a softplus
        # argument of the width: `_MappedGaussianLog` maps and evaluates them in one Function
        self.mapped_gaussians = (
            self.shared
            and spec.kind == "gaussian"
            and spec.learnable
            and not spec.chain
            and spec.roles == (LOCATION, POSITIVE)
            and is_bounded(spec)
        )
        # Constant buffers stacked once; .to() replaces every term's buffers, so the first
        # term's buffer tells whether they are still the ones stacked.
        self._bounds: tuple[Tensor, Tensor, Tensor] | None = None
        self._heights: tuple[Tensor, Tensor, Tensor] | None = None

    def bounds(self) -> tuple[Tensor, Tensor]:
        first = self.modules[0]._buffers["lower"]
        if self._bounds is None or self._bounds[0] is not first:
            lower, upper = _bounds(self.modules)
            self._bounds = (first, lower, upper)
        return self._bounds[1], self._bounds[2]

    def heights(self) -> Tensor:
        first = self.modules[0]._buffers["height"]
        if self._heights is None or self._heights[0] is not first:
            heights = _heights(self.modules)
            self._heights = (first, heights, _safe_log(heights))
        return self._heights[1]

    def log_heights(self) -> Tensor:
        self.heights()
        assert self._heights is not None
        return self._heights[2]

    def raw(self) -> Tensor:
        """The stored (n, k) values of a shared stack."""
        if self.packed is not None:  # the rows of one packed parameter, in order: no stacking
            return self.packed.weight
        raw = torch.stack([p for m in self.modules for p in m.parameters_in_order()])
        return raw.view(len(self.modules), -1)

    def __call__(self) -> Tensor:
        modules = self.modules
        if len(modules) == 1:
            return modules[0].constrained()[None]
        if not self.shared:
            return torch.stack([m.constrained() for m in modules])
        raw = self.raw()
        if self.identity:
            return raw
        lower, upper = self.bounds()
        return map_parameters(modules[0].spec, raw, lower, upper)


def _stack_constrained(modules: list) -> Tensor:  # type: ignore[type-arg]
    return _Stack(modules)()


# For other stages (the fit's set geometry): terms that map alike, constrained in one call.
TermStack = _Stack


def stack_signature(module: TermParameters) -> tuple[object, ...]:
    """Terms with the same signature map alike: a `TermStack` of them maps them in one call."""
    spec = module.spec
    return (spec.kind, spec.roles, spec.chain, spec.learnable, is_bounded(spec))


# Stacked bounds of a group of terms: constant buffers, stacked once per device and dtype.
_BOUNDS: dict[tuple[int, ...], tuple[Tensor, Tensor]] = {}


def _heights(modules: list) -> Tensor:  # type: ignore[type-arg]
    key = ("h", *(id(m.height) for m in modules))
    cached = _BOUNDS.get(key)  # type: ignore[arg-type]
    first = modules[0].height
    if cached is None or cached[0].device != first.device or cached[0].dtype != first.dtype:
        cached = (torch.stack([m.height for m in modules]), first)
        _BOUNDS[key] = cached  # type: ignore[index]
    return cached[0]


def _bounds(modules: list) -> tuple[Tensor, Tensor]:  # type: ignore[type-arg]
    key = tuple(id(m.lower) for m in modules)
    cached = _BOUNDS.get(key)
    first = modules[0].lower
    if cached is None or cached[0].device != first.device or cached[0].dtype != first.dtype:
        cached = (torch.stack([m.lower for m in modules]), torch.stack([m.upper for m in modules]))
        if len(_BOUNDS) > 4096:  # many compiled modules over a long session: start afresh
            _BOUNDS.clear()
        _BOUNDS[key] = cached
    return cached


def _apply(hedges: tuple[str, ...], mu: Tensor) -> Tensor:
    for hedge in reversed(hedges):
        mu = HEDGES[hedge](mu)
    return mu


def _log_hedges(hedges: tuple[str, ...], log_mu: Tensor) -> Tensor:
    """Hedges on a log-membership: powers stay in log space; the others go through mu."""
    for hedge in reversed(hedges):
        if hedge == "very":
            log_mu = 2.0 * log_mu
        elif hedge == "somewhat":
            log_mu = 0.5 * log_mu
        elif hedge == "not":
            log_mu = _log1m(log_mu)
        elif hedge == "any":
            log_mu = torch.zeros_like(log_mu)
        else:
            log_mu = _safe_log(HEDGES[hedge](torch.exp(log_mu)))
    return log_mu

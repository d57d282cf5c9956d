"""The least-squares half of Jang's hybrid rule: Takagi-Sugeno consequents solved in one go.

With the premises (membership functions, rule weights) held still, a weighted-average
Takagi-Sugeno output is linear in its consequents:

    y(x) = sum_r wbar_r(x) * (c_r . x + d_r),   wbar_r = w_r / sum_s w_s

so the consequents that minimise the squared error are a linear least-squares problem whose
design matrix has, per learnable consequent term, the block wbar_r(x) * [x, 1] (summed over
the rules that conclude that term). Consequents not marked `learn` stay as written: their part
of the prediction is moved to the right-hand side.

The solve runs in float64 with a small ridge (Tikhonov) term, `ridge * mean(diag(A^T A))`,
which keeps it well posed when a rule barely fires on the data (its columns nearly vanish) and
is the least-squares counterpart of the regularisers on the gradient side. Bounds: linear
coefficients are unbounded in fuzzc (the compiler maps them freely), so the solution is used
as is; a zero-order constant is mapped by a sigmoid inside its bounds, so its solution is
clipped just inside them before it is written back.

`ConsequentSolver.build` decides which targeted outputs qualify (weighted average or weighted
sum, every term `linear` with one coefficient per input plus a constant, or `constant`, no
hedges on conclusions); the others are left to the gradient step. After building, the design
matrix is checked against the module's own forward pass, so a structure this module does not
model is caught rather than fitted wrongly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from fuzzc import ir
from fuzzc.compiler.membership import MONOTONIC

DEFAULT_RIDGE = 1e-7
_EDGE = 1e-6  # how far inside its bounds a solved constant is placed, as a fraction


@dataclass
class _Block:
    """One learnable consequent term: where its columns sit in the design matrix."""

    variable: str
    term: str
    kind: str  # "linear" | "constant"
    start: int
    size: int
    handle: Any  # the compiled TermParameters


@dataclass
class _OutputPlan:
    column: int  # index among the module's outputs
    name: str
    normalise: bool  # weighted average (True) or weighted sum
    rules: list[tuple[int, str]]  # (rule index, consequent term name)
    kinds: dict[str, str]  # term name -> kind
    solved: dict[str, _Block]  # learnable terms, by name
    size: int
    # "linear" / "constant": every rule concludes its own solved term of that kind, the blocks
    # in rule order, so the design matrix is one broadcast product; None otherwise
    one_block_per_rule: str | None = None
    # the packed parameter whose rows are the linear blocks in order (one copy writes them)
    packed_rows: Tensor | None = None


class ConsequentSolver:
    """Solves the learnable consequents of the qualifying outputs by ridge least squares."""

    def __init__(self, plans: list[_OutputPlan], ridge: float, n_inputs: int) -> None:
        self.plans = plans
        self.ridge = ridge
        self.n_inputs = n_inputs

    @classmethod
    def build(
        cls, module: Any, system: ir.FuzzySystem, outputs: tuple[str, ...], ridge: float
    ) -> ConsequentSolver:
        """The solver for those of `outputs` that qualify (possibly none: see `solves`)."""
        plans = []
        n_inputs = len(system.inputs)
        for name in outputs:
            plan = _plan(module, system, name, n_inputs)
            if plan is not None:
                plans.append(plan)
        return cls(plans, ridge, n_inputs)

    @property
    def solves(self) -> bool:
        return any(plan.solved for plan in self.plans)

    def parameters(self) -> list[Tensor]:
        """The stored tensors this solver owns (the gradient step must leave them alone)."""
        owned: list[Tensor] = []
        for plan in self.plans:
            for block in plan.solved.values():
                packed = getattr(block.handle, "_packed", None)
                if packed:
                    owned.append(packed[0][0].weight)
                else:
                    owned.extend(p for p in block.handle.parameters(recurse=False))
        unique: dict[int, Tensor] = {id(t): t for t in owned}
        return list(unique.values())

    def design(self, module: Any, x: Tensor) -> list[tuple[_OutputPlan, Tensor, Tensor]]:
        """Per plan: the design matrix (N, size) and the fixed consequents' part (N,)."""
        with torch.no_grad():
            _, trace = module(x, trace=True)
            firing = trace.firing.to(torch.float64)
            x64 = x.to(torch.float64)
            lower = torch.tensor([v.minimum for v in module.system.inputs], dtype=torch.float64)
            upper = torch.tensor([v.maximum for v in module.system.inputs], dtype=torch.float64)
            x64 = torch.maximum(torch.minimum(x64, upper), lower)  # smooth mode clamps inputs
            augmented = torch.cat([x64, x64.new_ones(len(x64), 1)], dim=1)
            values: dict[tuple[str, str], Tensor] = {}  # fixed consequents, read when needed
            result = []
            for plan in self.plans:
                index = torch.tensor([r for r, _ in plan.rules], dtype=torch.long)
                w = firing.index_select(1, index)
                if plan.normalise:
                    total = w.sum(dim=1, keepdim=True)
                    # A row where no rule fires takes the default; it cannot inform the solve.
                    w = torch.where(total > 0, w / total.clamp_min(1e-300), 0.0)
                fixed = x64.new_zeros(len(x64))
                if plan.one_block_per_rule == "linear":  # the usual case, in two ops
                    a = (w[:, :, None] * augmented[:, None, :]).reshape(len(x64), plan.size)
                    result.append((plan, a, fixed))
                    continue
                if plan.one_block_per_rule == "constant":
                    result.append((plan, w.clone(), fixed))
                    continue
                a = x64.new_zeros(len(x64), plan.size)
                for k, (_, term) in enumerate(plan.rules):
                    basis = augmented if plan.kinds[term] == "linear" else augmented[:, -1:]
                    block = plan.solved.get(term)
                    if block is not None:
                        a[:, block.start : block.start + block.size] += w[:, k : k + 1] * basis
                    else:
                        if (plan.name, term) not in values:
                            stored = module._terms[(plan.name, term)].constrained()
                            values[(plan.name, term)] = stored.to(torch.float64)
                        fixed += w[:, k] * (basis @ values[(plan.name, term)])
                result.append((plan, a, fixed))
            return result

    def solve(self, module: Any, x: Tensor, y: Tensor, columns: list[int]) -> None:
        """Write the least-squares consequents for targets `y` (N, len(columns)) into `module`."""
        for plan, a, fixed in self.design(module, x):
            if not plan.solved or plan.column not in columns:
                continue
            target = y[:, columns.index(plan.column)].to(torch.float64) - fixed
            theta = ridge_solve(a, target, self.ridge)
            self._write(plan, theta)

    def check(self, module: Any, x: Tensor) -> float:
        """Largest difference between the design's prediction and the module's own output."""
        with torch.no_grad():
            y, trace = module(x, trace=True)
            y = y.to(torch.float64)
            values = {k: v.to(torch.float64) for k, v in module.term_parameters().items()}
            worst = 0.0
            for plan, a, fixed in self.design(module, x):
                theta = a.new_zeros(plan.size)
                for block in plan.solved.values():
                    theta[block.start : block.start + block.size] = values[(plan.name, block.term)]
                predicted = a @ theta + fixed
                fired = ~trace.fell_back[:, plan.column]
                gap = (predicted - y[:, plan.column])[fired].abs()
                worst = max(worst, float(gap.max()) if gap.numel() else 0.0)
            return worst

    def _write(self, plan: _OutputPlan, theta: Tensor) -> None:
        with torch.no_grad():
            if plan.packed_rows is not None:  # every block one row of one packed tensor, in order
                stored = plan.packed_rows
                stored.copy_(theta.view(stored.shape).to(stored.dtype))
                return
            for block in plan.solved.values():
                values = theta[block.start : block.start + block.size]
                handle = block.handle
                if block.kind == "constant":
                    values = _inside_bounds(values, handle.spec.lower, handle.spec.upper)
                    raw = _unconstrained(handle, values)
                else:
                    raw = values
                for stored, value in zip(handle.parameters_in_order(), raw, strict=True):
                    stored.copy_(value.to(stored.dtype))


def ridge_solve(a: Tensor, b: Tensor, ridge: float) -> Tensor:
    """argmin ||a t - b||^2 + lam ||t||^2, lam = ridge * mean(diag(a^T a)), in float64.

    Solved as the stacked least-squares problem [a; sqrt(lam) I] t = [b; 0] by QR (well
    conditioned where the normal equations would square the condition number).
    """
    a, b = a.to(torch.float64), b.to(torch.float64)
    n = a.shape[1]
    scale = float((a * a).sum(dim=0).mean()) if a.numel() else 0.0
    lam = ridge * scale if scale > 0 else ridge
    stacked = torch.cat([a, math.sqrt(lam) * torch.eye(n, dtype=torch.float64)])
    rhs = torch.cat([b, b.new_zeros(n)])
    q, r = torch.linalg.qr(stacked)
    return torch.linalg.solve_triangular(r, (q.T @ rhs)[:, None], upper=True)[:, 0]


def _inside_bounds(values: Tensor, lower: float, upper: float) -> Tensor:
    if not (math.isfinite(lower) and math.isfinite(upper)) or upper <= lower:
        return values
    edge = _EDGE * (upper - lower)
    return values.clamp(lower + edge, upper - edge)


def _unconstrained(handle: Any, values: Tensor) -> Tensor:
    from fuzzc.compiler.parameters import unconstrained

    return torch.tensor(unconstrained(handle.spec, values.tolist()), dtype=torch.float64)


def _plan(module: Any, system: ir.FuzzySystem, name: str, n_inputs: int) -> _OutputPlan | None:
    out = system.output(name)
    d = out.defuzzifier
    if d is None or d.kind not in ("weighted_average", "weighted_sum") or not out.enabled:
        return None
    kinds = {t.name: t.kind for t in out.terms}  # a repeated name: the last wins, as compiled
    terms = {t.name: t for t in out.terms}
    ts_type = d.ts_type
    if ts_type in (None, "automatic"):
        ts_type = "tsukamoto" if set(kinds.values()) <= MONOTONIC else "takagi_sugeno"
    if ts_type != "takagi_sugeno":
        return None
    rules: list[tuple[int, str]] = []
    index = -1
    for block in system.rule_blocks:
        for rule in block.rules:
            index += 1
            if not (block.enabled and rule.enabled):
                continue
            for p in rule.consequents:
                if p.variable != name:
                    continue
                if p.hedges or p.term is None:
                    return None
                rules.append((index, p.term))
    if not rules:
        return None
    used = {term for _, term in rules}
    for term in used:
        kind = kinds.get(term)
        if kind == "linear" and len(terms[term].params) != n_inputs + 1:
            return None
        if kind not in ("linear", "constant"):
            return None
    solved, size = {}, 0
    handles = module._terms  # (variable, term) -> TermParameters, as the compiler built them
    for term in dict.fromkeys(t for _, t in rules):
        handle = handles[(name, term)]
        if not handle.spec.learnable or "fixed" in handle.spec.roles:
            continue
        width = n_inputs + 1 if kinds[term] == "linear" else 1
        solved[term] = _Block(name, term, kinds[term], size, width, handle)
        size += width
    column = [v.name for v in system.outputs].index(name)
    normalise = d.kind == "weighted_average"
    plan = _OutputPlan(column, name, normalise, rules, kinds, solved, size)
    order = [solved.get(term) for _, term in rules]
    if len(set(t for _, t in rules)) == len(rules) and all(b is not None for b in order):
        blocks = [b for b in order if b is not None]
        kinds_used = {b.kind for b in blocks}
        width = n_inputs + 1 if kinds_used == {"linear"} else 1
        if len(kinds_used) == 1 and all(b.start == k * width for k, b in enumerate(blocks)):
            plan.one_block_per_rule = blocks[0].kind
            plan.packed_rows = _packed_rows(blocks) if blocks[0].kind == "linear" else None
    return plan


def _packed_rows(blocks: list[_Block]) -> Tensor | None:
    """The packed parameter holding the blocks' linear terms as its rows 0, 1, ..., if any."""
    holders = [getattr(b.handle, "_packed", None) for b in blocks]
    if not all(holders):
        return None
    first = holders[0][0][0]  # type: ignore[index]
    rows_in_order = all(h[0][0] is first and h[0][1] == k for k, h in enumerate(holders))  # type: ignore[index]
    if not rows_in_order or first.weight.shape[0] != len(blocks):
        return None
    if any("fixed" in b.handle.spec.roles for b in blocks):
        return None
    return first.weight

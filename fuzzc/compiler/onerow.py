"""One row on Python floats: the stacked plan's (and smooth mode's) semantics without tensors.

An agent's step, `fuzzc run` and `fuzzc explain` evaluate one row at a time, where a tensor
operation's few microseconds of dispatch are the whole cost: the stacked plan takes some
hundreds of microseconds per row for the shipped rules. `RowExact` and `RowSmooth` are built
once per set of parameter values (alongside `stacked.Prepared`) into closures over floats:
memberships from `scalar.py`, rules as nested calls, outputs summed in the same order as the
tensor paths. A module uses them for a batch of one row on the CPU when nothing needs a
gradient and no trace is asked for. Results are computed in float64 and returned in the
module's dtype: for float64 they agree with the tensor paths to the last bit or two (C library
and torch round exp, log and sqrt differently); for float32 they are the float64 result
rounded, where the tensor paths round every operation.

What they do not cover they decline at build time (None), and the tensor path runs instead:
function terms, integral outputs other than a centroid over disjoint supports with the
maximum (those take the prepared integral on a one-row tensor), discrete terms with unsorted
knots.
"""

from __future__ import annotations

import math
import warnings
from bisect import bisect_left
from collections.abc import Callable

from fuzzc import ir
from fuzzc.compiler import scalar
from fuzzc.compiler.inference import PreparedIntegral
from fuzzc.compiler.scalar import NAN, clamp, maximum, nan_to_num
from fuzzc.compiler.stacked import FloatValues, Shape, StackedExact

Rule = Callable[[list[float]], float]


class Unsupported(Exception):
    """Something this path does not evaluate: the tensor path takes the row."""


def _tree(shape: Shape, block: ir.RuleBlock, leaves, index: dict[tuple[int, int], int]) -> Rule:  # type: ignore[no-untyped-def]
    kind = shape[0]
    if kind == "term":
        leaf = next(leaves)
        k = index[(leaf.input, leaf.term)]
        hedges = shape[1]
        if hedges:
            return lambda m: scalar.apply_hedges(hedges, m[k])
        return lambda m: m[k]
    if kind == "any":
        value = scalar.apply_hedges(shape[1], NAN)
        return lambda m: value
    if kind == "zero":
        return lambda m: 0.0
    if kind == "not":
        inner = _tree(shape[1], block, leaves, index)
        return lambda m: 1 - inner(m)
    left = _tree(shape[1], block, leaves, index)
    right = _tree(shape[2], block, leaves, index)
    norm = (scalar.TNORMS if kind == "and" else scalar.SNORMS)[
        (block.conjunction if kind == "and" else block.disjunction) or ""
    ]
    return lambda m: norm(left(m), right(m))


def _weighted_rule(tree: Rule, weight: float) -> Rule:
    if weight == 1.0:  # 1.0 * d is d, NaN included
        return tree
    return lambda m: weight * tree(m)


class RowExact:
    """`StackedExact` for one row (see the module docstring)."""

    def __init__(
        self, stacked: StackedExact, values: FloatValues, weights: list[float], prepared: object
    ) -> None:
        engine = stacked.engine
        system = self.system = stacked.system
        self.engine = engine
        self.n_inputs = len(system.inputs)
        clamp_all = engine.clamp
        self.bounds = [
            (v.minimum, v.maximum) if (v.lock_range if clamp_all is None else clamp_all) else None
            for v in system.inputs
        ]
        index: dict[tuple[int, int], int] = {}
        self.terms: list[tuple[int, Callable[[float], float]]] = []
        for i, t in stacked.read_terms:
            variable = system.inputs[i]
            params, height = values[(variable.name, variable.terms[t].name)]
            f = scalar.membership_function(variable.terms[t].kind, params, height)
            if f is None:
                raise Unsupported(variable.terms[t].kind)
            index[(i, t)] = len(self.terms)
            self.terms.append((i, f))
        self.rules: list[Rule] = []
        # The commonest rule, `if x is t then ...`: its degree is the term's membership (times
        # its weight), read by index with no call. (rule, membership, weight or None) each.
        simple: list[tuple[int, int, float | None]] = []
        for group in stacked.rule_groups:
            for leaves, r in zip(group.leaves, group.rules, strict=True):
                tree = _tree(group.shape, group.block, iter(leaves), index)
                if group.shape[0] == "term" and not group.shape[1]:
                    k = index[(leaves[0].input, leaves[0].term)]
                    simple.append((len(self.rules), k, None if weights[r] == 1.0 else weights[r]))
                self.rules.append(_weighted_rule(tree, weights[r]))
        self.simple: tuple[list[int], list[tuple[int, float]]] | None = None
        if len(simple) == len(self.rules):
            self.simple = (
                [k for _, k, _ in simple],
                [(r, w) for r, _, w in simple if w is not None],
            )
        self.extra = [(a.rule, a.hedges) for a in stacked.activations if a.hedges]
        rows: list[int] = []
        extra_row = len(self.rules)
        for a in stacked.activations:
            rows.append(extra_row if a.hedges else a.rule)
            extra_row += bool(a.hedges)
        self.outputs: list[Callable[[list[float], list[float]], float] | None] = []
        plans = prepared.outputs  # type: ignore[attr-defined]
        for j, out in enumerate(system.outputs):
            mine = [(rows[k], a) for k, a in enumerate(stacked.activations) if a.output == j]
            if plans[j] is None:
                self.outputs.append(None)
            elif isinstance(plans[j], PreparedIntegral):
                self.outputs.append(_integral(plans[j]))
            else:
                self.outputs.append(self._weighted(out, mine, values))
        self.locked = [j for j, o in enumerate(system.outputs) if o.lock_previous]
        self.clamps = any(b is not None for b in self.bounds)
        # clamp(v, -inf, inf) is v (NaN included): one comprehension clamps every input.
        self.lows = [-math.inf if b is None else b[0] for b in self.bounds]
        self.highs = [math.inf if b is None else b[1] for b in self.bounds]
        self.direct = self._direct(weights)
        self._unset = [NAN] * len(system.outputs)  # the previous values `many` never reads
        self.reads = [
            [i for i, v in enumerate(system.inputs) if v.name in engine.dependencies[o.name]]
            for o in system.outputs
        ]

    def _weighted(self, out: ir.OutputVariable, mine, values: FloatValues):  # type: ignore[no-untyped-def]
        order: dict[str, int] = {}
        members: list[list[int]] = []
        terms: list[ir.Term] = []
        for row, a in mine:
            if a.term.name not in order:
                order[a.term.name] = len(members)
                members.append([])
                terms.append(a.term)
            members[order[a.term.name]].append(row)
        snorm = scalar.SNORMS[out.aggregation or "unbounded_sum"]
        ts_type = self.engine.weighted_types[out.name]
        n = self.n_inputs
        consequents: list[Callable[[float, list[float]], float]] = []
        for term in terms:
            params, height = values[(out.name, term.name)]
            consequents.append(_consequent(term.kind, ts_type, list(params), height, n))
        weighted_sum = out.defuzzifier is not None and out.defuzzifier.kind == "weighted_sum"
        groups = list(zip(members, consequents, strict=True))
        # A constant consequent's z(w, x) is `1.0 * value`, the same number every call; and the
        # maximum of degrees that are never NaN (every activated degree went through
        # nan_to_num) is the larger one, which nan_to_num keeps: both without a call.
        fixed = [
            (rows, getattr(z, "constant", None)) for rows, z in groups if hasattr(z, "constant")
        ]
        if fixed and len(fixed) == len(groups) and snorm is maximum:

            def constants(activated: list[float], x: list[float]) -> float:
                total = weights = 0.0
                for rows, c in fixed:
                    w = activated[rows[0]]
                    for r in rows[1:]:
                        a = activated[r]
                        if not w >= a:
                            w = a
                    total = total + w * c
                    weights = weights + w
                y = scalar.div(total, weights)
                return y * weights if weighted_sum else y

            constants.fixed = (fixed, weighted_sum)  # type: ignore[attr-defined]
            return constants

        def value(activated: list[float], x: list[float]) -> float:
            if not groups:
                return NAN
            total = weights = 0.0
            for rows, z in groups:
                w = activated[rows[0]]
                for r in rows[1:]:
                    w = nan_to_num(snorm(w, activated[r]))
                total = total + w * z(w, x)
                weights = weights + w
            y = scalar.div(total, weights)
            return y * weights if weighted_sum else y

        return value

    def __call__(self, row: list[float], previous: list[float]) -> tuple[list[float], list[float]]:
        y = self._outputs(row, previous)
        state = list(previous)
        for j in self.locked:
            state[j] = y[j]  # what fuzzylite carries to the next call: after default and range
        if self.engine.nan_policy == "default" and any(v != v for v in row):
            y = self._nan_inputs(row, y)
        return y, state

    def many(self, rows: list[list[float]], checked: bool = False) -> list[list[float]]:
        """Each row's outputs, as `self(row, previous)[0]` row after row gives them, for a plan
        where no output locks its previous value (so no row's result depends on another's): a
        few rows of an agent's vector step in one call. `checked`: the caller knows no value
        is NaN."""
        assert not self.locked, "rows of a lock-previous system depend on the row before"
        nan_default = not checked and self.engine.nan_policy == "default"
        if nan_default and any(v != v for row in rows for v in row):
            return [self(row, self._unset)[0] for row in rows]
        return [self._outputs(row, self._unset) for row in rows]

    def _direct(self, weights: list[float]):  # type: ignore[no-untyped-def]
        """Where every rule reads one term with a weight in [0, 1] and every output is a
        `constants` one: per output, its groups as (membership, weight or None) pairs, so a
        row whose memberships are finite goes from them to the outputs with no degree list
        (its degrees are finite then, and nan_to_num keeps them). None elsewhere."""
        if self.simple is None or self.extra:
            return None
        ks = self.simple[0]
        scaled = dict(self.simple[1])
        if not all(0.0 <= w <= 1.0 for w in scaled.values()):
            return None
        direct = []
        for out, plan in zip(self.system.outputs, self.outputs, strict=True):
            fixed = getattr(plan, "fixed", None)
            if fixed is None:
                return None
            groups, weighted_sum = fixed
            pairs = [([(ks[r], scaled.get(r)) for r in rows], c) for rows, c in groups]
            direct.append((out, pairs, weighted_sum))
        return direct

    def _outputs(self, row: list[float], previous: list[float]) -> list[float]:
        """The outputs after default and range, before a NaN input's default."""
        if self.clamps:
            x = [
                lo if v < lo else (hi if v > hi else v)
                for v, lo, hi in zip(row, self.lows, self.highs, strict=True)
            ]
        else:
            x = row
        m = [f(x[i]) for i, f in self.terms]
        direct = self.direct
        if direct is not None:
            total = sum(m)
            if total - total == 0.0:
                return _direct_outputs(direct, m, previous)
        return self._degrees_outputs(x, m, previous)

    def _degrees_outputs(
        self, x: list[float], m: list[float], previous: list[float]
    ) -> list[float]:
        simple = self.simple
        if simple is not None:
            degrees = [m[k] for k in simple[0]]
            for r, w in simple[1]:
                degrees[r] = w * degrees[r]
        else:
            degrees = [rule(m) for rule in self.rules]
        for r, hedges in self.extra:
            d = degrees[r]
            for h in hedges:
                d = scalar.apply_hedges(h, d)
            degrees.append(d)
        # nan_to_num changes only NaN and infinities, the values for which d - d is not 0;
        # a finite sum says there are none (an overflowing one just takes the long way).
        total = sum(degrees)
        if total - total == 0.0:
            activated = degrees
        else:
            activated = [d if d - d == 0.0 else nan_to_num(d) for d in degrees]
        y = []
        for out, plan, before in zip(self.system.outputs, self.outputs, previous, strict=True):
            raw = NAN if plan is None else plan(activated, x)
            y.append(finalise(out, raw, before))
        return y

    def _nan_inputs(self, row: list[float], y: list[float]) -> list[float]:
        affected = []
        for j, out in enumerate(self.system.outputs):
            if any(row[i] != row[i] for i in self.reads[j]):
                y[j] = out.default
                affected.append(out.name)
        if affected:
            warnings.warn(
                f"1 input row(s) hold NaN: {', '.join(sorted(affected))} set to the declared "
                "default there",
                RuntimeWarning,
                stacklevel=8,  # the caller of module(x), past torch's Module.__call__
            )
        return y


def _direct_outputs(direct, m: list[float], previous: list[float]) -> list[float]:  # type: ignore[no-untyped-def]
    """`constants` of each output, read from the memberships (see `RowExact._direct`)."""
    y = []
    for (out, pairs, weighted_sum), before in zip(direct, previous, strict=True):
        total = weights = 0.0
        for members, c in pairs:
            k, scale = members[0]
            w = m[k] if scale is None else scale * m[k]
            for k, scale in members[1:]:
                a = m[k] if scale is None else scale * m[k]
                if not w >= a:
                    w = a
            total = total + w * c
            weights = weights + w
        value = total / weights if weights else scalar.div(total, weights)
        y.append(finalise(out, value * weights if weighted_sum else value, before))
    return y


def finalise(out: ir.OutputVariable, raw: float, previous: float) -> float:
    """`inference.finalise` for one row: lock-previous, default, lock-range."""
    value = raw
    if out.lock_previous and value != value:
        value = previous
    if value != value and not math.isnan(out.default):
        value = out.default
    if out.lock_range:
        value = clamp(value, out.minimum, out.maximum)
    return value


def _consequent(kind: str, ts_type: str, params: list[float], height: float, n: int):  # type: ignore[no-untyped-def]
    """z(w, x) of a weighted defuzzifier's term, as `stacked._weighted_value` computes it."""
    if ts_type == "tsukamoto":
        if scalar.tsukamoto(kind, 0.5, params, height) is None:
            raise Unsupported(kind)
        return lambda w, x: scalar.tsukamoto(kind, w, params, height)
    if kind == "constant":
        value = params[0]

        def constant(w: float, x: list[float]) -> float:
            return 1.0 * value

        constant.constant = 1.0 * value  # type: ignore[attr-defined]
        return constant
    if kind == "linear":
        if len(params) != n + 1:
            raise Unsupported("linear terms with a coefficient count other than inputs + 1")
        coefficients, constant = params[:-1], params[-1]
        if n == 0:
            return lambda w, x: constant

        def linear(w: float, x: list[float]) -> float:
            y = x[0] * coefficients[0]
            for i in range(1, n):
                y = y + x[i] * coefficients[i]
            return y + constant

        return linear
    f = scalar.membership_function(kind, params, height)
    if f is None:
        raise Unsupported(kind)
    return lambda w, x: f(w)


def _integral(plan: PreparedIntegral):  # type: ignore[no-untyped-def]
    """The centroid over disjoint supports from the plan's prefix sums (bisect on floats);
    any other integral through the prepared tensors, on a one-row matrix."""
    import torch

    support = plan.plan
    if plan.d.kind == "centroid" and support is not None and support.disjoint():
        first = plan.first.tolist()
        steps = [(g.tolist(), r.tolist()) for g, r in plan.steps]
        windows = []
        for k, minimum, data in support._prefix_sums():
            if minimum:
                sorted_mu, below_mu, below_xmu, above_x, width, _ = data
                windows.append(
                    (
                        k,
                        True,
                        (
                            sorted_mu.tolist(),
                            below_mu.tolist(),
                            below_xmu.tolist(),
                            above_x.tolist(),
                            float(width),
                        ),
                    )  # fmt: skip
                )
            else:
                windows.append((k, False, tuple(float(v) for v in data)))

        def centroid(activated: list[float], x: list[float]) -> float:
            degrees = [activated[r] for r in first]
            for groups, rows in steps:
                for g, r in zip(groups, rows, strict=True):
                    degrees[g] = maximum(degrees[g], activated[r])
            numerator = denominator = 0.0
            for k, minimum, data in windows:
                d = degrees[k]
                d = 0.0 if d < 0.0 else d  # clamp_min(0); degrees are never NaN here
                if not minimum:
                    sum_xmu, sum_mu = data
                    numerator += d * sum_xmu
                    denominator += d * sum_mu
                    continue
                sorted_mu, below_mu, below_xmu, above_x, width = data
                i = bisect_left(sorted_mu, d)
                denominator += below_mu[i] + d * (width - i)
                numerator += below_xmu[i] + d * above_x[i]
            return scalar.div(numerator, denominator)

        return centroid
    dtype = plan.x.dtype

    def through_tensors(activated: list[float], x: list[float]) -> float:
        column = torch.tensor(activated, dtype=dtype).reshape(-1, 1)
        return float(plan(column)[0])

    return through_tensors


def build_exact(
    stacked: StackedExact, values: FloatValues, weights: list[float], prepared: object
) -> RowExact | None:
    try:
        return RowExact(stacked, values, weights, prepared)
    except Unsupported:
        return None


# ------------------------------------------------------------------------------ smooth mode


def _safe_log(mu: float) -> float:
    return (
        math.log(mu) if mu > 0.0 and mu != math.inf else (math.inf if mu == math.inf else _LOG_ZERO)
    )


def _log1m(log_mu: float) -> float:
    try:
        one_minus = -math.expm1(log_mu)
    except OverflowError:
        one_minus = -math.inf
    return _safe_log(one_minus)


def _log_hedges(hedges: tuple[str, ...], log_mu: float) -> float:
    for hedge in reversed(hedges):
        if hedge == "very":
            log_mu = 2.0 * log_mu
        elif hedge == "somewhat":
            log_mu = 0.5 * log_mu
        elif hedge == "not":
            log_mu = _log1m(log_mu)
        elif hedge == "any":
            log_mu = 0.0
        else:
            log_mu = _safe_log(scalar.HEDGES[hedge](scalar.exp(log_mu)))
    return log_mu


def _softplus(z: float) -> float:
    return z if z > 20.0 else math.log1p(scalar.exp(z))  # torch's threshold of 20


def _log_membership(kind: str, params: list[float], height: float) -> Callable[[float], float]:
    """`smooth._log_membership` on floats."""
    log_h = _safe_log(height)
    if kind == "gaussian":
        mean, sigma = params
        divisor = 2.0 * (sigma * sigma)

        def gaussian(x: float) -> float:
            d = x - mean
            return log_h - scalar.div(d * d, divisor)

        return gaussian
    if kind == "bell":
        center, width, slope = params
        return lambda x: (
            log_h - scalar.log1p(scalar.power(abs(scalar.div(x - center, width)), 2.0 * slope))
        )
    if kind == "sigmoid":
        inflection, slope = params
        return lambda x: log_h - _softplus(-slope * (x - inflection))
    f = scalar.membership_function(kind, params, height)
    if f is None:
        raise Unsupported(kind)
    return lambda x: _safe_log(f(x))


class RowSmooth:
    """`SmoothInference` for one row (see the module docstring)."""

    def __init__(self, engine, module) -> None:  # type: ignore[no-untyped-def]
        import torch

        system = self.system = engine.system
        self.n_inputs = len(system.inputs)
        if engine.formulas:
            raise Unsupported("function terms")
        self.clamp = engine.clamp
        self.lower = engine.lower.to(module.dtype).tolist()
        self.upper = engine.upper.to(module.dtype).tolist()
        values, _ = module.float_values()
        self.base: list[tuple[int, Callable[[float], float] | None]] = [(0, None)] * engine.n_base
        linear_inputs: list[tuple[int, list[float]]] = []
        for group in engine.groups:
            for key, column, i in zip(group.keys, group.columns, group.inputs, strict=True):
                params, height = values[key]
                if group.kind == "linear":
                    if len(params) != self.n_inputs + 1:
                        raise Unsupported("linear terms with a coefficient count other than n + 1")
                    linear_inputs.append((column, list(params)))
                    self.base[column] = (i, None)
                    continue
                self.base[column] = (i, _log_membership(group.kind, list(params), height))
        self.linear_inputs = linear_inputs
        self.literals = []  # extra literal columns: (kind, column or value, hedges)
        for literal in engine.extras:
            if literal.term < 0:
                value = 0.0
                if literal.hedges[:-1]:
                    value = _safe_log(scalar.apply_hedges(literal.hedges[:-1], scalar.exp(value)))
                self.literals.append((None, value, ()))
            else:
                column = engine.base_columns[(literal.input, literal.term)]
                self.literals.append((column, 0.0, literal.hedges))
        incidence = engine.incidence.tolist()
        self.fast = []
        for j, (r, _) in enumerate(engine.fast):
            row = [(c, incidence[c][j]) for c in range(len(incidence)) if incidence[c][j] != 0.0]
            self.fast.append((r, row))
        self.slow = [(r, self._compile_slow(node, engine)) for r, node in engine.slow]
        self.n_rules = engine.n_rules
        log_weights = module.rules.log_weights()
        self.log_weights = None if log_weights is None else log_weights.tolist()
        self.outputs = []
        dummy = torch.zeros((1, self.n_inputs), dtype=module.dtype)
        with torch.no_grad():
            for j, out in enumerate(system.outputs):
                self.outputs.append(self._output(engine, module, j, out, dummy))

    def _compile_slow(self, node: ir.Expression, engine) -> Callable[[list[float]], float]:  # type: ignore[no-untyped-def]
        if isinstance(node, ir.Proposition):
            i = next(k for k, v in enumerate(self.system.inputs) if v.name == node.variable)
            literal = engine._literal(node, {node.variable: i})
            hedges = node.hedges
            if literal.term < 0:
                value = _safe_log(scalar.apply_hedges(hedges, 0.0))
                return lambda base: value
            column = engine.base_columns[(i, literal.term)]
            return lambda base: _log_hedges(hedges, base[column])
        if isinstance(node, ir.Not):
            inner = self._compile_slow(node.operand, engine)
            return lambda base: _log1m(inner(base))
        left = self._compile_slow(node.left, engine)
        right = self._compile_slow(node.right, engine)
        if isinstance(node, ir.And):
            return lambda base: left(base) + right(base)
        return lambda base: _log1m(_log1m(left(base)) + _log1m(right(base)))

    def _output(self, engine, module, j, out, dummy):  # type: ignore[no-untyped-def]
        rules = engine.outputs_rules[j]
        if not rules or not out.enabled:
            return None
        picks = [r for r, _ in rules]
        hedges = [p.hedges for _, p in rules]
        term_list = engine.term_lists[j]
        d = out.defuzzifier
        integral = d is None or d.kind in ir.INTEGRAL_DEFUZZIFIERS
        terms = module._terms
        plan: dict[str, object] = {"picks": picks, "hedges": hedges, "integral": integral}
        if integral:
            centroids, log_areas = engine._centroids(out, term_list, terms, dummy)
            plan["centroids"] = centroids.tolist()
            plan["log_areas"] = log_areas.tolist()
            return plan
        ts_type = d.ts_type
        kinds = {t.kind for t in term_list}
        if ts_type is None or ts_type == "automatic":
            ts_type = "tsukamoto" if kinds <= _MONOTONIC else "takagi_sugeno"
        plan["weighted_sum"] = d.kind == "weighted_sum"
        if kinds <= {"linear", "constant"} and ts_type == "takagi_sugeno":
            if kinds == {"constant"}:
                plan["constants"] = engine._constant_vector(out, term_list, terms).tolist()
            else:
                inputs = dummy
                plan["coefficients"] = engine._consequent_matrix(
                    out, term_list, terms, inputs
                ).tolist()
            return plan
        values, _ = module.float_values()
        functions = []
        for term in term_list:
            params, height = values[(out.name, term.name)]
            if ts_type == "tsukamoto":
                if scalar.tsukamoto(term.kind, 0.5, params, height) is None:
                    raise Unsupported(term.kind)
                functions.append(
                    lambda w, p=list(params), h=height, k=term.kind: scalar.tsukamoto(k, w, p, h)
                )
            else:
                f = scalar.membership_function(term.kind, params, height)
                if f is None:
                    raise Unsupported(term.kind)
                functions.append(lambda w, f=f: f(w))
        plan["functions"] = functions
        return plan

    def __call__(self, row: list[float], previous: list[float]) -> tuple[list[float], list[float]]:
        if self.clamp:
            x = [
                maximum(scalar.minimum(v, hi), lo)
                for v, lo, hi in zip(row, self.lower, self.upper, strict=True)
            ]
        else:
            x = list(row)
        base = [f(x[i]) if f is not None else 0.0 for i, f in self.base]
        for column, params in self.linear_inputs:
            y = x[0] * params[0] if self.n_inputs else params[-1]
            for i in range(1, self.n_inputs):
                y = y + x[i] * params[i]
            base[column] = _safe_log(y + params[-1] if self.n_inputs else y)
        literals = base + [
            value if column is None else _log_hedges(hedges, base[column])
            for column, value, hedges in self.literals
        ]
        firing = [_LOG_ZERO] * self.n_rules
        for r, row_ in self.fast:
            total = 0.0
            for c, count in row_:
                total += count * literals[c]
            firing[r] = total
        for r, f in self.slow:
            firing[r] = f(base)
        if self.log_weights is not None:
            firing = [f + w for f, w in zip(firing, self.log_weights, strict=True)]
        y = []
        for out, plan in zip(self.system.outputs, self.outputs, strict=True):
            y.append(self._value(out, plan, firing, x))
        if any(v != v for v in x):
            y = [o.default for o in self.system.outputs]
            warnings.warn(
                "1 input row(s) hold NaN: outputs set to the declared default there",
                RuntimeWarning,
                stacklevel=6,  # the caller of module(x), past torch's Module.__call__
            )
        return y, previous

    def _value(self, out: ir.OutputVariable, plan, firing: list[float], x: list[float]) -> float:  # type: ignore[no-untyped-def]
        if plan is None:
            return out.default
        logits = [firing[r] for r in plan["picks"]]
        for k, hedges in enumerate(plan["hedges"]):
            if hedges:
                logits[k] = _log_hedges(hedges, logits[k])
        if plan["integral"]:
            logits = [v + a for v, a in zip(logits, plan["log_areas"], strict=True)]
        top = max(logits) if all(v == v for v in logits) else math.nan
        none_fired = top <= _FIRED
        weights = [scalar.exp(v - top) for v in logits]
        total = sum_weights = 0.0
        if plan["integral"]:
            for w, c in zip(weights, plan["centroids"], strict=True):
                total += w * c
            for w in weights:
                sum_weights += w
            y = scalar.div(total, sum_weights)
        else:
            if "constants" in plan:
                for w, c in zip(weights, plan["constants"], strict=True):
                    total += w * c
            elif "coefficients" in plan:
                rows = plan["coefficients"]
                augmented = [*x, 1.0]
                for i, xi in enumerate(augmented):
                    a = 0.0
                    for w, coefficients in zip(weights, rows, strict=True):
                        a += w * coefficients[i]
                    total += a * xi
            else:
                for v, w, f in zip(logits, weights, plan["functions"], strict=True):
                    total += w * f(scalar.exp(v))
            if plan["weighted_sum"]:
                y = total * scalar.exp(top)
            else:
                for w in weights:
                    sum_weights += w
                y = scalar.div(total, sum_weights)
        if none_fired or y != y:
            y = out.default
        if out.lock_range:
            y = clamp(y, out.minimum, out.maximum)
        return y


def build_smooth(engine, module) -> RowSmooth | None:  # type: ignore[no-untyped-def]
    try:
        return RowSmooth(engine, module)
    except Unsupported:
        return None


_LOG_ZERO = -1e30
_FIRED = _LOG_ZERO / 1e3
_MONOTONIC = frozenset({"arc", "concave", "ramp", "sigmoid", "s_shape", "z_shape"})

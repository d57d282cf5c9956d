"""The compiler: an IR `FuzzySystem` becomes a `torch.nn.Module`.

    module = compile_system(system, mode="exact")      # fuzzylite's semantics, float32/64
    y = module(x)                                      # (N, n_inputs) -> (N, n_outputs)
    y, trace = module(x, trace=True)

Parameters are stored unconstrained and mapped so that every set stays valid while training:

- ordered knots (triangle, trapezoid, rectangle, s/z/pi shapes, semi-ellipse, discrete x's) are
  the leftmost knot plus cumulative softplus offsets, or, within finite bounds, a stick-breaking
  softmax of the gaps between the lower bound, the knots and the upper bound;
- widths and standard deviations (gaussian, two-sided gaussian, bell width, cosine, spike) pass
  through softplus;
- other locations (centres, inflections, ramp/arc/concave ends, constants) pass through a sigmoid
  scaled to the bounds;
- discrete y's through a sigmoid into [0, 1]; slopes and linear coefficients are free.

Bounds are `Learn.bounds` where declared, otherwise the variable's universe, widened to take in
the initial values. Knots that start equal (a shoulder `triangle(0, 0, 4)`) or on a bound start a
small gap apart (1e-3 of the span) so the offset has a gradient. Fixed terms and weights are
buffers holding their exact values, so a system with nothing to learn computes exactly what its
IR says. Names read `inputs.<variable>.<term>.<param>`, `outputs.<variable>.<term>.<param>` and
`rules.<block>.<index>.weight`; a name that is not a valid attribute gets a trailing `_`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from fuzzc import ir, serialize
from fuzzc.allocation import no_gc
from fuzzc.errors import FuzzcError
from fuzzc.inference import ExactInference, Trace
from fuzzc.membership import MONOTONIC
from fuzzc.terms import TERM_KINDS, parameter_names

MODES = ("exact", "smooth")
LAYOUTS = ("named", "packed")
ARTIFACT_FORMAT = "fuzzc-module"
ARTIFACT_VERSION = 1

# Parameter roles (how the unconstrained value maps to the constrained one).
FREE, POSITIVE, LOCATION, UNIT = "free", "positive", "location", "unit"

_ROLES: dict[str, tuple[str, ...]] = {
    "triangle": (LOCATION,) * 3,
    "trapezoid": (LOCATION,) * 4,
    "rectangle": (LOCATION,) * 2,
    "gaussian": (LOCATION, POSITIVE),
    "gaussian_product": (LOCATION, POSITIVE, LOCATION, POSITIVE),
    "bell": (LOCATION, POSITIVE, POSITIVE),  # a slope <= 0 turns the bell inside out
    "sigmoid": (LOCATION, FREE),
    "sigmoid_difference": (LOCATION, FREE, FREE, LOCATION),
    "sigmoid_product": (LOCATION, FREE, FREE, LOCATION),
    "s_shape": (LOCATION, LOCATION),
    "z_shape": (LOCATION, LOCATION),
    "pi_shape": (LOCATION,) * 4,
    "ramp": (LOCATION, LOCATION),
    "cosine": (LOCATION, POSITIVE),
    "concave": (LOCATION, LOCATION),
    "spike": (LOCATION, POSITIVE),
    "binary": (LOCATION, "fixed"),  # the direction only says which side: it never learns
    "arc": (LOCATION, LOCATION),
    "semi_ellipse": (LOCATION, LOCATION),
    "constant": (LOCATION,),
}
# Kinds whose location parameters are knots that must stay in order.
_ORDERED = frozenset(
    {"triangle", "trapezoid", "rectangle", "s_shape", "z_shape", "pi_shape", "semi_ellipse"}
)
_GAP = 1e-3  # smallest starting gap between knots, as a fraction of the span
_SLACK = 0.01  # how far the universe is widened when it bounds the learning of a term
_EDGE = 1e-3  # how far inside its bounds a sigmoid-mapped value starts, as a fraction


def _inside(p: float) -> float:
    """A fraction of the bounds for the sigmoid: kept exactly when strictly inside (so learned
    values survive export and recompiling), moved _EDGE inside when on or beyond a bound."""
    return p if 0.0 < p < 1.0 else min(max(p, _EDGE), 1 - _EDGE)


def _softplus_inverse(y: float) -> float:
    return y + math.log(-math.expm1(-y))


def _logit(p: float) -> float:
    return math.log(p) - math.log1p(-p)


def safe_key(name: str) -> str:
    """A name usable as an nn.Module attribute: '.' becomes '_', clashes get a trailing '_'."""
    key = name.replace(".", "_") or "_"
    while hasattr(nn.Module, key) or key in ("T_destination", "dump_patches"):
        key += "_"
    return key


class _Namespace(nn.Module):
    """A plain container so that parameter names read like the system's structure."""

    def forward(self, *args: Any) -> None:  # pragma: no cover - never called
        raise RuntimeError("a namespace is not callable")


# ------------------------------------------------------------------------ term parameters


@dataclass(frozen=True)
class TermSpec:
    """How one term's parameters are stored and mapped (decided once, at compile time)."""

    group: str  # "inputs" | "outputs"
    variable: str
    term: str
    kind: str
    names: tuple[str, ...]
    roles: tuple[str, ...]  # per parameter; "fixed" for buffers inside a learnable term
    chain: tuple[int, ...]  # indices of ordered knots (cumulative offsets), may be empty
    lower: float
    upper: float
    learnable: bool


def _term_spec(
    system: ir.FuzzySystem,
    group: str,
    variable: ir.InputVariable | ir.OutputVariable,
    term: ir.Term,
) -> TermSpec:
    learn = system.term_learn(variable, term)
    inputs = tuple(v.name for v in system.inputs)
    names = parameter_names(term.kind, len(term.params), inputs)
    if term.kind == "discrete":
        # x's are ordered knots; y's stay free (a sigmoid could never start at exactly 0 or 1).
        roles = tuple(LOCATION if i % 2 == 0 else FREE for i in range(len(term.params)))
    elif term.kind == "linear":
        roles = (FREE,) * len(term.params)
    elif term.kind == "function":
        roles = ()
    else:
        roles = _ROLES[term.kind]
    values = term.params
    bounds = learn.bounds or (variable.minimum, variable.maximum)
    locations = [v for v, r in zip(values, roles, strict=True) if r == LOCATION]
    lower = min([bounds[0], *locations])
    upper = max([bounds[1], *locations])
    if learn.bounds is None and math.isfinite(upper - lower):
        # The universe is a natural limit, not a hard one: a little slack keeps sets that sit on
        # its edges (a gaussian centred on the minimum) exactly where they are at the start.
        lower, upper = lower - _SLACK * (upper - lower), upper + _SLACK * (upper - lower)
    chain: tuple[int, ...] = ()
    if learn.enabled and (term.kind in _ORDERED or term.kind == "discrete"):
        knots = tuple(i for i, r in enumerate(roles) if r == LOCATION)
        if all(values[a] <= values[b] for a, b in zip(knots, knots[1:], strict=False)):
            chain = knots
    final_roles = []
    for v, r in zip(values, roles, strict=True):
        # A value the mapping cannot represent (a negative width, y above 1) stays free.
        if (r == POSITIVE and not v > 0) or (r == UNIT and not 0 <= v <= 1) or not math.isfinite(v):
            r = FREE if r != "fixed" else r
        final_roles.append(r)
    return TermSpec(
        group,
        variable.name,
        term.name,
        term.kind,
        names,
        tuple(final_roles),
        chain,
        lower,
        upper,
        learn.enabled and bool(values),
    )


def _bounded(spec: TermSpec) -> bool:
    return math.isfinite(spec.lower) and math.isfinite(spec.upper) and spec.upper > spec.lower


def _unconstrained(spec: TermSpec, values: Sequence[float]) -> list[float]:
    """The stored values for a term's parameters (the inverse of `TermParameters.constrained`)."""
    if not spec.learnable:
        return list(values)
    raw = list(values)
    span = spec.upper - spec.lower if _bounded(spec) else 0.0
    if spec.chain:
        knots = [values[i] for i in spec.chain]
        if _bounded(spec):
            gaps = [knots[0] - spec.lower]
            gaps += [b - a for a, b in zip(knots, knots[1:], strict=False)]
            gaps.append(spec.upper - knots[-1])
            # Only gaps that are not there (equal knots) open up: any positive gap is kept
            # exactly, so compiling a learned, exported file reproduces its values.
            gaps = [g if g > 0 else _GAP * span for g in gaps]
            for i, g in zip(spec.chain, gaps, strict=False):
                raw[i] = math.log(g) - math.log(gaps[-1])
        else:
            scale = max(knots[-1] - knots[0], 1.0)
            raw[spec.chain[0]] = knots[0]
            for i, a, b in zip(spec.chain[1:], knots, knots[1:], strict=False):
                raw[i] = _softplus_inverse(b - a if b > a else _GAP * scale)
    for i, (v, role) in enumerate(zip(values, spec.roles, strict=True)):
        if i in spec.chain:
            continue
        if role == POSITIVE:
            raw[i] = _softplus_inverse(v)
        elif role == LOCATION and _bounded(spec):
            p = (v - spec.lower) / span
            raw[i] = _logit(_inside(p))
        elif role == UNIT:
            raw[i] = _logit(_inside(v))
    return raw


class PackedParameters(nn.Module):
    """The stored values of several learnable terms that map alike, one row per term.

    The `packed` layout trades per-parameter names for speed: one autograd leaf per group of
    terms instead of one per scalar (see docs/compiler.md). `terms` lists (variable, term).
    """

    def __init__(self, rows: list[list[float]], terms: list[tuple[str, str]], dtype: torch.dtype):
        super().__init__()
        self.terms = terms
        self.weight = nn.Parameter(torch.tensor(rows, dtype=dtype))


class TermParameters(nn.Module):
    """One term's stored parameters: `nn.Parameter`s when it learns, buffers when fixed."""

    def __init__(
        self,
        spec: TermSpec,
        values: Sequence[float],
        height: float,
        dtype: torch.dtype,
        packed: tuple[PackedParameters, int] | None = None,
    ):
        super().__init__()
        self.spec = spec
        self.keys_ = [safe_key(n) for n in spec.names]
        # With the packed layout the stored values are row `packed[1]` of one shared parameter
        # (kept in a list so that nn.Module does not register it a second time here).
        self._packed = [packed] if packed is not None else []
        raw = _unconstrained(spec, values)
        for key, value, role in zip(self.keys_, raw, spec.roles, strict=True):
            if packed is not None:
                break
            tensor = torch.tensor(value, dtype=dtype)
            if spec.learnable and role != "fixed":
                self.register_parameter(key, nn.Parameter(tensor))
            else:
                self.register_buffer(key, tensor)
        self._values: tuple[Any, list[Tensor]] | None = None
        self.register_buffer("height", torch.tensor(height, dtype=dtype), persistent=False)
        self.register_buffer("lower", torch.tensor(spec.lower, dtype=dtype), persistent=False)
        self.register_buffer("upper", torch.tensor(spec.upper, dtype=dtype), persistent=False)

    def parameters_in_order(self) -> list[Tensor]:
        """The stored tensors (parameters and buffers) in kind order."""
        if self._packed:
            return list(self.raw().unbind())
        # Straight from the module's dicts: nn.Module.__getattr__ is slow for hundreds of terms.
        params, buffers = self._parameters, self._buffers
        return [params[k] if k in params else buffers[k] for k in self.keys_]  # type: ignore[misc]

    def raw(self) -> Tensor:
        if self._packed:
            holder, row = self._packed[0]
            return holder.weight[row]
        if not self.keys_:
            return self.height.new_zeros(0)
        return torch.stack(self.parameters_in_order())

    def constrained(self) -> Tensor:
        """The parameter values the membership function sees, in kind order."""
        return map_parameters(self.spec, self.raw()[None], self.lower[None], self.upper[None])[0]

    def values(self) -> list[Tensor]:
        """`constrained()` as one 0-d tensor per parameter, as exact mode consumes them.

        A fixed term's values only change when its buffers change in place (load_state_dict)
        or move (.to()): cached on their version counters, device and dtype.
        """
        if self.spec.learnable:
            return list(self.constrained().unbind())
        stored = self.parameters_in_order()
        if not stored:
            return []
        key = (tuple(t._version for t in stored), stored[0].device, stored[0].dtype)
        if self._values is None or self._values[0] != key:
            self._values = (key, list(torch.stack(stored).unbind()))
        return self._values[1]


def map_parameters(spec: TermSpec, raw: Tensor, lower: Tensor, upper: Tensor) -> Tensor:
    """Stored (n, k) values of n terms that share `spec`'s mapping -> constrained (n, k) values.

    `lower`/`upper` are (n,) bounds. Vectorised so smooth mode maps all terms of a kind at once.
    """
    if not spec.learnable:
        return raw
    columns: list[Tensor | None] = [None] * len(spec.names)
    bounded = _bounded(spec)
    lo, span = lower[:, None], (upper - lower)[:, None]
    if spec.chain:
        knots = raw[:, list(spec.chain)]
        if bounded:
            logits = torch.cat([knots, knots.new_zeros(knots.shape[0], 1)], dim=1)
            fractions = torch.cumsum(torch.softmax(logits, dim=1), dim=1)[:, :-1]
            positions = lo + span * fractions
        else:
            offsets = torch.cumsum(F.softplus(knots[:, 1:]), dim=1)
            positions = torch.cat([knots[:, :1], knots[:, :1] + offsets], dim=1)
        for j, i in enumerate(spec.chain):
            columns[i] = positions[:, j]
    for i, role in enumerate(spec.roles):
        if columns[i] is not None:
            continue
        r = raw[:, i]
        if role == POSITIVE:
            columns[i] = F.softplus(r)
        elif role == LOCATION and bounded:
            columns[i] = lower + (upper - lower) * torch.sigmoid(r)
        elif role == UNIT:
            columns[i] = torch.sigmoid(r)
        else:
            columns[i] = r
    return torch.stack(columns, dim=1)  # type: ignore[arg-type]


class RuleWeights(nn.Module):
    """Rule weights, one submodule per rule so names read `rules.<block>.<index>.weight`."""

    def __init__(self, system: ir.FuzzySystem, dtype: torch.dtype) -> None:
        super().__init__()
        self.paths: list[tuple[str, str]] = []
        learn, lower, upper = [], [], []
        for b, block in enumerate(system.rule_blocks):
            block_key = safe_key(block.name or str(b))
            if block_key not in self._modules:
                self.add_module(block_key, _Namespace())
            holder = self._modules[block_key]
            assert holder is not None
            for r, rule in enumerate(block.rules):
                setting = system.weight_learn(rule)
                # Undeclared: [0, 1] with slack above, so a weight of 1 starts exactly at 1.
                lo, hi = setting.bounds or (0.0, 1.0 + _SLACK)
                lo, hi = min(lo, rule.weight), max(hi, rule.weight)
                cell = _Namespace()
                if setting.enabled and hi > lo:
                    p = (rule.weight - lo) / (hi - lo)
                    value = _logit(_inside(p))
                    cell.register_parameter(
                        "weight", nn.Parameter(torch.tensor(value, dtype=dtype))
                    )
                else:
                    cell.register_buffer("weight", torch.tensor(rule.weight, dtype=dtype))
                holder.add_module(str(r), cell)
                self.paths.append((block_key, str(r)))
                learn.append(setting.enabled and hi > lo)
                lower.append(lo)
                upper.append(hi)
        self.register_buffer("learn", torch.tensor(learn, dtype=torch.bool), persistent=False)
        self.any_learn = any(learn)
        self._cache: tuple[Any, Tensor | None] | None = None
        self.register_buffer("lower", torch.tensor(lower, dtype=dtype), persistent=False)
        self.register_buffer("upper", torch.tensor(upper, dtype=dtype), persistent=False)

    def _stored(self) -> list[Tensor]:
        # The modules' own dicts, not attribute access: this runs on every forward pass.
        cells = [self._modules[b]._modules[r] for b, r in self.paths]  # type: ignore[union-attr]
        return [
            c._parameters["weight"] if "weight" in c._parameters else c._buffers["weight"]  # type: ignore[union-attr,misc]
            for c in cells
        ]

    def forward(self) -> Tensor:
        if not self.paths:
            return self.lower
        raw = torch.stack(self._stored())
        if not self.any_learn:
            return raw
        mapped = self.lower + (self.upper - self.lower) * torch.sigmoid(raw)
        return torch.where(self.learn, mapped, raw)

    def log_weights(self) -> Tensor | None:
        """log of the weights (smooth mode adds them to log firing strengths); None when every
        weight is fixed at 1, so that nothing needs adding.

        When no weight learns the result is cached until a weight changes in place (e.g. by
        load_state_dict), which tensor version counters tell.
        """
        if self.any_learn or not self.paths:
            weights = self()
            return torch.where(weights > 0, torch.log(weights.clamp_min(1e-300)), -1e30)
        stored = self._stored()
        key = (tuple(w._version for w in stored), stored[0].device, stored[0].dtype)
        if self._cache is None or self._cache[0] != key:
            weights = torch.stack(stored)
            logs = torch.where(weights > 0, torch.log(weights.clamp_min(1e-300)), -1e30)
            self._cache = (key, None if bool((weights == 1).all()) else logs)
        return self._cache[1]


# -------------------------------------------------------------------------------- the module


class FuzzyModule(nn.Module):
    """A compiled fuzzy system: `forward(x[N, n_inputs]) -> y[N, n_outputs]`.

    `input_names`, `output_names` and `system` (the IR it came from) describe it; `to_ir()` gives
    the IR with the current parameter values; `term_parameters()` the constrained values as
    differentiable tensors (for regularisers). Outputs with lock-previous keep the last value of
    each call in the `previous_outputs` buffer (fuzzylite's state across `process()` calls);
    `reset()` forgets it.
    """

    def __init__(
        self,
        system: ir.FuzzySystem,
        mode: str = "exact",
        dtype: torch.dtype = torch.float32,
        clamp: bool | None = None,
        nan_policy: str = "default",
        layout: str = "named",
    ) -> None:
        super().__init__()
        if mode not in MODES:
            raise FuzzcError(f"unknown mode {mode!r}", hint="use exact or smooth")
        if layout not in LAYOUTS:
            raise FuzzcError(f"unknown parameter layout {layout!r}", hint="use named or packed")
        self.system = system
        self.mode = mode
        self.dtype = dtype
        self.clamp = clamp
        self.layout = layout
        self.input_names = tuple(v.name for v in system.inputs)
        self.output_names = tuple(v.name for v in system.outputs)
        self.inputs = _Namespace()
        self.outputs = _Namespace()
        # By (variable, term name); with repeated names the last term wins, as in fuzzylite.
        self._terms: dict[tuple[str, str], TermParameters] = {}
        self._positions: dict[tuple[str, int], TermParameters] = {}
        packs = self._packs(system, dtype) if layout == "packed" else {}
        for group, variables in (("inputs", system.inputs), ("outputs", system.outputs)):
            container = getattr(self, group)
            for variable in variables:
                holder = _Namespace()
                container.add_module(safe_key(variable.name), holder)
                for index, term in enumerate(variable.terms):
                    spec = _term_spec(system, group, variable, term)
                    packed = packs.get((variable.name, index))
                    module = TermParameters(spec, term.params, term.height, dtype, packed)
                    key = safe_key(term.name)
                    while key in holder._modules:  # a repeated name keeps its own parameters
                        key += "_"
                    holder.add_module(key, module)
                    self._terms[(variable.name, term.name)] = module
                    self._positions[(variable.name, index)] = module
        self.rules = RuleWeights(system, dtype)
        self.register_buffer(
            "previous_outputs",
            torch.full((len(system.outputs),), math.nan, dtype=dtype),
            persistent=False,
        )
        if mode == "exact":
            self.engine: Any = ExactInference(system, clamp=clamp, nan_policy=nan_policy)
        else:
            from fuzzc.smooth import SmoothInference

            self.engine = SmoothInference(system, clamp=True if clamp is None else clamp)

    def _packs(
        self, system: ir.FuzzySystem, dtype: torch.dtype
    ) -> dict[tuple[str, int], tuple[PackedParameters, int]]:
        """Learnable terms grouped by how their parameters map, one parameter per group."""
        groups: dict[tuple, list[tuple[str, int, TermSpec, list[float]]]] = {}  # type: ignore[type-arg]
        for group, variables in (("inputs", system.inputs), ("outputs", system.outputs)):
            for variable in variables:
                for index, term in enumerate(variable.terms):
                    spec = _term_spec(system, group, variable, term)
                    if not spec.learnable or "fixed" in spec.roles:
                        continue
                    key = (
                        group,
                        spec.kind,
                        len(spec.names),
                        spec.roles,
                        spec.chain,
                        _bounded(spec),
                    )
                    raw = _unconstrained(spec, term.params)
                    groups.setdefault(key, []).append((variable.name, index, spec, raw))
        self.packed = _Namespace()
        packs: dict[tuple[str, int], tuple[PackedParameters, int]] = {}
        for number, (key, members) in enumerate(groups.items()):
            names = [(v, system.variable(v).terms[i].name) for v, i, _, _ in members]
            holder = PackedParameters([raw for _, _, _, raw in members], names, dtype)
            self.packed.add_module(f"{key[0]}_{key[1]}_{number}", holder)
            for row, (variable, index, _, _) in enumerate(members):
                packs[(variable, index)] = (holder, row)
        return packs

    # -- parameters ----------------------------------------------------------------------------
    def term_parameters(self) -> dict[tuple[str, str], Tensor]:
        """Constrained parameter values per (variable, term), differentiable."""
        return {key: module.constrained() for key, module in self._terms.items()}

    def rule_weights(self) -> Tensor:
        """Constrained rule weights in system order, differentiable."""
        return self.rules()

    def _term_values(self) -> dict[tuple[str, str], tuple[list[Tensor], Tensor]]:
        return {key: (module.values(), module.height) for key, module in self._terms.items()}

    def reset(self) -> None:
        """Forget the lock-previous state."""
        self.previous_outputs.fill_(math.nan)

    # -- evaluation ----------------------------------------------------------------------------
    def forward(self, x: Tensor, trace: bool = False) -> Tensor | tuple[Tensor, Trace]:
        if x.dim() != 2 or x.shape[1] != len(self.input_names):
            raise FuzzcError(
                f"expected inputs of shape (N, {len(self.input_names)}) for "
                f"{', '.join(self.input_names)}, got {tuple(x.shape)}"
            )
        x = x.to(self.previous_outputs.dtype)
        if self.mode == "exact":
            y, tr, state = self.engine(x, self._term_values(), self.rules(), self.previous_outputs)
            with torch.no_grad():
                self.previous_outputs.copy_(state.detach())
        else:
            y, tr = self.engine(x, self, trace)
        return (y, tr) if trace else y

    # -- back to the IR ------------------------------------------------------------------------
    def to_ir(self) -> ir.FuzzySystem:
        """The system with the current (learned) parameter values, same structure as compiled."""
        with torch.no_grad():
            values = {k: [float(v) for v in m.constrained()] for k, m in self._positions.items()}
            weights = [float(w) for w in self.rules()]

        def variable(v):  # type: ignore[no-untyped-def]
            terms = tuple(
                _with_params(t, values[(v.name, i)])
                if t.params and self._positions[(v.name, i)].spec.learnable
                else t
                for i, t in enumerate(v.terms)
            )
            return replace(v, terms=terms)

        index = 0
        blocks = []
        for block in self.system.rule_blocks:
            rules = []
            for rule in block.rules:
                w, learns = weights[index], bool(self.rules.learn[index])
                index += 1
                rules.append(replace(rule, weight=w) if learns and w != rule.weight else rule)
            blocks.append(replace(block, rules=tuple(rules)))
        return replace(
            self.system,
            inputs=tuple(variable(v) for v in self.system.inputs),
            outputs=tuple(variable(v) for v in self.system.outputs),
            rule_blocks=tuple(blocks),
        )

    def extra_repr(self) -> str:
        return f"system={self.system.name!r}, mode={self.mode!r}"


def _with_params(term: ir.Term, values: list[float]) -> ir.Term:
    # Keep the IR's own floats where nothing changed, so to_ir() of a fixed system is identical.
    if all(a == b for a, b in zip(term.params, values, strict=True)):
        return term
    return replace(term, params=tuple(values))


def with_sampling(system: ir.FuzzySystem, samples: int) -> ir.FuzzySystem:
    """The system with every integral defuzzifier sampling `samples` points, both ends included
    (MATLAB evalfis's NumSamplePoints, 101 by default there)."""
    if samples < 2:
        raise FuzzcError(f"--samples: need at least 2 points, got {samples}")
    outputs = []
    for out in system.outputs:
        d = out.defuzzifier
        if d is not None and d.kind in ir.INTEGRAL_DEFUZZIFIERS:
            out = replace(out, defuzzifier=replace(d, resolution=samples, sampling="linspace"))
        outputs.append(out)
    return replace(system, outputs=tuple(outputs))


def compile_system(
    system: ir.FuzzySystem,
    mode: str = "exact",
    dtype: torch.dtype = torch.float32,
    clamp: bool | None = None,
    *,
    nan_policy: str = "default",
    layout: str = "named",
) -> FuzzyModule:
    """Compile an IR system to a torch module.

    mode: "exact" (fuzzylite's semantics) or "smooth" (fast and differentiable, for learning).
    clamp: None follows each input's lock-range (exact) or clamps (smooth); True/False overrides.
    nan_policy: "default" (NaN inputs give the declared default and a warning) or "propagate"
    (fuzzylite's behaviour, used by conformance).
    layout: "named" (one tensor per term parameter, `inputs.<variable>.<term>.<param>`) or
    "packed" (one tensor per group of learnable terms that map alike, `packed.<group>`: much
    less autograd bookkeeping when training many terms; to_ir and term_parameters work alike).
    """
    for variable in (*system.inputs, *system.outputs):
        for term in variable.terms:
            if term.kind not in TERM_KINDS:
                raise FuzzcError(f"unknown term kind {term.kind!r}", term.span)
    for output in system.outputs:
        # A declared Tsukamoto defuzzifier inverts each consequent; say which term cannot be
        # inverted here rather than failing inside the first forward pass.
        d = output.defuzzifier
        if d is not None and d.ts_type == "tsukamoto":
            for term in output.terms:
                if term.kind not in MONOTONIC:
                    raise FuzzcError(
                        f"Tsukamoto defuzzification of {output.name!r} needs monotonic terms; "
                        f"{term.name!r} is a {term.kind}",
                        term.span,
                        hint="use ramp, sigmoid, s_shape, z_shape, concave ... or takagi_sugeno",
                    )
    with no_gc():
        return FuzzyModule(
            system, mode=mode, dtype=dtype, clamp=clamp, nan_policy=nan_policy, layout=layout
        )


# ------------------------------------------------------------------------------- artifacts


def save_artifact(module: FuzzyModule, path: str | Path) -> None:
    """Write IR (plain data) + state dict; loadable with torch.load(weights_only=True)."""
    import io

    from fuzzc.commands.common import write_atomic

    payload = {
        "format": ARTIFACT_FORMAT,
        "version": ARTIFACT_VERSION,
        "system": serialize.system_to_data(module.system),
        "mode": module.mode,
        "dtype": str(module.dtype).removeprefix("torch."),
        "clamp": module.clamp,
        "layout": module.layout,
        "state_dict": {k: v.detach().cpu() for k, v in module.state_dict().items()},
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    write_atomic(path, buffer.getvalue())


def load_artifact(path: str | Path, map_location: str | torch.device | None = "cpu") -> FuzzyModule:
    """Read a compiled artifact; refuse anything that would need pickled code."""
    import pickle

    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise FuzzcError(f"{path}: no such file") from None
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, AttributeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise FuzzcError(
            f"{path}: not a fuzzc artifact, or it holds pickled code that is never loaded "
            f"({first[:160]})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != ARTIFACT_FORMAT:
        raise FuzzcError(f"{path}: not a fuzzc artifact (no 'format: {ARTIFACT_FORMAT}')")
    if payload.get("version") != ARTIFACT_VERSION:
        raise FuzzcError(f"{path}: artifact version {payload.get('version')!r} is not supported")
    system = serialize.system_from_data(payload["system"])
    dtype = getattr(torch, str(payload.get("dtype", "float32")), torch.float32)
    module = compile_system(
        system,
        payload.get("mode", "exact"),
        dtype,
        payload.get("clamp"),
        layout=payload.get("layout", "named"),
    )
    try:
        module.load_state_dict(payload["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise FuzzcError(f"{path}: the state dict does not fit the system ({err})") from None
    return module


def count_parameters(module: FuzzyModule) -> tuple[int, int]:
    """(learnable, fixed) scalar parameter counts, for summaries."""
    learnable = sum(p.numel() for p in module.parameters())
    fixed = sum(b.numel() for name, b in module.named_buffers() if name in module.state_dict())
    return learnable, fixed

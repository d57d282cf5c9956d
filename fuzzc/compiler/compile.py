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

Bounds are `Learn.bounds` where declared, otherwise the variable's universe, widened by 1% and
to take in the initial values. Knots that start equal (a shoulder `triangle(0, 0, 4)`, a knot on a
declared lower bound) are tied: their gap is exactly zero and stays so while they move together
(only a last knot on a declared upper bound starts 1e-3 of the span inside it). Fixed terms and
weights are buffers holding their exact values; a learnable term or weight reads the file's own
value while its stored values are those compiled from the file (`parameters.exact_until_moved`).
So a system computes exactly what its IR says until learning moves it, and `to_ir()` of an
untrained one is the IR it was compiled from.

Per-term names read `inputs.<variable>.<term>.<param>`, `outputs.<variable>.<term>.<param>` and
`rules.<block>.<index>.weight` (a name that is not a valid attribute gets a trailing `_`): the
named layout stores one tensor under each; the packed layout (the default) stores a few tensors,
`inputs.<kind>_terms.weight` with one row per term (under the term itself,
`inputs.<variable>.<term>.packed.weight`, for a group of one), and `rules.<block>.learned` /
`rules.<block>.fixed`, and `named_stored()` maps the per-term names to views of them.
"""

from __future__ import annotations

import contextlib
import json
import math
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from fuzzc import ir
from fuzzc.allocation import no_gc
from fuzzc.compiler import serialize, versions
from fuzzc.compiler.inference import ExactInference, Trace
from fuzzc.compiler.membership import MONOTONIC
from fuzzc.compiler.onerow import build_exact, build_smooth
from fuzzc.compiler.parameters import (
    Namespace,
    PackedParameters,
    RuleWeights,
    TermParameters,
    TermSpec,
    is_bounded,
    safe_key,
    term_spec,
    unconstrained,
)
from fuzzc.compiler.smooth import SmoothInference
from fuzzc.compiler.stacked import StackedExact
from fuzzc.compiler.threads import Choice, threads, threads_for
from fuzzc.errors import FuzzcError
from fuzzc.terms import TERM_KINDS

MODES = ("exact", "smooth")
LAYOUTS = ("named", "packed")
ARTIFACT_FORMAT = "fuzzc-module"
ARTIFACT_VERSION = 1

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
        layout: str = "packed",
    ) -> None:
        super().__init__()
        versions.install()  # fused optimiser steps must invalidate the cached plans too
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
        self.inputs = Namespace()
        self.outputs = Namespace()
        # By (variable, term name); with repeated names the last term wins, as in fuzzylite.
        self._terms: dict[tuple[str, str], TermParameters] = {}
        self._positions: dict[tuple[str, int], TermParameters] = {}
        self._paths: dict[tuple[str, int], str] = {}  # the term's name path, for named access
        self._pack_homes: list[tuple[str, str, PackedParameters]] = []
        packs = self._packs(system, dtype) if layout == "packed" else {}
        for group, variables in (("inputs", system.inputs), ("outputs", system.outputs)):
            container = getattr(self, group)
            for variable in variables:
                holder = Namespace()
                variable_key = safe_key(variable.name)
                container.add_module(variable_key, holder)
                for index, term in enumerate(variable.terms):
                    spec = term_spec(system, group, variable, term)
                    packed = packs.get((variable.name, index))
                    module = TermParameters(spec, term.params, term.height, dtype, packed)
                    key = safe_key(term.name)
                    while key in holder._modules:  # a repeated name keeps its own parameters
                        key += "_"
                    holder.add_module(key, module)
                    self._terms[(variable.name, term.name)] = module
                    self._positions[(variable.name, index)] = module
                    self._paths[(variable.name, index)] = f"{group}.{variable_key}.{key}"
                    if packed is not None and packed[0].weight.shape[0] == 1:
                        module.add_module("packed", packed[0])  # a group of one: under its term
        # Groups of several terms sit beside the variables, under a key no variable holds.
        for group, holder_key, pack in self._pack_homes:
            container = getattr(self, group)
            if pack.weight.shape[0] == 1:
                continue
            while holder_key in container._modules:
                holder_key += "_"
            container.add_module(holder_key, pack)
        self.rules = RuleWeights(system, dtype, packed=layout == "packed")
        self.register_buffer(
            "previous_outputs",
            torch.full((len(system.outputs),), math.nan, dtype=dtype),
            persistent=False,
        )
        # The stacked plan is built on first use: `fuzzc compile` and `load_artifact` never
        # evaluate, and at 10,000 rules the plan is the larger part of compiling.
        self._stacked_plan: list[StackedExact | None] = []
        if mode == "exact":
            self.engine: Any = ExactInference(system, clamp=clamp, nan_policy=nan_policy)
        else:
            self.engine = SmoothInference(system, clamp=True if clamp is None else clamp)
        self._cost_per_row = _cost_per_row(system)
        self._thread_choices: dict[int, Choice] = {}  # threads() measures its counts here
        self._track()

    def _packs(
        self, system: ir.FuzzySystem, dtype: torch.dtype
    ) -> dict[tuple[str, int], tuple[PackedParameters, int]]:
        """Learnable terms grouped by how their parameters map, one parameter per group."""
        groups: dict[tuple, list[tuple[str, int, TermSpec, list[float]]]] = {}  # type: ignore[type-arg]
        for group, variables in (("inputs", system.inputs), ("outputs", system.outputs)):
            for variable in variables:
                for index, term in enumerate(variable.terms):
                    spec = term_spec(system, group, variable, term)
                    if not spec.learnable or "fixed" in spec.roles:
                        continue
                    key = (
                        group,
                        spec.kind,
                        len(spec.names),
                        spec.roles,
                        spec.chain,
                        is_bounded(spec),
                    )
                    raw = unconstrained(spec, term.params)
                    groups.setdefault(key, []).append((variable.name, index, spec, raw))
        packs: dict[tuple[str, int], tuple[PackedParameters, int]] = {}
        self._pack_homes: list[tuple[str, str, PackedParameters]] = []
        for key, members in groups.items():
            names = [(v, system.variable(v).terms[i].name) for v, i, _, _ in members]
            holder = PackedParameters([raw for _, _, _, raw in members], names, dtype)
            self._pack_homes.append((key[0], f"{key[1]}_terms", holder))
            for row, (variable, index, _, _) in enumerate(members):
                packs[(variable, index)] = (holder, row)
        return packs

    @property
    def stacked(self) -> StackedExact | None:
        """Exact mode's stacked plan (None where the system needs `ExactInference` itself)."""
        if not self._stacked_plan:
            plan = StackedExact.build(self.engine) if self.mode == "exact" else None
            self._stacked_plan.append(plan)
        return self._stacked_plan[0]

    # -- parameters ----------------------------------------------------------------------------
    def term_parameters(self) -> dict[tuple[str, str], Tensor]:
        """Constrained parameter values per (variable, term), differentiable."""
        return {key: module.constrained() for key, module in self._terms.items()}

    def named_stored(self) -> dict[str, Tensor]:
        """Every stored value under its per-term name, whatever the layout:
        `inputs.<variable>.<term>.<param>`, `outputs.<variable>.<term>.<param>` and
        `rules.<block>.<index>.weight` -> a 0-d tensor.

        In the packed layout these are views into the packed tensors: differentiable, and an
        in-place change under `torch.no_grad()` writes through. The keys are those of the named
        layout's `state_dict()`, so `load_state_dict` takes such a dict too.
        """
        return {name: base[index] for name, (base, index) in self._slots().items()}

    def named_grads(self) -> dict[str, Tensor | None]:
        """`named_stored()`'s names -> the gradient of each value after a backward pass (None
        where the value is fixed or has no gradient yet)."""
        return {
            name: None if base.grad is None else base.grad[index]
            for name, (base, index) in self._slots().items()
        }

    def _slots(self) -> dict[str, tuple[Tensor, tuple[int, ...]]]:
        """Per-term name -> (the stored tensor that holds it, its index there)."""
        slots: dict[str, tuple[Tensor, tuple[int, ...]]] = {}
        for position, module in self._positions.items():
            path = self._paths[position]
            if module._packed:
                holder, row = module._packed[0]
                for i, key in enumerate(module.keys_):
                    slots[f"{path}.{key}"] = (holder.weight, (row, i))
            else:
                for key, value in zip(module.keys_, module.parameters_in_order(), strict=True):
                    slots[f"{path}.{key}"] = (value, ())
        for key, (base, index) in self.rules.slots_by_name().items():
            slots[f"rules.{key}"] = (base, index)
        return slots

    def stored(self, name: str) -> Tensor:
        """One value of `named_stored()`; a clear error naming the close ones otherwise."""
        named = self.named_stored()
        if name not in named:
            from fuzzc.errors import suggest

            raise FuzzcError(
                f"no stored parameter named {name!r}",
                hint=suggest(name, tuple(named)) or "see named_stored() for the names",
            )
        return named[name]

    def learnable_names(self) -> list[str]:
        """The per-term names of the values that learn (those marked `learn`, within bounds)."""
        names = [
            f"{self._paths[position]}.{key}"
            for position, module in self._positions.items()
            if module.spec.learnable
            for key, role in zip(module.keys_, module.spec.roles, strict=True)
            if role != "fixed"
        ]
        learns = self.rules.learn.tolist()
        names += [
            f"rules.{b}.{r}.weight" for (b, r), a in zip(self.rules.paths, learns, strict=True) if a
        ]
        return names

    def load_state_dict(self, state_dict: Any, strict: bool = True, assign: bool = False) -> Any:
        """torch's, and also a state dict of the other layout (an artifact or checkpoint written
        with `layout="named"`, the default before 2026-12, loads into a packed module)."""
        own = self.state_dict(keep_vars=True)
        given = set(state_dict) if isinstance(state_dict, dict) else set()
        if not strict or given == set(own) or not given:
            return super().load_state_dict(state_dict, strict=strict, assign=assign)
        mine = self.named_stored()
        if given == set(mine):
            source = state_dict
        else:
            other = "named" if self.layout == "packed" else "packed"
            twin = FuzzyModule(self.system, self.mode, self.dtype, self.clamp, layout=other)
            if given != set(twin.state_dict(keep_vars=True)):
                return super().load_state_dict(state_dict, strict=strict, assign=assign)
            twin.load_state_dict(state_dict)
            source = twin.named_stored()
        with torch.no_grad():
            for name, value in mine.items():
                if name in source:
                    stored = source[name]
                    if not isinstance(stored, Tensor) or stored.numel() != 1:
                        raise RuntimeError(f"{name}: expected one value, got {stored!r}")
                    value.copy_(stored.reshape(()))
        self._snapshot = None
        return nn.modules.module._IncompatibleKeys([], [])

    def _load_from_state_dict(
        self,
        state_dict: Any,
        prefix: str,
        local_metadata: Any,
        strict: bool,
        missing_keys: list[str],
        unexpected_keys: list[str],
        error_msgs: list[str],
    ) -> None:
        """Where torch's recursive load reaches this module (a policy holding it as a
        submodule), a state dict of the other layout under `prefix` is converted first, as the
        top-level `load_state_dict` converts: torch's load never calls that one for a child."""
        given = {key[len(prefix) :]: key for key in state_dict if key.startswith(prefix)}
        if given and set(given) != set(self.state_dict(keep_vars=True)):
            converted = self._converted({name: state_dict[key] for name, key in given.items()})
            if converted is not None:
                for key in given.values():
                    del state_dict[key]
                for name, value in converted.items():
                    state_dict[prefix + name] = value
        super()._load_from_state_dict(
            state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
        )

    def _converted(self, given: dict[str, Any]) -> dict[str, Tensor] | None:
        """`given` (the other layout's state dict, or `named_stored()`'s names) as this
        module's own state dict; None where it is neither."""
        mine = set(self.named_stored())
        if set(given) != mine:
            other = "named" if self.layout == "packed" else "packed"
            twin = FuzzyModule(self.system, self.mode, self.dtype, self.clamp, layout=other)
            if set(given) != set(twin.state_dict(keep_vars=True)):
                return None
        scratch = FuzzyModule(self.system, self.mode, self.dtype, self.clamp, layout=self.layout)
        scratch.load_state_dict(given)
        return {name: value.detach() for name, value in scratch.state_dict().items()}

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
        # (the buffer from its dict: nn.Module's __getattr__ costs a microsecond per look-up)
        dtype = self._buffers["previous_outputs"].dtype
        if x.dtype != dtype:
            x = x.to(dtype)
        stacked = not trace and self.mode == "exact" and self.stacked is not None
        if stacked and not self._needs_graph(x):
            return self._stacked(x)
        one_row = self.mode == "smooth" and not trace and x.shape[0] == 1 and x.device.type == "cpu"
        if one_row and not self._needs_graph(x):
            row = self._prepared()[1]
            if row is not None:
                return self._one_row(row, x)
        # Training (a graph to build) keeps torch's own thread setting: its backward pass runs
        # after this call returns, under the caller's.
        work = 0 if self._needs_graph(x) else x.shape[0] * self._cost_per_row
        with threads(work, self._thread_choices) if work else contextlib.nullcontext():
            if self.mode == "exact":
                values, weights = self._term_values(), self.rules()
                y, tr, state = self.engine(x, values, weights, self.previous_outputs)
                with torch.no_grad():
                    self.previous_outputs.copy_(state.detach())
            else:
                y, tr = self.engine(x, self, trace)
        return (y, tr) if trace else y

    def _stacked(self, x: Tensor) -> Tensor:
        """Nothing needs a gradient: the stacked plan, its parameter-dependent part built once
        per set of parameter values; one row on Python floats."""
        plan = self._stacked_plan[0]
        assert plan is not None
        prepared, row = self._prepared()
        rows = x.shape[0]
        if rows == 1 and row is not None and x.is_cpu:
            return self._one_row(row, x)
        # No torch.no_grad() needed: nothing here requires a gradient (`_needs_graph`), so no
        # operation records one. The thread count changes only where the call wants another.
        previous = self._buffers["previous_outputs"]
        configured = torch.get_num_threads()
        work = rows * prepared.cost_per_row
        wanted = threads_for(work, configured)
        if wanted > 1:
            with threads(work, self._thread_choices):
                y, state = plan(x, prepared, previous)
        elif wanted == configured:
            y, state = plan(x, prepared, previous)
        else:  # inline, not `threads()`: a generator's set-up is measurable on small calls
            torch.set_num_threads(wanted)
            try:
                y, state = plan(x, prepared, previous)
            finally:
                torch.set_num_threads(configured)
        if state is not previous:
            with torch.no_grad():
                previous.copy_(state)
        return y

    def _one_row(self, row: Any, x: Tensor) -> Tensor:
        y, state = row(x[0].tolist(), self.previous_outputs.tolist())
        if getattr(row, "locked", None):
            with torch.no_grad():
                self.previous_outputs.copy_(torch.tensor(state, dtype=x.dtype))
        return torch.tensor([y], dtype=x.dtype)

    def _needs_graph(self, x: Tensor) -> bool:
        if not torch.is_grad_enabled():
            return False
        return x.requires_grad or any(p.requires_grad for p in self._parameters_list)

    def zero_grad(self, set_to_none: bool = True) -> None:
        # Over the tracked parameters: nn.Module's walks every term's submodule (100 and more),
        # about 0.1 ms a call, several percent of a 4096-row training step.
        if not set_to_none:
            return super().zero_grad(set_to_none)
        for p in self._parameters_list:
            p.grad = None

    def _track(self) -> None:
        """What the cached plan depends on: every stored parameter and buffer of the terms and
        rules (their version counters tell when an optimiser or load_state_dict changes them)."""
        self._parameters_list = list(self.parameters())
        # The stored values: parameters and the persistent buffers (the state dict's); heights
        # and bounds are buffers that only .to() replaces, which calls this again.
        stored = set(self.state_dict(keep_vars=True)) - {"previous_outputs"}
        self._tracked = [
            t for name, t in (*self.named_parameters(), *self.named_buffers()) if name in stored
        ]
        self._snapshot: tuple[list[int], Any] | None = None

    def _apply(self, fn: Any, *args: Any, **kwargs: Any) -> FuzzyModule:
        # .to(), .double(), .cuda() replace buffers (and parameters' data): track the new ones.
        result = super()._apply(fn, *args, **kwargs)
        self._track()
        return result

    def _values_key(self) -> list[int]:
        # Versions only: a move to another device or dtype goes through `_apply`, which tracks
        # the new tensors and drops the snapshot.
        return [t._version for t in self._tracked]

    def float_values(self) -> tuple[dict[tuple[str, str], tuple[list[float], float]], list[float]]:
        """Every term's constrained parameters and height, and the rule weights, as floats."""
        with torch.no_grad():
            values = {
                key: (module.constrained().tolist(), float(module.height))
                for key, module in self._terms.items()
            }
            return values, self.rules().tolist()

    def _prepared(self) -> tuple[Any, Any]:
        """The stacked plan's parameter-dependent part and the one-row plan (None where it
        does not apply), rebuilt when a parameter's version counter moves."""
        key = self._values_key()
        if self._snapshot is None or self._snapshot[0] != key:
            if self.mode == "smooth":
                self._snapshot = (key, (None, build_smooth(self.engine, self)))
                return self._snapshot[1]
            assert self.stacked is not None
            values, weights = self.float_values()
            prepared = self.stacked.prepare(
                values, weights, self.previous_outputs.dtype, self.previous_outputs.device
            )
            row = build_exact(self.stacked, values, weights, prepared)
            self._snapshot = (key, (prepared, row))
        return self._snapshot[1]

    # -- back to the IR ------------------------------------------------------------------------
    def to_ir(self) -> ir.FuzzySystem:
        """The system with the current (learned) parameter values, same structure as compiled."""
        with torch.no_grad():
            values = {k: [float(v) for v in m.constrained()] for k, m in self._positions.items()}
            weights = [float(w) for w in self.rules()]

        def variable(v):  # type: ignore[no-untyped-def]
            terms = tuple(
                _with_params(t, values[(v.name, i)], self.dtype)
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
                moved = learns and not _unchanged(rule.weight, w, self.dtype)
                rules.append(replace(rule, weight=w) if moved else rule)
            blocks.append(replace(block, rules=tuple(rules)))
        return replace(
            self.system,
            inputs=tuple(variable(v) for v in self.system.inputs),
            outputs=tuple(variable(v) for v in self.system.outputs),
            rule_blocks=tuple(blocks),
        )

    def extra_repr(self) -> str:
        return f"system={self.system.name!r}, mode={self.mode!r}"


def _cost_per_row(system: ir.FuzzySystem) -> int:
    """About how many element operations one row costs: what `threads` weighs a call by."""
    terms = sum(len(v.terms) for v in system.inputs)
    rules = sum(len(b.rules) for b in system.rule_blocks)
    cost = 10 * terms + 8 * rules + 1
    for out in system.outputs:
        d = out.defuzzifier
        if d is not None and d.kind in ir.INTEGRAL_DEFUZZIFIERS:
            concluding = sum(
                1 for _, rule in system.rules() for c in rule.consequents if c.variable == out.name
            )
            cost += 4 * d.resolution * max(concluding, 1)
    return cost


def _as_stored(value: float, dtype: torch.dtype) -> float:
    """`value` as a module of `dtype` stores it (float32 keeps 0.2 as 0.20000000298...)."""
    return value if dtype == torch.float64 else float(torch.tensor(value, dtype=dtype))


def _unchanged(written: float, value: float, dtype: torch.dtype) -> bool:
    return written == value or _as_stored(written, dtype) == value


def _with_params(term: ir.Term, values: list[float], dtype: torch.dtype) -> ir.Term:
    # Keep the IR's own floats where nothing changed (the module's dtype cannot tell them from
    # its stored value), so to_ir() of an untrained system, learnable or not, is identical.
    kept = tuple(
        a if _unchanged(a, b, dtype) else b for a, b in zip(term.params, values, strict=True)
    )
    return term if kept == term.params else replace(term, params=kept)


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
    layout: str = "packed",
) -> FuzzyModule:
    """Compile an IR system to a torch module.

    mode: "exact" (fuzzylite's semantics) or "smooth" (fast and differentiable, for learning).
    clamp: None follows each input's lock-range (exact) or clamps (smooth); True/False overrides.
    nan_policy: "default" (NaN inputs give the declared default and a warning) or "propagate"
    (fuzzylite's behaviour, used by conformance).
    layout: "packed" (the default: one tensor per group of learnable terms that map alike, and
    per rule block one for learned and one for fixed weights; far less autograd bookkeeping and
    a small state dict) or "named" (one tensor per term parameter,
    `inputs.<variable>.<term>.<param>`). Both compute alike; `named_stored()`, `stored(name)`,
    `to_ir()` and `term_parameters()` give per-term names and values in either.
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


def system_json(system: ir.FuzzySystem) -> str:
    """The IR as the JSON text artifacts hold: `serialize.system_json` (why a string, and how
    it is written fast)."""
    return serialize.system_json(system)


def save_artifact(module: FuzzyModule, path: str | Path) -> None:
    """Write IR (plain data) + state dict; loadable with torch.load(weights_only=True)."""
    import io

    from fuzzc.files import write_atomic

    payload = {
        "format": ARTIFACT_FORMAT,
        "version": ARTIFACT_VERSION,
        "system": system_json(module.system),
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
        with warnings.catch_warnings():  # "Detected pickle protocol 4": torch's, not the user's
            warnings.simplefilter("ignore", UserWarning)
            payload = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise FuzzcError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FuzzcError(f"{path}: is a directory, not a compiled artifact") from None
    except PermissionError as err:
        raise FuzzcError(f"{path}: cannot read: {err.strerror}") from None
    except (OSError, EOFError):
        raise _damaged(path) from None
    except RuntimeError as err:
        if "zip archive" in str(err):
            raise _damaged(path) from None
        raise FuzzcError(f"{path}: not a fuzzc artifact ({_first_line(err)})") from None
    except (pickle.UnpicklingError, ValueError, AttributeError) as err:
        raise FuzzcError(
            f"{path}: not a fuzzc artifact, or it holds pickled code that is never loaded "
            f"({_refusal(err)})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != ARTIFACT_FORMAT:
        raise FuzzcError(f"{path}: not a fuzzc artifact (no 'format: {ARTIFACT_FORMAT}')")
    if payload.get("version") != ARTIFACT_VERSION:
        raise FuzzcError(f"{path}: artifact version {payload.get('version')!r} is not supported")
    data = payload.get("system")
    if isinstance(data, str):
        try:
            data = json.loads(data)
        except ValueError:
            raise _damaged(path) from None
    system = serialize.system_from_data(data)
    dtype = getattr(torch, str(payload.get("dtype", "float32")), torch.float32)
    module = compile_system(
        system,
        payload.get("mode", "exact"),
        dtype,
        payload.get("clamp"),
        layout=payload.get("layout", "named"),
    )
    _restore(module, payload.get("state_dict"), path)
    return module


def _restore(module: FuzzyModule, state: Any, path: str | Path) -> None:
    """`module.load_state_dict(state)` (strict), in linear time: torch's filters the whole dict
    once per submodule, and a system has one per rule (10,000 rules: 100 million prefix tests)."""
    own = module.state_dict(keep_vars=True)
    if not isinstance(state, dict):
        raise FuzzcError(f"{path}: the artifact holds no state dict")
    missing = [name for name in own if name not in state]
    unexpected = [name for name in state if name not in own]
    if missing or unexpected:
        first = missing[0] if missing else unexpected[0]
        raise FuzzcError(
            f"{path}: the state dict does not fit the system "
            f"({len(missing)} missing, {len(unexpected)} unexpected, e.g. {first!r})"
        )
    with torch.no_grad():
        for name, tensor in own.items():
            value = state[name]
            if not isinstance(value, Tensor) or value.shape != tensor.shape:
                shape = tuple(value.shape) if isinstance(value, Tensor) else type(value).__name__
                raise FuzzcError(
                    f"{path}: the state dict does not fit the system ({name!r}: "
                    f"{shape} for {tuple(tensor.shape)})"
                )
            tensor.copy_(value)


def _damaged(path: str | Path) -> FuzzcError:
    # torch's zip reader says `[Errno 22] Invalid argument` or `failed finding central
    # directory` for a file cut short: name the problem, not the reader's internals
    return FuzzcError(
        f"{path}: not a readable fuzzc artifact (empty, truncated or damaged)",
        hint="compile it again with `fuzzc compile`",
    )


def _refusal(err: BaseException) -> str:
    """What torch's weights-only reader objected to, without its paragraph of advice."""
    text = str(err)
    _, marker, detail = text.partition("WeightsUnpickler error:")
    if marker:
        reason = next((line.strip() for line in detail.splitlines() if line.strip()), "")
        return reason[:160] or type(err).__name__
    return _first_line(err)


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0][:160] if text else type(err).__name__


def count_parameters(module: FuzzyModule) -> tuple[int, int]:
    """(learnable, fixed) scalar parameter counts, for summaries."""
    learnable = sum(p.numel() for p in module.parameters())
    # Persistent buffers only (what the artifact stores); the state dict is built once, not once
    # per buffer, which made `fuzzc compile` quadratic in the number of rules.
    saved = module.state_dict(keep_vars=True)
    fixed = sum(b.numel() for name, b in module.named_buffers() if name in saved)
    return learnable, fixed

"""Driving an environment with a compiled fuzzy system alone: features -> module -> action.

    controller = RuleController.build(system, "fuzzc/DriftCartPole-v0")
    action = controller.act(info["features"])

(`fuzzc.agents.episodes.run_rules` runs whole episodes with it.)

Bindings: an input reads the environment feature named by `from <feature>` (or, without it, the
feature with the input's own name); an output drives the action dimension named by
`to action N` (or, without it, the dimension with the output's name; otherwise it is advisory
only and ignored here).

Safety: the `safety` section is applied to the outputs in declaration order before they become
actions. An unconditional constraint always clips (`<=` caps, `>=` floors, `in` clips into the
interval). A conditional constraint clips only where its condition's firing degree is at least
`SAFETY_THRESHOLD` (0.5: the condition is "more true than false"). The degree is computed by the
compiler itself in the same forward pass: each condition becomes a one-rule block with the first
block's operators and a weighted-sum output whose value is exactly the rule's firing degree, so
hedges and norms mean in conditions what they mean in rules.

Actions: Box dimensions are clipped into the action space (dimensions no output drives get 0,
clipped into bounds); a Discrete action is the driving output rounded to the nearest index
(Python's `round`: a tie goes to the even index), clipped into the space.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np
import torch

from fuzzc import ir
from fuzzc.agents.envs.features import feature_matrix
from fuzzc.environments import ACTIONS, FEATURES
from fuzzc.errors import FuzzcError, suggest
from fuzzc.language.check import safety_operator_problems

SAFETY_THRESHOLD = 0.5


class Limit(NamedTuple):
    """One safety constraint as a clip of output `column` into [lo, hi]; `condition` is the
    index of its condition's degree column (see `with_conditions`), None when unconditional."""

    column: int
    lo: float
    hi: float
    condition: int | None


@dataclass(frozen=True)
class Binding:
    """Where each input (in system order) reads its value, and which action each output drives.

    `features` are the distinct named features the system reads (what a learner takes from
    `info["features"]`), in order of first use; `sources[i]` is ("feature", k) for input i reading
    `features[k]`, or ("obs", j) for input i reading element j of the flattened observation. An
    empty `sources` means input i reads `features[i]`.
    """

    features: tuple[str, ...]
    actions: tuple[int | None, ...]
    sources: tuple[tuple[str, int], ...] = ()

    def __post_init__(self) -> None:
        if not self.sources:
            sources = tuple(("feature", k) for k in range(len(self.features)))
            object.__setattr__(self, "sources", sources)
        # Whether the rules read the features as they come (worked out once: `gather` runs on
        # every step of a rollout).
        identity = not self.reads_observation and self._identity()
        object.__setattr__(self, "_features_as_given", identity)

    @property
    def reads_observation(self) -> bool:
        return any(kind == "obs" for kind, _ in self.sources)

    def gather(self, obs: torch.Tensor | None, features: torch.Tensor | None) -> torch.Tensor:
        """The (N, inputs) matrix the rules read, from a batch of observations and features."""
        if features is not None and self._features_as_given:
            return features
        columns = []
        flat = obs.reshape(obs.shape[0], -1).float() if obs is not None else None
        for kind, index in self.sources:
            source = flat if kind == "obs" else features
            if source is None:
                raise FuzzcError(f"the rules read {kind} values, and none were given")
            columns.append(source[:, index].float())
        return torch.stack(columns, dim=1)

    def _identity(self) -> bool:
        return all(s == ("feature", k) for k, s in enumerate(self.sources)) and len(
            self.sources
        ) == len(self.features)


def _observation_index(variable: ir.InputVariable, env_id: str, space: Any) -> int:
    shown = f"obs[{', '.join(str(i) for i in variable.observation or ())}]"
    shape = tuple(getattr(space, "shape", None) or ())
    if space is None or not shape:
        raise FuzzcError(
            f"input {variable.name!r} reads {shown}, but {env_id}'s observations are not an array",
            variable.span,
        )
    index = tuple(variable.observation or ())
    if len(index) != len(shape) or any(not 0 <= i < n for i, n in zip(index, shape, strict=False)):
        raise FuzzcError(
            f"input {variable.name!r} reads {shown}, but {env_id}'s observations have shape "
            f"{shape}",
            variable.span,
            hint=f"indices run from obs[{', '.join('0' for _ in shape)}] to "
            f"obs[{', '.join(str(n - 1) for n in shape)}]",
        )
    return int(np.ravel_multi_index(index, shape))


def _action_dims(env_id: str, action_space: Any) -> tuple[str, ...]:
    if env_id in ACTIONS:
        return ACTIONS[env_id]
    if action_space is None:
        raise FuzzcError(f"{env_id}: the action space is needed to bind `to action N`")
    if hasattr(action_space, "n"):
        return ("action",)
    count = int(np.prod(action_space.shape))
    return tuple(f"action {i}" for i in range(count))


def bind(
    system: ir.FuzzySystem,
    env_id: str,
    observation_space: Any = None,
    action_space: Any = None,
) -> Binding:
    """Resolve a system's `from` and `to action` bindings against an environment.

    Named features need a fuzzc environment (its catalogue); `from obs[...]` inputs and
    `to action N` outputs work on any Gymnasium environment whose spaces are given.
    """
    observed = all(v.observation is not None for v in system.inputs)
    if env_id not in FEATURES and not observed:
        feature = next(v for v in system.inputs if v.observation is None)
        if env_id.startswith("fuzzc/") or observation_space is None:
            raise FuzzcError(
                f"unknown environment {env_id!r}",
                hint=suggest(env_id, FEATURES) or f"known: {', '.join(FEATURES)}",
            )
        raise FuzzcError(
            f"input {feature.name!r} reads a named feature, and {env_id} has none",
            feature.span,
            hint="read the observation instead: `from obs[I]`",
        )
    names = FEATURES.get(env_id, ())
    features: list[str] = []
    sources: list[tuple[str, int]] = []
    for variable in system.inputs:
        if variable.observation is not None:
            sources.append(("obs", _observation_index(variable, env_id, observation_space)))
            continue
        feature = variable.feature or variable.name
        if feature not in names:
            raise FuzzcError(
                f"input {variable.name!r} reads feature {feature!r}, which {env_id} does not have",
                variable.span,
                hint=suggest(feature, names) or f"features: {', '.join(names)}",
            )
        if feature not in features:
            features.append(feature)
        sources.append(("feature", features.index(feature)))
    dims = _action_dims(env_id, action_space)
    actions: list[int | None] = []
    for variable in system.outputs:
        index = variable.action
        if index is None and variable.name in dims:
            index = dims.index(variable.name)
        if index is not None and not 0 <= index < len(dims):
            raise FuzzcError(
                f"output {variable.name!r} drives action {index}, but {env_id} has "
                f"{len(dims)} action dimension(s): {', '.join(dims)}",
                variable.span,
            )
        actions.append(index)
    if all(index is None for index in actions):
        raise FuzzcError(
            f"no output of {system.name!r} drives an action of {env_id}",
            system.span,
            hint=f"add `to action N` to an output (actions: {', '.join(dims)})",
        )
    return Binding(tuple(features), tuple(actions), tuple(sources))


def with_conditions(system: ir.FuzzySystem) -> ir.FuzzySystem:
    """The system plus one output per conditional safety constraint: its condition's degree.

    The extra outputs come after the system's own, in the order of the constraints; their rule
    block touches only them, so the system's outputs are computed exactly as before.
    """
    conditional = [c for c in system.safety if c.condition is not None]
    if not conditional:
        return system
    inputs = {v.name for v in system.inputs}
    for message, span, hint in safety_operator_problems(system):
        raise FuzzcError(message, span, hint=hint)
    for constraint in conditional:
        for p in ir.propositions(constraint.condition):
            if p.variable not in inputs:
                raise FuzzcError(
                    f"safety condition reads {p.variable!r}, which is not an input",
                    p.span or constraint.span,
                    hint="conditions are evaluated on the inputs, before any output exists",
                )
    outputs, block = ir.condition_block(system, [c.condition for c in conditional])
    return replace(
        system,
        outputs=(*system.outputs, *outputs),
        rule_blocks=(*system.rule_blocks, block),
    )


def apply_safety(y: torch.Tensor, degrees: torch.Tensor, limits: Sequence[Limit]) -> torch.Tensor:
    """`y` (N, n_outputs) clipped by each limit in order; a conditional limit only on the rows
    where its condition's degree (a column of `degrees`) is >= SAFETY_THRESHOLD.

    Differentiable where nothing is clipped, so it can also guard an agent's fused action.
    """
    columns = list(y.unbind(dim=1))
    for column, lo, hi, condition in limits:
        clipped = columns[column].clamp(lo, hi)
        if condition is not None:
            clipped = torch.where(
                degrees[:, condition] >= SAFETY_THRESHOLD, clipped, columns[column]
            )
        columns[column] = clipped
    return torch.stack(columns, dim=1)


@dataclass
class RuleController:
    """A compiled fuzzy system bound to one environment's features and actions."""

    system: ir.FuzzySystem
    env_id: str
    binding: Binding
    module: torch.nn.Module  # the system with its safety conditions (see `with_conditions`)
    action_space: Any
    limits: list[Limit] = field(default_factory=list)

    @classmethod
    def build(
        cls,
        system: ir.FuzzySystem,
        env_id: str,
        action_space: Any = None,
        mode: str = "exact",
        observation_space: Any = None,
    ) -> RuleController:
        """Every block evaluated as one fuzzylite controller (`episodes.RoleController`
        executes gating and supervisory blocks as roles)."""
        from fuzzc.compiler.compile import compile_system

        observed = any(v.observation is not None for v in system.inputs)
        if action_space is None or (observed and observation_space is None):
            import gymnasium as gym

            import fuzzc.agents.envs  # noqa: F401  (registers fuzzc/)

            env = gym.make(env_id)
            action_space = action_space or env.action_space
            observation_space = observation_space or env.observation_space
            env.close()
        binding = bind(system, env_id, observation_space, action_space)
        outputs = [v.name for v in system.outputs]
        limits: list[Limit] = []
        conditional = 0
        for constraint in system.safety:
            if constraint.output not in outputs:
                raise FuzzcError(
                    f"safety constraint on {constraint.output!r}, which is not an output",
                    constraint.span,
                    hint=suggest(constraint.output, outputs),
                )
            lo, hi = constraint.bounds
            if constraint.op == "<=":
                lo = -math.inf
            elif constraint.op == ">=":
                hi = math.inf
            condition = None
            if constraint.condition is not None:
                condition, conditional = conditional, conditional + 1
            limits.append(Limit(outputs.index(constraint.output), lo, hi, condition))
        module = compile_system(with_conditions(system), mode=mode)
        return cls(system, env_id, binding, module, action_space, limits)

    # ------------------------------------------------------------------------------- acting
    def features_matrix(
        self, features: Sequence[Mapping[str, float]], obs: Sequence[Any] | None = None
    ) -> torch.Tensor:
        """The rules' inputs for a batch: named features (dicts) and, where read, observations."""
        rows = [[row[name] for name in self.binding.features] for row in features]
        named = torch.tensor(rows, dtype=torch.float32).reshape(len(rows), -1)
        observed = None
        if obs is not None:
            observed = torch.as_tensor(np.stack([np.asarray(o) for o in obs]), dtype=torch.float32)
        return self.binding.gather(observed, named)

    @torch.no_grad()
    def outputs(self, x: torch.Tensor) -> torch.Tensor:
        """The outputs (N, n_outputs) after the safety section."""
        full = self.module(x)
        count = len(self.system.outputs)
        return apply_safety(full[:, :count], full[:, count:], self.limits)

    def actions(
        self, features: Sequence[Mapping[str, float]], obs: Sequence[Any] | None = None
    ) -> list[Any]:
        """One action per feature dict (and observation), in the action space's own type."""
        y = self.outputs(self.features_matrix(features, obs)).numpy().astype(np.float64)
        return [self._to_action(row) for row in y]

    def act(self, features: Mapping[str, float], obs: Any = None) -> Any:
        return self.actions([features], None if obs is None else [obs])[0]

    def act_vector(
        self, features: Mapping[str, np.ndarray], obs: np.ndarray | None = None
    ) -> np.ndarray:
        """Actions for every sub-environment of a vector env, from its `info["features"]`."""
        named = torch.from_numpy(feature_matrix(features, self.binding.features))
        observed = None if obs is None else torch.as_tensor(obs, dtype=torch.float32)
        x = self.binding.gather(observed, named)
        y = self.outputs(x).numpy().astype(np.float64)
        return np.stack([np.asarray(self._to_action(row)) for row in y])

    def _to_action(self, row: np.ndarray) -> Any:
        space = self.action_space
        if hasattr(space, "n"):  # Discrete
            value = next(
                row[i] for i, index in enumerate(self.binding.actions) if index is not None
            )
            value = 0.0 if math.isnan(value) else value
            return int(min(max(round(value), 0), int(space.n) - 1)) + int(space.start)
        action = np.zeros(space.shape, dtype=np.float64)
        for i, index in enumerate(self.binding.actions):
            if index is not None and not math.isnan(row[i]):
                action[index] = row[i]
        return np.clip(action, space.low, space.high).astype(space.dtype)


def output_bounds(
    system: ir.FuzzySystem, env_id: str, observation_space: Any, action_space: Any
) -> tuple[dict[str, tuple[float, float]], bool]:
    """Each action-driving output's action bounds (indices 0..n-1 for a Discrete space), and
    whether the space is discrete: what `fuzzc verify` holds an actor's value to."""
    binding = bind(system, env_id, observation_space, action_space)
    discrete = hasattr(action_space, "n")
    bounds = {}
    for output, dim in zip(system.outputs, binding.actions, strict=True):
        if dim is None:
            continue
        if discrete:
            bounds[output.name] = (0.0, float(action_space.n - 1))
        else:
            bounds[output.name] = (float(action_space.low[dim]), float(action_space.high[dim]))
    return bounds, discrete

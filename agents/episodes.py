"""Episodes driven by the rules alone: what `fuzzc run` and the experiments' rules variant do.

    report = run_rules(system, "fuzzc/DriftCartPole-v0", episodes=20, seed=0, shift="none")

A file whose blocks are all advisory acts as one fuzzylite controller (`RuleController`). A file
with gating or supervisory blocks acts through its roles (`RoleController`), exactly as a hybrid
agent's step 0 does with its zero actor (`fusion.rule_actions`): the advisory value is the action
(additive, lambda 1, whatever fusion the file names: with no actor there is nothing to mix),
gating blends it towards the safe action, supervisory rules override where they fire, then the
safety section and the action space's bounds. `roles=False` (`fuzzc run --blend`) evaluates every
block as one controller instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from fuzzc import ir
from fuzzc.agents.controller import RuleController, bind
from fuzzc.agents.fusion import FusionConfig, FuzzyLayer, rule_actions
from fuzzc.environments import ACTIONS, FEATURES
from fuzzc.errors import FuzzcError, suggest


def has_roles(system: ir.FuzzySystem) -> bool:
    """Whether a block of the file gates or supervises (an advisory-only file blends)."""
    return any(block.role in ("gating", "supervisory") for block in system.rule_blocks)


@dataclass
class RoleController:
    """A rule file with roles, acting as a hybrid with a zero actor does."""

    rules: RuleController
    layer: FuzzyLayer

    @classmethod
    def build(cls, rules: RuleController, mode: str = "exact") -> RoleController:
        config = FusionConfig(fusion="additive", weight=1.0, mode=mode)
        return cls(rules, FuzzyLayer(rules.system, rules.binding, rules.action_space, config))

    @property
    def binding(self) -> Any:
        return self.rules.binding

    def actions(
        self, features: Sequence[Mapping[str, float]], obs: Sequence[Any] | None = None
    ) -> list[Any]:
        executed = self.layer.to_env(
            rule_actions(self.layer, self.rules.features_matrix(features, obs))
        )
        space = self.rules.action_space
        if hasattr(space, "n"):
            return [int(a) for a in executed]
        return list(np.clip(executed, space.low, space.high).astype(space.dtype))


@dataclass
class RunReport:
    """The metrics of every episode of a rules-only run, and their summary."""

    env_id: str
    shift: str
    seed: int
    episodes: list[dict[str, float]]

    def to_data(self) -> dict[str, Any]:
        """Plain data for JSON: NaN (a metric an episode does not have) becomes None."""

        def plain(value: float) -> float | None:
            return None if math.isnan(value) else value

        return {
            "env_id": self.env_id,
            "shift": self.shift,
            "seed": self.seed,
            "episodes": [{k: plain(v) for k, v in e.items()} for e in self.episodes],
            "summary": {
                name: {"mean": plain(mean), "std": plain(std), "episodes": count}
                for name, (mean, std, count) in self.summary().items()
            },
        }

    def summary(self) -> dict[str, tuple[float, float, int]]:
        """metric -> (mean, standard deviation, episodes with a value); NaNs are left out."""
        result = {}
        for name in self.episodes[0]:
            values = [e[name] for e in self.episodes if not math.isnan(e[name])]
            if values:
                mean = sum(values) / len(values)
                std = math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))
            else:
                mean, std = math.nan, math.nan
            result[name] = (mean, std, len(values))
        return result


@dataclass
class ShiftSplit:
    """Reward per step before an episode's shift began and from then on."""

    shifted: bool = False
    before: list[float] = field(default_factory=lambda: [0.0, 0])
    after: list[float] = field(default_factory=lambda: [0.0, 0])

    def add(self, reward: float, info: Mapping[str, Any]) -> None:
        self.shifted = self.shifted or info["drift_level"] > 0.0 or info["shift_event"] != ""
        side = self.after if self.shifted else self.before
        side[0] += reward
        side[1] += 1

    def metrics(self) -> dict[str, float]:
        def mean(side: list[float]) -> float:
            return side[0] / side[1] if side[1] else math.nan

        return {"reward_before_shift": mean(self.before), "reward_after_shift": mean(self.after)}


def run_rules(
    system: ir.FuzzySystem,
    env_id: str | None = None,
    episodes: int = 10,
    seed: int = 0,
    shift: str = "none",
    mode: str = "exact",
    env_kwargs: Mapping[str, Any] | None = None,
    on_step: Callable[[int, int], None] | None = None,
    roles: bool = True,
) -> RunReport:
    """Run `episodes` episodes (seeds seed, seed+1, ...) driven by the rules alone.

    A file with gating or supervisory blocks acts through its roles, as a hybrid agent's
    step 0 does; `roles=False` blends every block as one controller instead.

    `on_step(step, finished)` is called after every time step with how many episodes have
    finished (for a progress display).

    The episodes run side by side, so the fuzzy module evaluates one batch per time step.
    With a shift, each episode also reports its mean reward per step before the shift began
    (the first step with a drift level above 0 or an abrupt event) and from then on.
    """
    import gymnasium as gym

    import fuzzc.agents.envs  # noqa: F401  (registers fuzzc/)
    from fuzzc.agents.envs.shifts import SHIFT_KINDS, with_shift

    if shift not in SHIFT_KINDS:
        raise FuzzcError(f"unknown --shift {shift!r}", hint=f"use one of {', '.join(SHIFT_KINDS)}")

    env_id = env_id or system.environment
    if env_id is None:
        raise FuzzcError(
            f"no environment to run {system.name!r} on: pass --env ID",
            hint='or add an `environment "fuzzc/..."` line to the file',
        )
    if episodes < 1:
        raise FuzzcError("--episodes must be at least 1")
    if env_id not in FEATURES:  # its episodes report the fuzzc environments' metrics
        raise FuzzcError(
            f"unknown environment {env_id!r}",
            hint=suggest(env_id, FEATURES) or f"known: {', '.join(FEATURES)}",
        )
    # Fail on bindings before making any environment.
    bind(system, env_id, action_space=_catalogued_space(env_id))
    try:
        kwargs = with_shift(env_kwargs, shift)
        envs = [gym.make(env_id, **kwargs) for _ in range(episodes)]
    except (TypeError, ValueError) as err:
        raise FuzzcError(f"environment settings for {env_id}: {err}") from None
    controller: RuleController | RoleController = RuleController.build(
        system, env_id, envs[0].action_space, mode=mode, observation_space=envs[0].observation_space
    )
    if roles and has_roles(system):
        controller = RoleController.build(controller, mode)
    # One batch of a few rows per step: threads only add overhead. Restored afterwards so a
    # caller's own torch work keeps its setting.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        results = _run_side_by_side(
            controller, envs, seed, track_shift=shift != "none", on_step=on_step
        )
    finally:
        torch.set_num_threads(threads)
        for env in envs:
            env.close()
    return RunReport(env_id, shift, seed, results)


def _catalogued_space(env_id: str) -> Any:
    """A stand-in action space with the catalogue's number of dimensions (for early checks)."""

    class _Dims:
        shape = (len(ACTIONS[env_id]),)

    return _Dims()


def _run_side_by_side(
    controller: RuleController | RoleController,
    envs: list[Any],
    seed: int,
    track_shift: bool,
    on_step: Callable[[int, int], None] | None = None,
) -> list[dict[str, float]]:
    """Every env from reset (seed + i) to the end of its episode; their final metrics."""
    starts = [env.reset(seed=seed + i) for i, env in enumerate(envs)]
    obs = [o for o, _ in starts]
    features = [info["features"] for _, info in starts]
    results: list[dict[str, float]] = [{} for _ in envs]
    splits = [ShiftSplit() for _ in envs]
    running = list(range(len(envs)))
    observed = controller.binding.reads_observation
    step = 0
    while running:
        batch_obs = [obs[i] for i in running] if observed else None
        actions = controller.actions([features[i] for i in running], batch_obs)
        still = []
        for i, action in zip(running, actions, strict=True):
            obs[i], reward, terminated, truncated, info = envs[i].step(action)
            features[i] = info["features"]
            splits[i].add(float(reward), info)
            if terminated or truncated:
                results[i] = {k: float(v) for k, v in info["metrics"].items()}
                if track_shift:
                    results[i].update(splits[i].metrics())
            else:
                still.append(i)
        running = still
        step += 1
        if on_step is not None:
            on_step(step, len(envs) - len(running))
    return results

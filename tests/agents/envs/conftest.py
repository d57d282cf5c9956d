"""Shared helpers for the environment tests: roll an environment with a fixed action sequence."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

import fuzzc.agents.envs  # noqa: F401  (registers the fuzzc/ environments)

FAST_ENVS = (
    "fuzzc/DynamicNav-v0",
    "fuzzc/ClusterAlloc-v0",
    "fuzzc/DriftCartPole-v0",
    "fuzzc/DriftCartPoleContinuous-v0",
    "fuzzc/DriftPendulum-v0",
    "fuzzc/LaneKeep-v0",
)


def rollout(env: gym.Env, seed: int, steps: int, action_seed: int = 0) -> list[Any]:
    """Observations, rewards and features of `steps` steps with seeded random actions."""
    env.action_space.seed(action_seed)
    obs, info = env.reset(seed=seed)
    trace: list[Any] = [obs.copy(), dict(info["features"])]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        trace += [obs.copy(), reward, dict(info["features"])]
        if terminated or truncated:
            obs, info = env.reset()
            trace.append(obs.copy())
    return trace


def traces_equal(a: list[Any], b: list[Any]) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True

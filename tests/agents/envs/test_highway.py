"""Highway: a handful of steps only (highway-env runs at tens of steps per second)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from fuzzc.environments import FEATURES

pytest.importorskip("highway_env")


def test_highway_continuous_actions_features_and_abrupt_braking() -> None:
    env = gym.make("fuzzc/Highway-v0", shift={"kind": "abrupt", "abrupt_steps": (2,)})
    assert env.action_space.shape == (2,)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert tuple(info["features"]) == FEATURES["fuzzc/Highway-v0"]
    assert 0 < info["features"]["front_gap"] <= 100 and info["features"]["speed"] > 0
    events = []
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0], np.float32))
        events.append(info["shift_event"])
        if terminated or truncated:
            break
    assert "front_brakes" in events
    assert isinstance(info["crashed"], bool)
    env.close()


def test_highway_reset_with_seed_is_reproducible() -> None:
    env = gym.make("fuzzc/Highway-v0")
    first, _ = env.reset(seed=3)
    step_a = env.step(np.array([0.2, 0.0], np.float32))[0]
    second, _ = env.reset(seed=3)
    step_b = env.step(np.array([0.2, 0.0], np.float32))[0]
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(step_a, step_b)
    env.close()


def test_highway_passes_check_env_and_renders() -> None:
    from gymnasium.utils.env_checker import check_env

    env = gym.make("fuzzc/Highway-v0", render_mode="rgb_array")
    check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()


def test_highway_drift_slows_the_other_vehicles() -> None:
    env = gym.make("fuzzc/Highway-v0", shift={"kind": "drift", "drift_start": 0, "drift_steps": 1})
    env.reset(seed=1)
    wrapper = env.unwrapped
    nominal = dict(wrapper._nominal_speeds)
    _, _, _, _, info = env.step(np.array([0.0, 0.0], np.float32))
    assert info["drift_level"] == 1.0
    slowed = [v.target_speed / nominal[id(v)] for v in wrapper._others() if id(v) in nominal]
    assert slowed and all(abs(ratio - 0.7) < 1e-9 for ratio in slowed)
    env.close()

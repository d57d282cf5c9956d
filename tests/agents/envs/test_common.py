"""What every fast fuzzc environment promises: the Gymnasium API, seeds, vectors, shifts, frames."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fuzzc.environments import ACTIONS, FEATURES, METRICS
from tests.agents.envs.conftest import FAST_ENVS, rollout, traces_equal


@pytest.mark.parametrize("env_id", FAST_ENVS)
@pytest.mark.parametrize("shift", ["none", "both"])
def test_check_env_passes(env_id: str, shift: str) -> None:
    env = gym.make(env_id, shift=shift, render_mode="rgb_array")
    check_env(env.unwrapped)


@pytest.mark.parametrize("env_id", FAST_ENVS)
def test_reset_with_seed_reproduces_episodes(env_id: str) -> None:
    env = gym.make(env_id, shift="both")
    first = rollout(env, seed=7, steps=300)
    second = rollout(env, seed=7, steps=300)
    other = rollout(env, seed=8, steps=300)
    assert traces_equal(first, second)
    assert not traces_equal(first, other)


@pytest.mark.parametrize("env_id", FAST_ENVS)
def test_features_match_catalog_on_reset_and_step(env_id: str) -> None:
    env = gym.make(env_id)
    assert env.unwrapped.feature_names == FEATURES[env_id]
    _, info = env.reset(seed=0)
    assert tuple(info["features"]) == FEATURES[env_id]
    _, _, _, _, info = env.step(env.action_space.sample())
    assert tuple(info["features"]) == FEATURES[env_id]
    assert all(isinstance(v, float) and np.isfinite(v) for v in info["features"].values())
    size = env.action_space.shape[0] if env.action_space.shape else 1
    assert size == len(ACTIONS[env_id])


@pytest.mark.parametrize("env_id", FAST_ENVS)
def test_episode_ends_with_the_catalogued_metrics(env_id: str) -> None:
    env = gym.make(env_id, max_steps=40)
    env.reset(seed=0)
    for _ in range(40):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    assert terminated or truncated
    assert tuple(info["metrics"]) == METRICS[env_id]
    assert 1 <= info["metrics"]["length"] <= 40


@pytest.mark.parametrize("env_id", FAST_ENVS)
def test_abrupt_shift_is_reported_on_its_step(env_id: str) -> None:
    env = gym.make(env_id, shift={"kind": "abrupt", "abrupt_steps": (3,)}, max_steps=10)
    env.reset(seed=0)
    events = []
    for _ in range(5):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        events.append(info["shift_event"])
        assert info["drift_level"] == 0.0
        if terminated or truncated:
            break
    assert events[2] != ""
    assert events[:2] == ["", ""] and all(e == "" for e in events[3:])


@pytest.mark.parametrize("env_id", FAST_ENVS)
def test_drift_ramps_from_its_start(env_id: str) -> None:
    env = gym.make(env_id, shift={"kind": "drift", "drift_start": 2, "drift_steps": 4})
    env.reset(seed=0)
    levels = []
    for _ in range(8):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        levels.append(info["drift_level"])
        assert info["shift_event"] == ""
        if terminated or truncated:
            break
    assert levels[:6] == [0.0, 0.0, 0.25, 0.5, 0.75, 1.0][: len(levels)]


def test_no_shift_means_no_events_and_no_drift() -> None:
    for env_id in FAST_ENVS:
        env = gym.make(env_id)
        env.reset(seed=0)
        for _ in range(300):
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            assert info["shift_event"] == "" and info["drift_level"] == 0.0
            if terminated or truncated:
                break


# Async workers are whole processes: three environments there, every one in sync mode.
VECTOR_CASES = [("sync", env_id) for env_id in FAST_ENVS] + [
    ("async", env_id)
    for env_id in ("fuzzc/DynamicNav-v0", "fuzzc/ClusterAlloc-v0", "fuzzc/DriftCartPole-v0")
]


@pytest.mark.parametrize(("mode", "env_id"), VECTOR_CASES)
def test_vector_envs_step_every_environment(mode: str, env_id: str) -> None:
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode)
    try:
        obs, info = envs.reset(seed=[1, 2])
        assert obs.shape == (2, *envs.single_observation_space.shape)
        for _ in range(5):
            obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert reward.shape == (2,)
        name = FEATURES[env_id][0]
        assert info["features"][name].shape == (2,)
        assert not np.array_equal(obs[0], obs[1])
    finally:
        envs.close()


FRAME_SHAPES = {
    "fuzzc/DynamicNav-v0": (400, 400, 3),
    "fuzzc/ClusterAlloc-v0": (240, 320, 3),
    "fuzzc/DriftCartPole-v0": (400, 600, 3),
    "fuzzc/DriftCartPoleContinuous-v0": (400, 600, 3),
    "fuzzc/DriftPendulum-v0": (300, 300, 3),
    "fuzzc/LaneKeep-v0": (400, 200, 3),
}


@pytest.mark.parametrize("env_id", FAST_ENVS)
def test_rgb_array_draws_a_frame(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == FRAME_SHAPES[env_id]
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 3  # something was drawn


def test_global_clock_carries_the_drift_across_episodes() -> None:
    shift = {"kind": "drift", "drift_start": 0, "drift_steps": 20, "clock": "global"}
    env = gym.make("fuzzc/DriftCartPoleContinuous-v0", shift=shift, max_steps=10)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(1, dtype=np.float32))
    _, info = env.reset(seed=0)
    assert info["drift_level"] == 0.5  # 10 of 20 steps, although the episode is new
    assert env.unwrapped.masspole == pytest.approx(0.15)

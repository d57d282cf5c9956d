"""DriftPendulum: Gymnasium's dynamics when nothing drifts, heavier and slower when it does."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from fuzzc.agents.envs.pendulum import DriftPendulumEnv


def test_matches_gymnasium_pendulum_without_shift() -> None:
    ours = DriftPendulumEnv()
    theirs = gym.make("Pendulum-v1").unwrapped
    ours.reset(seed=4)
    theirs.reset(seed=4)
    theirs.state = np.array([ours.theta, ours.theta_dot])
    for torque in (0.5, -1.0, 1.0, 0.0, 0.3):
        obs, reward, *_ = ours.step(np.array([torque], dtype=np.float32))
        ref, ref_reward, *_ = theirs.step(np.array([2.0 * torque], dtype=np.float32))
        np.testing.assert_allclose(obs, ref, rtol=1e-5, atol=1e-6)
        assert reward == pytest.approx(ref_reward, rel=1e-5)


def test_drift_and_push_change_the_parameters() -> None:
    env = DriftPendulumEnv(
        shift={"kind": "both", "drift_start": 0, "drift_steps": 4, "abrupt_steps": (4,)}
    )
    env.reset(seed=0)
    for _ in range(4):
        _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    assert info["shift_event"] == "push"
    assert env.mass == pytest.approx(1.4 * 1.3)
    assert env.length == pytest.approx(1.2) and env.friction == pytest.approx(0.05)


def test_metrics_of_a_hanging_pendulum() -> None:
    env = DriftPendulumEnv(max_steps=50)
    env.reset(seed=0)
    env.theta, env.theta_dot = np.pi, 0.0
    for _ in range(50):
        _, _, _, truncated, info = env.step(np.zeros(1, dtype=np.float32))
    assert truncated
    assert info["metrics"]["failure"] == 1.0 and info["metrics"]["upright_fraction"] == 0.0


def test_energy_feature_is_one_upright_at_rest_and_minus_one_hanging() -> None:
    env = DriftPendulumEnv()
    env.reset(seed=0)
    env.theta, env.theta_dot = 0.0, 0.0
    assert env.energy() == pytest.approx(1.0)
    env.theta = np.pi
    assert env.energy() == pytest.approx(-1.0)
    env.theta_dot = np.sqrt(60.0)  # the speed at the bottom that just reaches the top
    assert env.energy() == pytest.approx(1.0)

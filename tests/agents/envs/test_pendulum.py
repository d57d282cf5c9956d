"""DriftPendulum: Gymnasium's dynamics when nothing drifts, heavier and slower when it does."""

from __future__ import annotations

import math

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


# ------------------------------------------------- reward, termination and metrics, pinned
# Reward = -(wrap(theta)^2 + 0.1 theta'^2 + 0.001 u^2) of the state before the step, u = 2 x action
# in N m; theta'' = 15 sin(theta) + 3 (u - 0 theta') (g = 10, m = l = 1), Euler steps of 0.05 s.


def test_two_steps_near_upright_by_hand() -> None:
    env = DriftPendulumEnv(max_steps=2)
    env.reset(seed=0)
    env.theta, env.theta_dot = 0.1, 0.0
    rewards = []
    for action in (0.5, 0.0):
        _, reward, terminated, truncated, info = env.step(np.array([action], np.float32))
        rewards.append(reward)
        assert not terminated  # the pendulum never terminates, it only runs out of time
    assert truncated
    # Step 1: cost 0.1^2 + 0 + 0.001 x 1^2 = 0.011. theta'' = 15 sin(0.1) + 3 = 4.4975;
    # theta' = 0.224875..., theta = 0.1 + 0.05 theta' = 0.111243...
    theta_dot = 0.05 * (15 * math.sin(0.1) + 3.0)
    theta = 0.1 + 0.05 * theta_dot
    # Step 2: cost theta^2 + 0.1 theta'^2 (no torque).
    assert rewards == pytest.approx([-0.011, -(theta**2 + 0.1 * theta_dot**2)], rel=1e-12)
    assert rewards[1] == pytest.approx(-0.0174322, rel=1e-5)
    assert info["metrics"] == pytest.approx(
        {
            "return": sum(rewards),
            "failure": 0.0,  # |angle| < 0.5 at the end
            "upright_fraction": 1.0,
            "recovery_steps": math.nan,
            "length": 2.0,
        },
        nan_ok=True,
    )


def test_the_cost_reads_the_angle_wrapped_to_minus_pi_pi() -> None:
    # theta = 2 pi + 0.5 is 0.5 from upright: cost 0.25 + 0.1 x 1 + 0.001 x 2^2 = 0.354.
    env = DriftPendulumEnv()
    env.reset(seed=0)
    env.theta, env.theta_dot = 2 * math.pi + 0.5, 1.0
    _, reward, _, _, info = env.step(np.array([-1.0], np.float32))
    assert reward == pytest.approx(-0.354, rel=1e-12)


def test_a_swing_through_the_top_counts_the_upright_steps() -> None:
    # Hanging at rest it stays hanging (sin(pi) is 1e-16): cost pi^2 on every step.
    env = DriftPendulumEnv(max_steps=3)
    env.reset(seed=0)
    env.theta, env.theta_dot = math.pi, 0.0
    rewards = [env.step(np.zeros(1, np.float32))[1] for _ in range(3)]
    assert rewards == pytest.approx([-(math.pi**2)] * 3, rel=1e-9)
    # From 0.4 rad falling away at 1 rad/s: theta' = 1 + 0.05 x 15 sin(0.4) = 1.2921, theta =
    # 0.4646 (upright); theta' = 1.2921 + 0.05 x 15 sin(0.4646) = 1.6281, theta = 0.5460 (not), and
    # on. One upright step of three, and the episode ends a failure.
    env.reset(seed=0)
    env.theta, env.theta_dot = 0.4, 1.0
    for _ in range(3):
        _, _, _, truncated, info = env.step(np.zeros(1, np.float32))
    assert truncated
    assert info["metrics"]["upright_fraction"] == pytest.approx(1 / 3)
    assert info["metrics"]["failure"] == 1.0

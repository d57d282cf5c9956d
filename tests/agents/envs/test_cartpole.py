"""DriftCartPole: drifting mass and length must change the dynamics (the CARL pitfall)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from fuzzc.agents.envs.cartpole import DriftCartPoleEnv


def test_total_mass_and_polemass_length_follow_the_drift() -> None:
    env = DriftCartPoleEnv(shift={"kind": "drift", "drift_start": 0, "drift_steps": 10})
    env.reset(seed=0)
    nominal_total, nominal_ml = env.total_mass, env.polemass_length
    for _ in range(10):
        env.step(1)
    assert env.masspole == pytest.approx(0.2)  # +100% at full drift
    assert env.length == pytest.approx(0.75)
    assert env.total_mass == pytest.approx(env.masscart + env.masspole)
    assert env.polemass_length == pytest.approx(env.masspole * env.length)
    assert env.total_mass > nominal_total and env.polemass_length > nominal_ml


def test_drifted_parameters_are_the_ones_the_physics_uses() -> None:
    """One step from the same state with the drifted pole vs. the nominal pole differs, and
    matches Barto's equations evaluated with the drifted mass and length."""
    drifted = DriftCartPoleEnv(shift={"kind": "drift", "drift_start": 0, "drift_steps": 1})
    nominal = DriftCartPoleEnv()
    for env in (drifted, nominal):
        env.reset(seed=3)
        env.step(1)
        env.state = (0.0, 0.0, 0.1, 0.0)
    x_acc_d, theta_acc_d = drifted.dynamics(drifted.state, 10.0)
    x_acc_n, theta_acc_n = nominal.dynamics(nominal.state, 10.0)
    assert theta_acc_d != pytest.approx(theta_acc_n, rel=1e-3)

    m, l, mc, g = drifted.masspole, drifted.length, drifted.masscart, drifted.gravity
    total = m + mc
    temp = 10.0 / total
    theta_acc = (g * math.sin(0.1) - math.cos(0.1) * temp) / (
        l * (4 / 3 - m * math.cos(0.1) ** 2 / total)
    )
    assert theta_acc_d == pytest.approx(theta_acc, rel=1e-9)
    assert x_acc_d == pytest.approx(temp - m * l * theta_acc * math.cos(0.1) / total, rel=1e-9)


def test_push_and_mass_jump_on_the_abrupt_step() -> None:
    env = DriftCartPoleEnv(shift={"kind": "abrupt", "abrupt_steps": (2,)})
    env.reset(seed=0)
    env.step(0)
    before = env.state[3]
    _, _, _, _, info = env.step(0)
    assert info["shift_event"] == "push"
    assert env.masspole == pytest.approx(0.2)
    assert env.state[3] > before + 0.8  # the push outweighs one step of gravity and force


def test_matches_gymnasium_cartpole_without_friction_or_shift() -> None:
    ours = DriftCartPoleEnv(cart_friction=0.0, pole_friction=0.0)
    theirs = gym.make("CartPole-v1").unwrapped
    obs, _ = ours.reset(seed=5)
    ref, _ = theirs.reset(seed=5)
    np.testing.assert_allclose(obs, ref)
    for action in [1, 0, 1, 1, 0, 0, 1, 0]:
        obs, *_ = ours.step(action)
        ref, *_ = theirs.step(action)
    np.testing.assert_allclose(obs, ref, rtol=1e-5, atol=1e-6)


def test_continuous_force_is_clipped_and_scaled() -> None:
    env = DriftCartPoleEnv(continuous=True)
    env.reset(seed=0)
    assert env._force(np.array([0.5], dtype=np.float32)) == pytest.approx(5.0)
    assert env._force(np.array([3.0], dtype=np.float32)) == pytest.approx(10.0)


def test_failure_and_time_limit() -> None:
    env = DriftCartPoleEnv(max_steps=500)
    env.reset(seed=0)
    for _ in range(500):
        _, _, terminated, truncated, info = env.step(1)  # always right: falls quickly
        if terminated:
            break
    assert terminated and info["metrics"]["failure"] == 1.0
    assert 1 < info["metrics"]["length"] < 100


# ------------------------------------------------- reward, termination and metrics, pinned
# Reward 1 per step the pole stays up, 0 on the step that ends the episode (|theta| > 12 degrees
# = 0.20944 rad or |x| > 2.4 m). Euler steps of 0.02 s move x and theta with the old velocities.


@pytest.mark.parametrize("continuous", [False, True])
def test_balanced_pole_earns_one_per_step_until_the_time_limit(continuous: bool) -> None:
    # Upright and at rest with no net force (continuous: 0 N) nothing moves: sin(0) = 0 and the
    # friction's sign(x_dot) is 0. The discrete pushes alternate, so the pole stays near upright.
    env = DriftCartPoleEnv(continuous=continuous, max_steps=2)
    env.reset(seed=0)
    env.state = (0.0, 0.0, 0.0, 0.0)
    actions = [np.zeros(1, np.float32)] * 2 if continuous else [1, 0]
    outcomes = []
    for action in actions:
        _, reward, terminated, truncated, info = env.step(action)
        outcomes.append((reward, terminated, truncated))
    assert outcomes == [(1.0, False, False), (1.0, False, True)]
    metrics = info["metrics"]
    assert math.isnan(metrics.pop("recovery_steps"))  # no push, nothing to recover from
    assert metrics == {"return": 2.0, "failure": 0.0, "length": 2.0}


def test_one_force_step_from_rest_by_hand() -> None:
    # F = 0.5 x 10 N; total mass 1.1 kg, m l = 0.05: temp = F / 1.1 = 4.5454...;
    # theta'' = -temp / (0.5 (4/3 - 0.1/1.1)) = -7.31707...; x'' = temp - 0.05 theta'' / 1.1
    # = 4.87804...; after 0.02 s: x_dot = 0.0975609..., theta_dot = -0.146341... (x, theta 0).
    env = DriftCartPoleEnv(continuous=True)
    env.reset(seed=0)
    env.state = (0.0, 0.0, 0.0, 0.0)
    _, reward, terminated, _, info = env.step(np.array([0.5], np.float32))
    temp = 5.0 / 1.1
    theta_acc = -temp / (0.5 * (4.0 / 3.0 - 0.1 / 1.1))
    x_acc = temp - 0.05 * theta_acc / 1.1
    assert reward == 1.0 and not terminated
    assert env.state == pytest.approx((0.0, 0.02 * x_acc, 0.0, 0.02 * theta_acc), rel=1e-12)
    assert info["features"]["angular_velocity"] == pytest.approx(-0.1463414634, rel=1e-9)


@pytest.mark.parametrize(
    "state",
    [
        (0.0, 0.0, 0.2, 1.0),  # theta 0.2 + 0.02 x 1 = 0.22 > 0.20944
        (0.0, 0.0, -0.2, -1.0),  # the other side
        (2.39, 1.0, 0.0, 0.0),  # x 2.39 + 0.02 x 1 = 2.41 > 2.4
    ],
)
def test_leaving_the_limits_ends_the_episode_with_no_reward(state: tuple) -> None:
    env = DriftCartPoleEnv(max_steps=500)
    env.reset(seed=0)
    env.state = state
    _, reward, terminated, truncated, info = env.step(1)
    assert (reward, terminated, truncated) == (0.0, True, False)
    metrics = info["metrics"]
    assert math.isnan(metrics.pop("recovery_steps"))
    assert metrics == {"return": 0.0, "failure": 1.0, "length": 1.0}


def test_a_falling_pole_returns_one_less_than_its_length() -> None:
    env = DriftCartPoleEnv()
    env.reset(seed=0)
    rewards = []
    for _ in range(100):
        _, reward, terminated, _, info = env.step(1)
        rewards.append(reward)
        if terminated:
            break
    n = len(rewards)
    assert rewards == [1.0] * (n - 1) + [0.0]
    assert info["metrics"]["return"] == n - 1 and info["metrics"]["length"] == n

"""LaneKeep: the bicycle model's straight-road behaviour and its friction drift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fuzzc.agents.envs.steering import LaneKeepEnv


def straight(env: LaneKeepEnv) -> None:
    env._road = ((0.0, 1.0, 0.0), (0.0, 1.0, 0.0))
    env._curvature = env.curvature(env.distance)


def test_no_steering_on_a_straight_road_stays_put() -> None:
    env = LaneKeepEnv()
    env.reset(seed=0)
    straight(env)
    env.state = (0.0, 0.0, 0.0, 0.0)
    for _ in range(50):
        _, reward, terminated, _, _ = env.step(np.zeros(1, dtype=np.float32))
    assert not terminated and reward == pytest.approx(1.0)
    assert env.state == (0.0, 0.0, 0.0, 0.0)


def test_steering_left_moves_the_car_left() -> None:
    env = LaneKeepEnv()
    env.reset(seed=0)
    straight(env)
    env.state = (0.0, 0.0, 0.0, 0.0)
    for _ in range(10):
        env.step(np.array([0.5], dtype=np.float32))
    e_y, e_psi, _, yaw_rate = env.state
    assert e_y > 0 and e_psi > 0 and yaw_rate > 0


def test_friction_drifts_and_ice_patch_follows_the_gust() -> None:
    env = LaneKeepEnv(
        shift={"kind": "both", "drift_start": 0, "drift_steps": 5, "abrupt_steps": (5,)}
    )
    env.reset(seed=0)
    for _ in range(5):
        _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
    assert info["shift_event"] == "gust_and_ice"
    assert env.front_friction == pytest.approx(0.4 * 0.7)
    assert env.rear_friction == pytest.approx(0.55 * 0.7)


def test_tyre_force_saturates_at_the_friction_limit() -> None:
    env = LaneKeepEnv()
    small = env._tyre(80_000.0, 1.0, 6000.0, 0.001)
    large = env._tyre(80_000.0, 1.0, 6000.0, 0.5)
    assert small == pytest.approx(80.0, rel=1e-3)  # linear region: C * alpha
    assert large == pytest.approx(6000.0, rel=1e-3)  # saturated: mu * Fz


# ------------------------------------------------- reward, termination and metrics, pinned
# Reward = 1 - min((e_y / 2)^2, 1) while on the road, 0 on the step that leaves it (|e_y| > 2 m).


@pytest.mark.parametrize(("offset", "reward"), [(1.0, 0.75), (-1.5, 0.4375), (0.0, 1.0)])
def test_a_car_parallel_to_a_straight_road_earns_by_its_offset(
    offset: float, reward: float
) -> None:
    # Parallel (e_psi 0), no lateral motion, no steering: no slip, no tyre force, so e_y stays
    # put; reward 1 - (1/2)^2 = 0.75, 1 - (1.5/2)^2 = 0.4375, 1 on the centre line.
    env = LaneKeepEnv(max_steps=3)
    env.reset(seed=0)
    straight(env)
    env.state = (offset, 0.0, 0.0, 0.0)
    outcomes = []
    for _ in range(3):
        _, r, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        outcomes.append((r, terminated, truncated))
    assert outcomes == [(reward, False, False), (reward, False, False), (reward, False, True)]
    metrics = info["metrics"]
    assert math.isnan(metrics.pop("recovery_steps"))
    assert metrics == {
        "return": 3 * reward,
        "failure": 0.0,
        "mean_abs_offset": abs(offset),
        "length": 3.0,
    }


def test_leaving_the_road_ends_the_episode_with_no_reward() -> None:
    # e_y' = v_y cos(e_psi) + v_x sin(e_psi) = 1 m/s: 1.99 + 0.05 = 2.04 m > 2 m after one step.
    env = LaneKeepEnv()
    env.reset(seed=0)
    straight(env)
    env.state = (1.99, 0.0, 1.0, 0.0)
    _, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
    assert (reward, terminated, truncated) == (0.0, True, False)
    assert env.state[0] == pytest.approx(2.04)
    metrics = info["metrics"]
    assert math.isnan(metrics.pop("recovery_steps"))
    assert metrics == pytest.approx(
        {"return": 0.0, "failure": 1.0, "mean_abs_offset": 2.04, "length": 1.0}
    )


def test_heading_error_moves_the_car_sideways_at_speed_times_its_sine() -> None:
    # e_psi = 0.01 at 20 m/s: e_y' = 20 sin(0.01) = 0.199997 m/s, e_y = 0.00999983 after 0.05 s;
    # reward 1 - (e_y / 2)^2.
    env = LaneKeepEnv()
    env.reset(seed=0)
    straight(env)
    env.state = (0.0, 0.01, 0.0, 0.0)
    _, reward, _, _, _ = env.step(np.zeros(1, np.float32))
    e_y = 0.05 * 20.0 * math.sin(0.01)
    assert env.state[0] == pytest.approx(e_y, rel=1e-12)
    assert reward == pytest.approx(1.0 - (e_y / 2.0) ** 2, rel=1e-12)


def test_gust_and_ice_are_sized_apart() -> None:
    shift = {"kind": "abrupt", "abrupt_steps": (5,), "abrupt_scale": 1.0}
    lateral = {}
    for gust, ice in ((1.0, 0.3), (2.5, 0.1)):
        env = LaneKeepEnv(shift=shift, gust=gust, ice=ice)
        env.reset(seed=0)
        for _ in range(5):
            _, _, _, _, info = env.step(np.zeros(1, dtype=np.float32))
        assert info["shift_event"] == "gust_and_ice"
        assert env.front_friction == pytest.approx(1.0 - ice)
        lateral[gust] = env.state[2]
    # Same episode up to the event, so the lateral velocities differ by the gusts' difference.
    assert lateral[2.5] - lateral[1.0] == pytest.approx(1.5)


def test_default_gust_and_ice_are_the_old_event() -> None:
    shift = {"kind": "abrupt", "abrupt_steps": (3,), "abrupt_scale": 2.0}
    states = []
    for kwargs in ({}, {"gust": 1.0, "ice": 0.3}):
        env = LaneKeepEnv(shift=shift, **kwargs)
        env.reset(seed=1)
        for _ in range(3):
            env.step(np.zeros(1, dtype=np.float32))
        states.append((env.state, env.front_friction))
    assert states[0] == states[1]
    assert states[0][1] == pytest.approx(1.0 - 0.3 * 2.0)
    with pytest.raises(ValueError, match="ice"):
        LaneKeepEnv(ice=1.0)

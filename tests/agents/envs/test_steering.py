"""LaneKeep: the bicycle model's straight-road behaviour and its friction drift."""

from __future__ import annotations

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

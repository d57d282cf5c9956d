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
    assert frame.dtype == np.uint8 and frame.shape == (150, 600, 3)  # highway-env's screen
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 3  # road, lanes and vehicles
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


def test_highway_reward_metrics_and_features_on_scripted_steps() -> None:
    """What the wrapper computes: highway-env's reward passed through, the episode's metrics and
    the features read off the ego vehicle and the vehicle ahead, worked out by hand."""
    env = gym.make("fuzzc/Highway-v0", config={"duration": 3})
    wrapper = env.unwrapped
    env.reset(seed=0)
    ego = wrapper.sim.vehicle
    # Seed 0 puts the ego in the rightmost of 3 lanes at 25 m/s, and a zero action holds the speed.
    # highway-env's reward: 0.1 x lane 2/2 + 0.4 x (25 - 20) / (30 - 20) = 0.3, mapped from
    # [collision -1, 0.4 + 0.1] to [0, 1]: (0.3 + 1) / 1.5 = 0.8667, times on_road 1.
    assert ego.lane_index[2] == 2 and ego.speed == 25.0
    rewards, speeds = [], []
    for _ in range(3):
        _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        rewards.append(reward)
        speeds.append(info["features"]["speed"])
    assert rewards == pytest.approx([1.3 / 1.5] * 3, rel=1e-12)
    assert speeds == [25.0] * 3 and not terminated and truncated  # duration 3 s at 1 step/s
    assert info["metrics"] == pytest.approx(
        {"return": 3 * 1.3 / 1.5, "crash": 0.0, "mean_speed": 25.0, "length": 3.0}, rel=1e-12
    )

    # The vehicle ahead, put 20 m ahead (centre to centre) at 20 m/s: bumper to bumper 20 - 5 =
    # 15 m, closing at 5 m/s.
    env.reset(seed=0)
    ego, front = wrapper.sim.vehicle, wrapper._front_vehicle()
    front.position = ego.position + np.array([20.0, 0.0])
    front.speed = 20.0
    features = wrapper._info("")["features"]
    assert features["front_gap"] == pytest.approx(15.0)
    assert features["relative_speed"] == pytest.approx(-5.0)

    # ... and stopped 8 m ahead: the ego (25 m/s) runs into it within the step, which ends the
    # episode as a crash; highway-env's reward then counts the collision (-1).
    front.position = ego.position + np.array([8.0, 0.0])
    front.speed = front.target_speed = 0.0
    action = np.zeros(2, np.float32)
    _, reward, terminated, _, info = env.step(action)
    assert terminated and info["crashed"]
    parts = wrapper.sim._rewards(action)
    assert parts["collision_reward"] == 1.0
    raw = -1.0 * 1.0 + 0.1 * parts["right_lane_reward"] + 0.4 * parts["high_speed_reward"]
    assert reward == pytest.approx((raw + 1.0) / 1.5 * parts["on_road_reward"], rel=1e-12)
    assert info["metrics"] == pytest.approx(
        {"return": reward, "crash": 1.0, "mean_speed": ego.speed, "length": 1.0}, rel=1e-12
    )
    env.close()

"""DynamicNav: reaching the goal, colliding, the moving goal and the sensors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fuzzc.agents.envs.navigation import DynamicNavEnv


def steer_to_goal(info: dict) -> np.ndarray:
    heading = info["features"]["heading_error"]
    return np.array([1.0 if abs(heading) < 0.5 else -0.5, np.clip(2 * heading, -1, 1)])


def test_a_goal_seeking_policy_succeeds_without_obstacles() -> None:
    env = DynamicNavEnv(n_obstacles=0)
    successes = 0
    for seed in range(5):
        _, info = env.reset(seed=seed)
        for _ in range(env.max_steps):
            _, _, terminated, truncated, info = env.step(steer_to_goal(info))
            if terminated or truncated:
                break
        successes += info["metrics"]["success"]
        if info["metrics"]["success"]:
            assert 0 < info["metrics"]["time_to_goal_s"] < 30
    assert successes == 5


def test_driving_into_an_obstacle_is_a_collision() -> None:
    env = DynamicNavEnv(n_obstacles=1)
    env.reset(seed=0)
    x, y = env.position
    env.obstacles[0] = (x + 1.5 * math.cos(env.heading), y + 1.5 * math.sin(env.heading))
    env.radii[0] = 0.5
    env._refresh_obstacles()
    for _ in range(100):
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0]))
        if terminated or truncated:
            break
    assert info["collision"] and info["metrics"]["collision"] == 1.0
    assert info["metrics"]["success"] == 0.0 and math.isnan(info["metrics"]["time_to_goal_s"])


def test_ray_facing_an_obstacle_reads_its_surface_distance() -> None:
    env = DynamicNavEnv(n_obstacles=1, n_rays=8)
    env.reset(seed=0)
    env.position, env.heading = (5.0, 5.0), 0.0
    env.obstacles[0], env.radii[0] = (7.0, 5.0), 0.5
    env._refresh_obstacles()
    env._sense()
    forward = env._ranges[4]  # rays start at -pi; index 4 points straight ahead
    assert forward == np.float64(1.5)
    assert env._nearest_bearing == 0.0
    assert abs(env._nearest_gap - (2.0 - 0.5 - env.vehicle_radius)) < 1e-12
    assert abs(env._ranges[0] - 5.0) < 1e-12  # backwards: the wall is 5 m away


def test_drifting_goal_moves_and_jump_relocates_it() -> None:
    env = DynamicNavEnv(
        shift={"kind": "both", "drift_start": 0, "drift_steps": 1, "abrupt_steps": (20,)}
    )
    env.reset(seed=0)
    start = env.goal
    for _ in range(10):
        env.step(np.zeros(2))
    assert 0.2 < math.dist(start, env.goal) <= 0.3 + 1e-9  # 10 steps at 0.3 m/s
    before = env.goal
    for _ in range(10):
        _, _, _, _, info = env.step(np.zeros(2))
    assert info["shift_event"] == "goal_jump"
    assert math.dist(before, env.goal) > 0.1


def brute_force_ranges(env: DynamicNavEnv) -> np.ndarray:
    """Every ray against every active obstacle and the walls, with numpy."""
    angles = env.heading + np.linspace(-np.pi, np.pi, len(env._ranges), endpoint=False)
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    pos = np.array(env.position)
    with np.errstate(divide="ignore", invalid="ignore"):
        walls = np.where(dirs > 0, (env.arena - pos) / dirs, -pos / dirs)
    ranges = np.minimum(np.nanmin(np.where(np.abs(dirs) > 1e-12, walls, np.inf), 1), 5.0)
    for (x, y), r, on in zip(env.obstacles, env.radii, env.active, strict=True):
        if not on:
            continue
        rel = np.array([x, y]) - pos
        along = dirs @ rel
        half_chord2 = r * r - (rel @ rel - along**2)
        hit = (along > 0) & (half_chord2 >= 0)
        t = np.where(hit, np.maximum(along - np.sqrt(np.abs(half_chord2)), 0), np.inf)
        ranges = np.minimum(ranges, t)
    return ranges


def test_ray_casting_agrees_with_brute_force_on_random_scenes() -> None:
    env = DynamicNavEnv(n_rays=16, n_obstacles=6)
    rng = np.random.default_rng(0)
    for seed in range(200):
        env.reset(seed=seed)
        env.position = tuple(rng.uniform(0.3, 9.7, size=2))
        env.heading = float(rng.uniform(-np.pi, np.pi))
        env._sense()
        np.testing.assert_allclose(env._ranges, brute_force_ranges(env), atol=1e-9)


# ------------------------------------------------- reward, termination and metrics, pinned
# Scripted trajectories from a placed state; every expected value below is worked out by hand
# from the model (dt 0.1 s, acceleration 1 m/s^2, reward = progress - 0.01 +- 10).


def place(
    env: DynamicNavEnv,
    position: tuple[float, float],
    goal: tuple[float, float],
    obstacles: tuple[tuple[float, float, float], ...] = (),
) -> None:
    """Vehicle at rest at `position` heading along +x; the obstacles (x, y, radius) given."""
    env.position, env.heading, env.speed, env.turn_rate = position, 0.0, 0.0, 0.0
    env.goal = goal
    env.active[:] = False
    for i, (x, y, radius) in enumerate(obstacles):
        env.obstacles[i], env.radii[i], env.active[i] = (x, y), radius, True
    env._refresh_obstacles()
    env._distance = env._goal_distance()
    env._sense()


def drive(env: DynamicNavEnv, actions: list[tuple[float, float]]) -> tuple[list[float], dict]:
    rewards = []
    for action in actions:
        _, reward, terminated, truncated, info = env.step(np.array(action))
        rewards.append(reward)
        if terminated or truncated:
            break
    return rewards, info


def test_full_throttle_to_a_goal_ahead_succeeds_on_the_third_step() -> None:
    # Speeds 0.1, 0.2, 0.3 m/s put x at 5.01, 5.03, 5.06: distances to the goal at x = 5.45 are
    # 0.44, 0.42, 0.39 (< 0.4: success on step 3). Rewards: 0.01 - 0.01 = 0, 0.02 - 0.01 = 0.01,
    # 0.03 - 0.01 + 10 = 10.02; return 10.03; time to goal 3 x 0.1 s.
    env = DynamicNavEnv(n_obstacles=0)
    env.reset(seed=0)
    place(env, (5.0, 5.0), (5.45, 5.0))
    rewards, info = drive(env, [(1.0, 0.0)] * 5)
    assert rewards == pytest.approx([0.0, 0.01, 10.02], abs=1e-12)
    assert info["success"] and not info["collision"]
    assert info["metrics"] == pytest.approx(
        {"return": 10.03, "success": 1.0, "collision": 0.0, "time_to_goal_s": 0.3, "length": 3.0}
    )


def test_driving_into_an_obstacle_costs_ten_and_ends_the_episode() -> None:
    # Obstacle of radius 0.3 at x = 5.62, vehicle radius 0.2: the gap is 0.12 - x travelled. x after
    # steps 1-5: 5.01, 5.03, 5.06, 5.10, 5.15: gaps 0.11, 0.09, 0.06, 0.02, -0.03 (collision on
    # step 5). The goal lies behind (x = 1), so each step's progress is minus the step's length:
    # rewards -0.02, -0.03, -0.04, -0.05, -0.06 - 10; return -0.20 - 10.
    env = DynamicNavEnv(n_obstacles=1)
    env.reset(seed=0)
    place(env, (5.0, 5.0), (1.0, 5.0), obstacles=((5.62, 5.0, 0.3),))
    rewards, info = drive(env, [(1.0, 0.0)] * 10)
    assert rewards == pytest.approx([-0.02, -0.03, -0.04, -0.05, -10.06], abs=1e-12)
    assert info["collision"] and not info["success"]
    metrics = info["metrics"]
    assert math.isnan(metrics.pop("time_to_goal_s"))
    assert metrics == pytest.approx(
        {"return": -10.2, "success": 0.0, "collision": 1.0, "length": 5.0}
    )


def test_standing_still_until_the_time_limit_costs_a_hundredth_per_step() -> None:
    env = DynamicNavEnv(n_obstacles=0, max_steps=3)
    env.reset(seed=0)
    place(env, (2.0, 2.0), (8.0, 8.0))
    outcomes = []
    for _ in range(3):
        _, reward, terminated, truncated, info = env.step(np.zeros(2))
        outcomes.append((reward, terminated, truncated))
    assert outcomes == [(-0.01, False, False), (-0.01, False, False), (-0.01, False, True)]
    assert info["features"]["goal_distance"] == pytest.approx(6.0 * math.sqrt(2))
    metrics = info["metrics"]
    assert math.isnan(metrics.pop("time_to_goal_s"))
    assert metrics == pytest.approx(
        {"return": -0.03, "success": 0.0, "collision": 0.0, "length": 3}
    )


@pytest.mark.parametrize("n_obstacles", [0, 1, 5])
def test_a_goal_jump_neither_rewards_nor_penalises_standing_still(n_obstacles: int) -> None:
    # Before the fix the progress term counted the goal's own jump (-4.7 to +1.7 on that step),
    # and with no obstacles the jump raised ValueError (a choice among no obstacles).
    env = DynamicNavEnv(n_obstacles=n_obstacles, shift={"kind": "abrupt", "abrupt_steps": (2,)})
    for seed in range(10):
        env.reset(seed=seed)
        goal = env.goal
        rewards, events = [], []
        for _ in range(3):
            _, reward, terminated, _, info = env.step(np.zeros(2))
            rewards.append(reward)
            events.append(info["shift_event"])
            assert not terminated
        assert events == ["", "goal_jump", ""]
        assert math.dist(goal, env.goal) > 0.0
        assert rewards == pytest.approx([-0.01] * 3, abs=1e-12)
        assert int(env.active.sum()) == n_obstacles


def test_a_drifting_goal_neither_rewards_nor_penalises_standing_still() -> None:
    env = DynamicNavEnv(shift={"kind": "drift", "drift_start": 0, "drift_steps": 1})
    env.reset(seed=0)
    goal = env.goal
    rewards, _ = drive(env, [(0.0, 0.0)] * 5)
    assert math.dist(goal, env.goal) == pytest.approx(5 * 0.3 * 0.1)
    assert rewards == pytest.approx([-0.01] * 5, abs=1e-12)

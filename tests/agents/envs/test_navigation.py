"""DynamicNav: reaching the goal, colliding, the moving goal and the sensors."""

from __future__ import annotations

import math

import numpy as np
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

"""Dynamic 2D navigation: reach a goal that moves, among obstacles that come and go.

The vehicle is a unicycle with limited acceleration and turn rate in a walled 10 m x 10 m
arena (time step 0.1 s, 30 s per episode). Observation: the goal's position in the vehicle's
frame, speed, turn rate and `n_rays` range readings (obstacles and walls, up to `sensor_range`).
An episode ends with success (within `goal_radius` of the goal), a collision (touching an
active obstacle) or the time limit. Reward per step: the vehicle's progress towards where the
goal is now (metres), -0.01, +10 on success and -10 on a collision.

Shifts: the drift makes the goal wander at up to 0.3 m/s (times `drift_scale`), bouncing off the
walls; an abrupt event moves the goal to a new random place, switches one obstacle off and
another on (never on top of the vehicle or the goal).
Metrics: return, success, collision, time_to_goal_s (NaN without success), length.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from fuzzc.agents.envs.base import ShiftingEnv
from fuzzc.agents.envs.drawing import Canvas
from fuzzc.agents.envs.shifts import ShiftSchedule, ShiftSpec

ENV_ID = "fuzzc/DynamicNav-v0"
DEFAULT_SHIFT = ShiftSchedule(drift_start=10, drift_steps=50, abrupt_steps=(40,))


def wrap_angle(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class DynamicNavEnv(ShiftingEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        shift: ShiftSpec = "none",
        max_steps: int = 300,
        render_mode: str | None = None,
        arena: float = 10.0,
        n_obstacles: int = 5,
        n_rays: int = 8,
        sensor_range: float = 5.0,
        max_speed: float = 1.5,
        max_accel: float = 1.0,
        max_turn_rate: float = 2.0,
        goal_radius: float = 0.4,
        vehicle_radius: float = 0.2,
    ) -> None:
        self._init_shifting(ENV_ID, shift, DEFAULT_SHIFT, render_mode, max_steps)
        self.arena = arena
        self.n_obstacles = n_obstacles
        self.sensor_range = sensor_range
        self.max_speed = max_speed
        self.max_accel = max_accel
        self.max_turn_rate = max_turn_rate
        self.goal_radius = goal_radius
        self.vehicle_radius = vehicle_radius
        self.dt = 0.1
        self.goal_max_speed = 0.3

        self._ray_dirs = [
            (math.cos(a), math.sin(a))
            for a in np.linspace(-math.pi, math.pi, n_rays, endpoint=False)
        ]
        self._ranges = [sensor_range] * n_rays
        self._active_obstacles: list[tuple[float, float, float]] = []
        reach = arena * math.sqrt(2)
        low = np.array([-reach, -reach, 0.0, -max_turn_rate] + [0.0] * n_rays, dtype=np.float32)
        high = np.array(
            [reach, reach, max_speed, max_turn_rate] + [sensor_range] * n_rays, dtype=np.float32
        )
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

        self.obstacles = np.zeros((n_obstacles, 2))
        self.radii = np.zeros(n_obstacles)
        self.active = np.ones(n_obstacles, dtype=bool)
        # Plain floats for the moving parts: the step is dominated by per-call overheads.
        self.position = (0.0, 0.0)
        self.goal = (0.0, 0.0)
        self.goal_velocity = (0.0, 0.0)
        self.heading = 0.0
        self.speed = 0.0
        self.turn_rate = 0.0

    # ------------------------------------------------------------------------------- episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        rng = self.np_random
        self.clock.reset()
        margin = 1.0
        self.position = tuple(float(v) for v in rng.uniform(margin, self.arena - margin, size=2))
        self.heading = float(rng.uniform(-math.pi, math.pi))
        self.speed = 0.0
        self.turn_rate = 0.0
        self.active = np.zeros(self.n_obstacles, dtype=bool)  # forget the last episode's layout
        self._active_obstacles = []
        self.goal = self._free_point(away_from=(self.position,), clearance=4.0)
        angle = rng.uniform(-math.pi, math.pi)
        self.goal_velocity = (math.cos(angle), math.sin(angle))
        self.radii = rng.uniform(0.3, 0.7, size=self.n_obstacles)
        for i, radius in enumerate(self.radii.tolist()):  # each clear of those already placed
            x, y = self._free_point(away_from=(self.position, self.goal), clearance=1.0 + radius)
            self.obstacles[i] = (x, y)
            self.active[i] = True
            self._active_obstacles.append((x, y, radius))
        self._steps = 0
        self._return = 0.0
        self._distance = self._goal_distance()
        self._drift_level = self.clock.drift_level()
        self._sense()
        return self._observation(), self._info("")

    def _free_point(
        self, away_from: tuple[tuple[float, float], ...], clearance: float
    ) -> tuple[float, float]:
        """A random point at least `clearance` from the given points and active obstacles.

        Candidates are drawn in one batch (fewer generator calls); after 64 misses the last one
        is taken, which only happens in arenas too crowded for the clearance asked.
        """
        candidates = self.np_random.uniform(0.7, self.arena - 0.7, size=(64, 2)).tolist()
        blockers = [(x, y, 0.0) for x, y in away_from] + self._active_obstacles
        for x, y in candidates:
            if all(math.hypot(x - bx, y - by) - br > clearance for bx, by, br in blockers):
                break
        return x, y

    # ---------------------------------------------------------------------------------- step
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        values = action.tolist() if isinstance(action, np.ndarray) else list(action)
        accel_cmd = min(max(float(values[0]), -1.0), 1.0)
        turn_cmd = min(max(float(values[1]), -1.0), 1.0)
        dt = self.dt
        self.turn_rate = turn_cmd * self.max_turn_rate
        self.speed = min(max(self.speed + accel_cmd * self.max_accel * dt, 0.0), self.max_speed)
        self.heading = wrap_angle(self.heading + self.turn_rate * dt)
        x = self.position[0] + self.speed * math.cos(self.heading) * dt
        y = self.position[1] + self.speed * math.sin(self.heading) * dt
        low, high = self.vehicle_radius, self.arena - self.vehicle_radius
        if not (low <= x <= high and low <= y <= high):  # a wall stops the vehicle
            x, y = min(max(x, low), high), min(max(y, low), high)
            self.speed = 0.0
        previous = self.position
        self.position = (x, y)

        self.clock.tick()
        self._steps += 1
        event = ""
        level = self._drift_level = self.clock.drift_level()
        if level > 0.0:
            self._move_goal(level * self.schedule.drift_scale * self.goal_max_speed)
        if self.clock.abrupt_now():
            event = "goal_jump"
            self._abrupt_event()

        self._sense()
        distance = self._goal_distance()
        success = distance < self.goal_radius
        collision = self._nearest_gap < 0.0
        # Progress is the vehicle's own move towards where the goal is now: a goal that drifts or
        # jumps neither rewards nor penalises an agent that did not move.
        before = math.hypot(self.goal[0] - previous[0], self.goal[1] - previous[1])
        reward = (before - distance) - 0.01 + (10.0 if success else 0.0)
        reward -= 10.0 if collision else 0.0
        self._distance = distance
        self._return += reward
        terminated = success or collision
        truncated = not terminated and self._steps >= self.max_steps
        info = self._info(event)
        info["success"] = success
        info["collision"] = collision
        if terminated or truncated:
            info["metrics"] = {
                "return": self._return,
                "success": float(success),
                "collision": float(collision),
                "time_to_goal_s": self._steps * dt if success else float("nan"),
                "length": float(self._steps),
            }
        return self._observation(), reward, terminated, truncated, info

    def _move_goal(self, speed: float) -> None:
        goal, velocity = list(self.goal), list(self.goal_velocity)
        for axis in range(2):
            goal[axis] += velocity[axis] * speed * self.dt
            if not 0.7 <= goal[axis] <= self.arena - 0.7:  # bounce off the walls
                velocity[axis] = -velocity[axis]
                goal[axis] = min(max(goal[axis], 0.7), self.arena - 0.7)
        self.goal = (goal[0], goal[1])
        self.goal_velocity = (velocity[0], velocity[1])

    def _abrupt_event(self) -> None:
        rng = self.np_random
        self.goal = self._free_point(away_from=(self.position,), clearance=3.0)
        if self.n_obstacles == 0:  # only the goal can jump
            return
        on = np.flatnonzero(self.active)
        if on.size:
            self.active[rng.choice(on)] = False
            self._refresh_obstacles()
        off = np.flatnonzero(~self.active)
        chosen = int(rng.choice(off))
        self.obstacles[chosen] = self._free_point(
            away_from=(self.position, self.goal), clearance=1.0 + self.radii[chosen]
        )
        self.active[chosen] = True
        self._refresh_obstacles()

    # ------------------------------------------------------------------------------- sensing
    def _goal_distance(self) -> float:
        return math.hypot(self.goal[0] - self.position[0], self.goal[1] - self.position[1])

    def _sense(self) -> None:
        """Range readings along each ray and the nearest active obstacle (gap and bearing).

        Plain Python floats: with 8 rays and a handful of obstacles this is several times faster
        than numpy, whose per-call overhead dominates arrays this small.
        """
        sqrt = math.sqrt
        px, py = self.position
        heading, vehicle_radius = self.heading, self.vehicle_radius
        cos_h, sin_h = math.cos(heading), math.sin(heading)
        size, reach = self.arena, self.sensor_range
        gap, bearing = reach, 0.0
        visible = []  # (dx, dy, squared distance - squared radius) of obstacles within reach
        for x, y, r in self._active_obstacles:
            rx, ry = x - px, y - py
            centre = math.hypot(rx, ry)
            if centre - r < reach:
                visible.append((rx, ry, centre * centre - r * r))
            g = centre - r - vehicle_radius
            if g < gap:
                gap, bearing = g, wrap_angle(math.atan2(ry, rx) - heading)
        self._nearest_gap = gap
        self._nearest_bearing = bearing
        ranges = self._ranges
        for i, (ca, sa) in enumerate(self._ray_dirs):
            dx, dy = ca * cos_h - sa * sin_h, sa * cos_h + ca * sin_h
            t = reach
            if dx > 1e-12:
                w = (size - px) / dx
            elif dx < -1e-12:
                w = -px / dx
            else:
                w = reach
            if w < t:
                t = w
            if dy > 1e-12:
                w = (size - py) / dy
            elif dy < -1e-12:
                w = -py / dy
            else:
                w = reach
            if w < t:
                t = w
            for rx, ry, power in visible:  # power: squared tangent length from the vehicle
                along = dx * rx + dy * ry
                if along > 0.0:
                    half_chord2 = along * along - power
                    if half_chord2 >= 0.0:
                        w = along - sqrt(half_chord2)
                        if w < t:
                            t = w if w > 0.0 else 0.0
            ranges[i] = t

    def _refresh_obstacles(self) -> None:
        self._active_obstacles = [
            (float(x), float(y), float(r))
            for (x, y), r, on in zip(self.obstacles, self.radii, self.active, strict=True)
            if on
        ]

    def _observation(self) -> np.ndarray:
        dx, dy = self.goal[0] - self.position[0], self.goal[1] - self.position[1]
        cos, sin = math.cos(self.heading), math.sin(self.heading)
        return np.array(
            [cos * dx + sin * dy, -sin * dx + cos * dy, self.speed, self.turn_rate, *self._ranges],
            dtype=np.float32,
        )

    def _info(self, event: str) -> dict[str, Any]:
        dx, dy = self.goal[0] - self.position[0], self.goal[1] - self.position[1]
        return {
            "features": {
                "goal_distance": self._distance,
                "heading_error": wrap_angle(math.atan2(dy, dx) - self.heading),
                "obstacle_distance": min(max(self._nearest_gap, 0.0), self.sensor_range),
                "obstacle_bearing": self._nearest_bearing,
                "speed": self.speed,
            },
            "drift_level": self._drift_level,
            "shift_event": event,
        }

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        canvas = Canvas(400, 400, scale=400 / self.arena, background=(245, 245, 245))
        for (x, y), radius, on in zip(self.obstacles, self.radii, self.active, strict=True):
            if on:
                canvas.circle(x, y, radius, (90, 90, 90))
        canvas.circle(self.goal[0], self.goal[1], self.goal_radius, (60, 180, 75))
        x, y = self.position
        canvas.circle(x, y, self.vehicle_radius, (0, 90, 200))
        tip = (x + 0.4 * math.cos(self.heading), y + 0.4 * math.sin(self.heading))
        canvas.line(x, y, tip[0], tip[1], 0.06, (200, 30, 30))
        return canvas.image

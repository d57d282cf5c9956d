"""highway-env's `highway-fast-v0` with continuous actions and named features for fuzzy rules.

highway-env (and pygame, for rendering) is imported only when this environment is made. The
ego vehicle takes [acceleration, steering] in [-1, 1]^2 (highway-env's ContinuousAction); the
observation is highway-env's Kinematics table (5 vehicles x presence, x, y, vx, vy).

Shifts: the drift slows the other vehicles' target speeds by up to 30% (times `drift_scale`),
a thickening rush hour; an abrupt event makes the vehicle ahead brake to 40% of its speed
(scaled by `abrupt_scale`). The other vehicles' desired speeds are restored at every reset.
Metrics: return, crash, mean_speed (m/s), length. highway-env runs at tens of steps per
second here, so give it small budgets.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fuzzc.agents.envs.base import ShiftingEnv
from fuzzc.agents.envs.shifts import ShiftSchedule, ShiftSpec

ENV_ID = "fuzzc/Highway-v0"
DEFAULT_SHIFT = ShiftSchedule(drift_start=5, drift_steps=20, abrupt_steps=(15,))
MAX_GAP = 100.0  # m: what "no vehicle ahead" reads as


class HighwayEnv(ShiftingEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        shift: ShiftSpec = "none",
        render_mode: str | None = None,
        config: dict[str, Any] | None = None,
    ) -> None:
        import highway_env  # noqa: F401  (registers highway-fast-v0)

        self._init_shifting(ENV_ID, shift, DEFAULT_SHIFT, render_mode)
        settings = {"action": {"type": "ContinuousAction"}, **(config or {})}
        self._env = gym.make("highway-fast-v0", config=settings, render_mode=render_mode)
        inner = self._env.observation_space
        observation = self.sim.config["observation"]
        clipped = observation.get("normalize", True) and observation.get("clip", True)
        if observation.get("type") == "Kinematics" and clipped:
            # Kinematics clips its normalised features to [-1, 1] but declares an unbounded Box.
            self.observation_space = spaces.Box(-1.0, 1.0, shape=inner.shape, dtype=np.float32)
        else:
            self.observation_space = inner
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._nominal_speeds: dict[int, float] = {}

    @property
    def sim(self) -> Any:
        """highway-env's own environment (road, vehicles, config)."""
        return self._env.unwrapped

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None:  # keep highway-env's traffic reproducible from our generator
            seed = int(self.np_random.integers(2**31 - 1))
        obs, _ = self._env.reset(seed=seed, options=options)
        self.clock.reset()
        self._nominal_speeds = {
            id(v): v.target_speed for v in self._others() if hasattr(v, "target_speed")
        }
        self._steps = 0
        self._return = 0.0
        self._speed_sum = 0.0
        return obs.astype(np.float32), self._info("")

    def _others(self) -> list[Any]:
        return [v for v in self.sim.road.vehicles if v is not self.sim.vehicle]

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float32).reshape(2), -1.0, 1.0)
        obs, reward, terminated, truncated, inner = self._env.step(action)
        self.clock.tick()
        self._steps += 1
        event = ""
        level = self.clock.drift_level()
        if level > 0.0:
            factor = 1.0 - 0.3 * min(level * self.schedule.drift_scale, 1.0)
            for v in self._others():
                if id(v) in self._nominal_speeds:
                    v.target_speed = self._nominal_speeds[id(v)] * factor
        if self.clock.abrupt_now():
            front = self._front_vehicle()
            if front is not None and hasattr(front, "target_speed"):
                event = "front_brakes"
                front.target_speed = front.speed * max(1.0 - 0.6 * self.schedule.abrupt_scale, 0.0)
                self._nominal_speeds.pop(id(front), None)  # the drift no longer overrides it
        crashed = bool(inner.get("crashed", self.sim.vehicle.crashed))
        self._return += float(reward)
        self._speed_sum += float(self.sim.vehicle.speed)
        info = self._info(event)
        info["crashed"] = crashed
        if terminated or truncated:
            info["metrics"] = {
                "return": self._return,
                "crash": float(crashed),
                "mean_speed": self._speed_sum / self._steps,
                "length": float(self._steps),
            }
        return obs.astype(np.float32), float(reward), bool(terminated), bool(truncated), info

    def _front_vehicle(self) -> Any:
        ego = self.sim.vehicle
        front, _ = self.sim.road.neighbour_vehicles(ego, ego.lane_index)
        return front

    def _info(self, event: str) -> dict[str, Any]:
        ego = self.sim.vehicle
        front = self._front_vehicle()
        lane = self.sim.road.network.get_lane(ego.lane_index)
        longitudinal, lateral = lane.local_coordinates(ego.position)
        heading = (ego.heading - lane.heading_at(longitudinal) + math.pi) % (2 * math.pi) - math.pi
        if front is None:
            gap, relative = MAX_GAP, 0.0
        else:
            bumpers = ego.lane_distance_to(front) - (ego.LENGTH + front.LENGTH) / 2
            gap = min(max(bumpers, 0.0), MAX_GAP)  # bumper to bumper; 0 when they touch
            relative = float(front.speed - ego.speed)
        return {
            "features": {
                "front_gap": float(gap),
                "relative_speed": relative,
                "lane_offset": float(lateral),
                "heading": float(heading),
                "speed": float(ego.speed),
            },
            "drift_level": self.clock.drift_level(),
            "shift_event": event,
        }

    def render(self) -> np.ndarray | None:
        return self._env.render() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self._env.close()

"""Lane keeping on a winding road with a dynamic bicycle model whose tyre friction drifts.

Why our own model rather than highway-env's `lane-keeping-v0`: that environment runs about two
orders of magnitude slower here (pygame road objects, its own integrator at a fixed 10 Hz) and
its friction is not a parameter one can drift; this one is pure Python floats, steps tens of
thousands of times per second and exposes front and rear friction directly.

Model (Rajamani, "Vehicle Dynamics and Control", ch. 2, in road-error coordinates): constant
forward speed `speed`, states lateral offset e_y, heading error e_psi, lateral velocity v_y and
yaw rate r; tyre forces F = mu Fz tanh(C alpha / (mu Fz)), linear for small slip angles alpha and
saturating at the friction limit mu Fz. The road's curvature is a sum of two sinusoids in
distance with random phases and signs per episode. Steering in [-1, 1] maps to +-0.1 rad.
Time step 0.05 s, 400 steps; leaving the road (|e_y| > 2 m) ends the episode.

Shifts: the drift lowers front friction to 40% and rear friction to 55% of nominal (wet to icy,
times `drift_scale`); an abrupt event is a side-wind gust (+1 m/s lateral velocity) and an ice
patch (friction x0.7 from then on), scaled by `abrupt_scale`; `gust` (m/s) and `ice` (the share
of friction lost) size the two apart.
Metrics: return, failure (left the road), mean_abs_offset (m), recovery_steps, length.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from fuzzc.agents.envs.base import ShiftingEnv
from fuzzc.agents.envs.drawing import Canvas
from fuzzc.agents.envs.shifts import (
    RecoveryTracker,
    ShiftSchedule,
    ShiftSpec,
)

ENV_ID = "fuzzc/LaneKeep-v0"
DEFAULT_SHIFT = ShiftSchedule(drift_start=50, drift_steps=250, abrupt_steps=(200,))
ROAD_HALF_WIDTH = 2.0  # m: beyond this the car is off the road


class LaneKeepEnv(ShiftingEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        shift: ShiftSpec = "none",
        max_steps: int = 400,
        render_mode: str | None = None,
        speed: float = 20.0,
        mass: float = 1500.0,
        yaw_inertia: float = 2500.0,
        front_axle: float = 1.2,
        rear_axle: float = 1.5,
        front_stiffness: float = 80_000.0,
        rear_stiffness: float = 80_000.0,
        friction: float = 1.0,
        max_steer: float = 0.1,
        max_curvature: float = 0.006,
        gust: float = 1.0,
        ice: float = 0.3,
    ) -> None:
        self._init_shifting(ENV_ID, shift, DEFAULT_SHIFT, render_mode, max_steps)
        self.speed = speed
        self.mass = mass
        self.yaw_inertia = yaw_inertia
        self.lf, self.lr = front_axle, rear_axle
        self.cf, self.cr = front_stiffness, rear_stiffness
        self.nominal_friction = friction
        self.front_friction = self.rear_friction = friction
        self.max_steer = max_steer
        self.max_curvature = max_curvature
        if not 0.0 <= ice < 1.0:
            raise ValueError("ice (the share of friction an ice patch takes) must be in [0, 1)")
        # The gust and the ice patch are sized apart so a strong gust need not mean a road on
        # which no controller could hold the bends.
        self.gust = gust  # m/s of lateral velocity per abrupt event (times abrupt_scale)
        self.ice = ice  # share of friction an ice patch takes (times abrupt_scale)
        self.dt = 0.05
        wheelbase = front_axle + rear_axle
        self.fz_front = mass * 9.81 * rear_axle / wheelbase
        self.fz_rear = mass * 9.81 * front_axle / wheelbase

        high = np.array([ROAD_HALF_WIDTH, math.pi, 20.0, 5.0, 0.05], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.recovery = RecoveryTracker(window=20, relative=0.5, absolute=0.1)
        self.state = (0.0, 0.0, 0.0, 0.0)
        self.distance = 0.0
        self._road = ((0.0, 1.0, 0.0), (0.0, 1.0, 0.0))
        self._ice = 1.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        rng = self.np_random
        self.clock.reset()
        self.recovery.reset()
        self._ice = 1.0
        self._apply_drift(self.clock.drift_level())
        # Two bends: amplitudes (1/m), wavelengths (m) and phases drawn per episode.
        amplitudes = rng.uniform(0.3, 0.5, size=2) * self.max_curvature * rng.choice([-1, 1], 2)
        wavelengths = rng.uniform(250.0, 600.0, size=2)
        phases = rng.uniform(0, 2 * math.pi, size=2)
        self._road = tuple(
            (float(a), 2 * math.pi / float(w), float(p))
            for a, w, p in zip(amplitudes, wavelengths, phases, strict=True)
        )
        self.state = (float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.02, 0.02)), 0.0, 0.0)
        self.distance = 0.0
        self._curvature = self.curvature(0.0)
        self._steps = 0
        self._return = 0.0
        self._offset_sum = 0.0
        return self._observation(), self._info("")

    def curvature(self, distance: float) -> float:
        (a1, k1, p1), (a2, k2, p2) = self._road
        return a1 * math.sin(k1 * distance + p1) + a2 * math.sin(k2 * distance + p2)

    def _apply_drift(self, level: float) -> None:
        scale = min(level * self.schedule.drift_scale, 1.0)
        self.front_friction = self.nominal_friction * (1.0 - 0.6 * scale) * self._ice
        self.rear_friction = self.nominal_friction * (1.0 - 0.45 * scale) * self._ice

    def _tyre(self, stiffness: float, friction: float, load: float, slip: float) -> float:
        limit = friction * load
        return limit * math.tanh(stiffness * slip / limit)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        value = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        steer = min(max(value, -1.0), 1.0) * self.max_steer
        e_y, e_psi, v_y, r = self.state
        vx, lf, lr = self.speed, self.lf, self.lr
        slip_front = steer - (v_y + lf * r) / vx
        slip_rear = -(v_y - lr * r) / vx
        force_front = self._tyre(self.cf, self.front_friction, self.fz_front, slip_front)
        force_rear = self._tyre(self.cr, self.rear_friction, self.fz_rear, slip_rear)
        curvature = self._curvature  # where the car is now
        cos_steer = math.cos(steer)
        dv_y = (force_front * cos_steer + force_rear) / self.mass - vx * r
        dr = (lf * force_front * cos_steer - lr * force_rear) / self.yaw_inertia
        de_y = v_y * math.cos(e_psi) + vx * math.sin(e_psi)
        de_psi = r - vx * curvature
        dt = self.dt
        self.distance += (vx * math.cos(e_psi) - v_y * math.sin(e_psi)) * dt
        e_y, e_psi = e_y + de_y * dt, e_psi + de_psi * dt
        v_y, r = v_y + dv_y * dt, r + dr * dt

        self.clock.tick()
        self._steps += 1
        event = ""
        if self.schedule.drifts:
            self._apply_drift(self.clock.drift_level())
        if self.clock.abrupt_now():
            event = "gust_and_ice"
            self.recovery.disturb()
            v_y += self.gust * self.schedule.abrupt_scale
            self._ice = max(1.0 - self.ice * self.schedule.abrupt_scale, 0.05)
            self._apply_drift(self.clock.drift_level())
        self.state = (e_y, e_psi, v_y, r)
        self._curvature = self.curvature(self.distance)
        self.recovery.observe(e_y)
        self._offset_sum += abs(e_y)

        terminated = abs(e_y) > ROAD_HALF_WIDTH
        truncated = not terminated and self._steps >= self.max_steps
        reward = 0.0 if terminated else 1.0 - min((e_y / ROAD_HALF_WIDTH) ** 2, 1.0)
        self._return += reward
        info = self._info(event)
        if terminated or truncated:
            info["metrics"] = {
                "return": self._return,
                "failure": float(terminated),
                "mean_abs_offset": self._offset_sum / self._steps,
                "recovery_steps": self.recovery.mean_recovery(),
                "length": float(self._steps),
            }
        return self._observation(), reward, terminated, truncated, info

    def _observation(self) -> np.ndarray:
        e_y, e_psi, v_y, r = self.state
        # Clipped by hand: np.clip costs more than the rest of the observation.
        return np.array(
            [
                min(max(e_y, -ROAD_HALF_WIDTH), ROAD_HALF_WIDTH),
                min(max(e_psi, -math.pi), math.pi),
                min(max(v_y, -20.0), 20.0),
                min(max(r, -5.0), 5.0),
                self._curvature,
            ],
            dtype=np.float32,
        )

    def _info(self, event: str) -> dict[str, Any]:
        e_y, e_psi, v_y, r = self.state
        return {
            "features": {
                "lateral_offset": e_y,
                "heading_error": e_psi,
                "lateral_velocity": v_y,
                "yaw_rate": r,
                "curvature": self._curvature,
            },
            "drift_level": self.clock.drift_level(),
            "shift_event": event,
            "front_friction": self.front_friction,
            "rear_friction": self.rear_friction,
        }

    def render(self) -> np.ndarray | None:
        """The road ahead in the car's frame: lane edges, centre line and the car."""
        if self.render_mode != "rgb_array":
            return None
        canvas = Canvas(200, 400, scale=20.0, origin=(-5.0, -2.0), background=(60, 140, 60))
        e_y, e_psi, _, _ = self.state
        for s in np.linspace(0.0, 18.0, 40):
            lateral = -e_y + 0.5 * self.curvature(self.distance + s) * s * s
            canvas.rectangle(
                lateral - ROAD_HALF_WIDTH, s, lateral + ROAD_HALF_WIDTH, s + 0.5, (90, 90, 90)
            )
            canvas.rectangle(lateral - 0.05, s, lateral + 0.05, s + 0.3, (240, 240, 240))
        dx, dy = 2.0 * math.sin(-e_psi), 2.0 * math.cos(e_psi)
        canvas.line(0.0, 0.0, dx, dy, 0.9, (200, 30, 30))
        return canvas.image

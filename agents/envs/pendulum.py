"""Gymnasium's Pendulum-v1 with drifting mass, length and joint friction, and sudden pushes.

Dynamics: theta'' = 3 g / (2 l) sin(theta) + 3 (u - b theta') / (m l^2), Euler steps of 0.05 s,
angle 0 upright, torque up to 2 N m, speed up to 8 rad/s, 200 steps per episode, Gymnasium's
reward -(theta^2 + 0.1 theta'^2 + 0.001 u^2).

Shifts: the drift ramps the mass (+40%), length (+20%) and joint friction (0 -> 0.05 N m s)
by `drift_scale`; an abrupt event pushes the pendulum (+3 rad/s) and makes it 30% heavier from
then on, scaled by `abrupt_scale`.
Metrics: return, failure (not upright, |angle| >= 0.5 rad, at the end of the episode),
upright_fraction (share of steps with |angle| < 0.5 rad), recovery_steps, length.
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

ENV_ID = "fuzzc/DriftPendulum-v0"
DEFAULT_SHIFT = ShiftSchedule(drift_start=20, drift_steps=150, abrupt_steps=(120,))
UPRIGHT = 0.5  # rad


def wrap_angle(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class DriftPendulumEnv(ShiftingEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        shift: ShiftSpec = "none",
        max_steps: int = 200,
        render_mode: str | None = None,
        gravity: float = 10.0,
        mass: float = 1.0,
        length: float = 1.0,
        friction: float = 0.0,
        max_torque: float = 2.0,
        max_speed: float = 8.0,
    ) -> None:
        self._init_shifting(ENV_ID, shift, DEFAULT_SHIFT, render_mode, max_steps)
        self.gravity = gravity
        self.nominal = {"mass": mass, "length": length, "friction": friction}
        self.mass, self.length, self.friction = mass, length, friction
        self.max_torque = max_torque
        self.max_speed = max_speed
        self.dt = 0.05
        high = np.array([1.0, 1.0, max_speed], dtype=np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.recovery = RecoveryTracker(window=20, relative=0.5, absolute=0.1)
        self.theta, self.theta_dot = math.pi, 0.0
        self._mass_jump = 1.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.clock.reset()
        self.recovery.reset()
        self._mass_jump = 1.0
        self._apply_drift(self.clock.drift_level())
        self.theta = float(self.np_random.uniform(-math.pi, math.pi))
        self.theta_dot = float(self.np_random.uniform(-1.0, 1.0))
        self._steps = 0
        self._return = 0.0
        self._upright = 0
        return self._observation(), self._info("")

    def _apply_drift(self, level: float) -> None:
        scale = level * self.schedule.drift_scale
        self.mass = self.nominal["mass"] * (1.0 + 0.4 * scale) * self._mass_jump
        self.length = self.nominal["length"] * (1.0 + 0.2 * scale)
        self.friction = self.nominal["friction"] + 0.05 * scale

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        value = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        torque = min(max(value, -1.0), 1.0) * self.max_torque
        theta, theta_dot = self.theta, self.theta_dot
        cost = wrap_angle(theta) ** 2 + 0.1 * theta_dot**2 + 0.001 * torque**2
        m, length = self.mass, self.length
        accel = 3 * self.gravity / (2 * length) * math.sin(theta) + 3.0 / (m * length**2) * (
            torque - self.friction * theta_dot
        )
        theta_dot = min(max(theta_dot + accel * self.dt, -self.max_speed), self.max_speed)
        theta = theta + theta_dot * self.dt

        self.clock.tick()
        self._steps += 1
        event = ""
        if self.schedule.drifts:
            self._apply_drift(self.clock.drift_level())
        if self.clock.abrupt_now():
            event = "push"
            self.recovery.disturb()
            theta_dot = min(theta_dot + 3.0 * self.schedule.abrupt_scale, self.max_speed)
            self._mass_jump = 1.0 + 0.3 * self.schedule.abrupt_scale
            self._apply_drift(self.clock.drift_level())
        self.theta, self.theta_dot = theta, theta_dot
        angle = wrap_angle(theta)
        self.recovery.observe(angle)
        upright = abs(angle) < UPRIGHT
        self._upright += upright

        reward = -cost
        self._return += reward
        truncated = self._steps >= self.max_steps
        info = self._info(event)
        if truncated:
            info["metrics"] = {
                "return": self._return,
                "failure": float(not upright),
                "upright_fraction": self._upright / self._steps,
                "recovery_steps": self.recovery.mean_recovery(),
                "length": float(self._steps),
            }
        return self._observation(), reward, False, truncated, info

    def _observation(self) -> np.ndarray:
        return np.array(
            [math.cos(self.theta), math.sin(self.theta), self.theta_dot], dtype=np.float32
        )

    def energy(self) -> float:
        """(kinetic + potential) / potential at the top, with the nominal mass and length.

        E = m l^2 w^2 / 6 + m g l cos(theta) / 2 for a rod about its end; over m g l / 2.
        """
        length = self.nominal["length"]
        return length * self.theta_dot**2 / (3.0 * self.gravity) + math.cos(self.theta)

    def _info(self, event: str) -> dict[str, Any]:
        return {
            "features": {
                "angle": wrap_angle(self.theta),
                "angular_velocity": self.theta_dot,
                "energy": self.energy(),
            },
            "drift_level": self.clock.drift_level(),
            "shift_event": event,
            "mass": self.mass,
            "length": self.length,
        }

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        canvas = Canvas(300, 300, scale=300 / 2.6, origin=(-1.3, -1.3))
        tip = (self.length * math.sin(-self.theta), self.length * math.cos(self.theta))
        canvas.line(0.0, 0.0, tip[0] / self.length, tip[1] / self.length, 0.15, (204, 77, 77))
        canvas.circle(0.0, 0.0, 0.05, (0, 0, 0))
        return canvas.image

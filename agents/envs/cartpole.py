"""Cart-pole whose pole mass, pole length and friction drift, and which takes pushes.

The physics are Gymnasium's CartPole-v1 (Euler steps of 0.02 s, 12 degree / 2.4 m limits) with
Barto's friction terms on the cart and the pole. `total_mass` and `polemass_length` are
properties computed from the current masses and length: Gymnasium computes them once in
`__init__`, so drifting the mass there silently keeps the old dynamics.

Shifts (see `shifts`): the drift ramps pole mass (+100%), half-length (+50%) and both
friction coefficients (x5) by `drift_scale`; an abrupt event pushes the pole (+1 rad/s on the
angular velocity) and doubles the pole mass from then on, both scaled by `abrupt_scale`.
Metrics: return, failure (terminated before the time limit), length, recovery_steps (steps until
|pole angle| is back within a band of its level before each push).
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

DEFAULT_SHIFT = ShiftSchedule(drift_start=100, drift_steps=300, abrupt_steps=(250,))


class DriftCartPoleEnv(ShiftingEnv):
    """`fuzzc/DriftCartPole-v0` (Discrete(2)) and, with `continuous=True`, the force variant."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        continuous: bool = False,
        shift: ShiftSpec = "none",
        max_steps: int = 500,
        render_mode: str | None = None,
        gravity: float = 9.8,
        masscart: float = 1.0,
        masspole: float = 0.1,
        length: float = 0.5,
        cart_friction: float = 5e-4,
        pole_friction: float = 2e-6,
        force_mag: float = 10.0,
    ) -> None:
        self.continuous = continuous
        self.env_id = "fuzzc/DriftCartPoleContinuous-v0" if continuous else "fuzzc/DriftCartPole-v0"
        self._init_shifting(self.env_id, shift, DEFAULT_SHIFT, render_mode, max_steps)
        self.gravity = gravity
        self.masscart = masscart
        self.nominal = {
            "masspole": masspole,
            "length": length,
            "cart_friction": cart_friction,
            "pole_friction": pole_friction,
        }
        self.masspole = masspole
        self.length = length  # half the pole's length, as in Gymnasium
        self.cart_friction = cart_friction
        self.pole_friction = pole_friction
        self.force_mag = force_mag
        self.tau = 0.02
        self.theta_threshold = 12 * 2 * math.pi / 360
        self.x_threshold = 2.4

        # Finite velocity bounds far beyond anything reachable before termination.
        high = np.array(
            [self.x_threshold * 2, 1e6, self.theta_threshold * 2, 1e6], dtype=np.float32
        )
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        if continuous:
            self.action_space: spaces.Space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        else:
            self.action_space = spaces.Discrete(2)
        self.recovery = RecoveryTracker(window=20, relative=0.5, absolute=0.02)
        self.state = (0.0, 0.0, 0.0, 0.0)
        self._mass_jump = 1.0

    # Derived quantities: always from the current parameters (the CARL pitfall).
    @property
    def total_mass(self) -> float:
        return self.masspole + self.masscart

    @property
    def polemass_length(self) -> float:
        return self.masspole * self.length

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.clock.reset()
        self.recovery.reset()
        self._mass_jump = 1.0
        self._apply_drift(self.clock.drift_level())
        self.state = tuple(float(v) for v in self.np_random.uniform(-0.05, 0.05, size=4))
        self._steps = 0
        self._return = 0.0
        return self._observation(), self._info("")

    def _apply_drift(self, level: float) -> None:
        scale = level * self.schedule.drift_scale
        self.masspole = self.nominal["masspole"] * (1.0 + 1.0 * scale) * self._mass_jump
        self.length = self.nominal["length"] * (1.0 + 0.5 * scale)
        self.cart_friction = self.nominal["cart_friction"] * (1.0 + 4.0 * scale)
        self.pole_friction = self.nominal["pole_friction"] * (1.0 + 4.0 * scale)

    def _force(self, action: Any) -> float:
        if self.continuous:
            value = float(np.asarray(action, dtype=np.float32).reshape(-1)[0])
            return self.force_mag * min(max(value, -1.0), 1.0)
        push = int(action)
        if push not in (0, 1):
            raise ValueError(f"invalid action {action!r} for {self.action_space}")
        return self.force_mag if push == 1 else -self.force_mag

    def dynamics(self, state: tuple[float, ...], force: float) -> tuple[float, float]:
        """Cart and pole accelerations (Barto et al. 1983, with friction)."""
        _, x_dot, theta, theta_dot = state
        cos, sin = math.cos(theta), math.sin(theta)
        total_mass, ml = self.total_mass, self.polemass_length
        sign = math.copysign(1.0, x_dot) if x_dot != 0.0 else 0.0
        temp = (force + ml * theta_dot * theta_dot * sin - self.cart_friction * sign) / total_mass
        theta_acc = (self.gravity * sin - cos * temp - self.pole_friction * theta_dot / ml) / (
            self.length * (4.0 / 3.0 - self.masspole * cos * cos / total_mass)
        )
        x_acc = temp - ml * theta_acc * cos / total_mass
        return x_acc, theta_acc

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        force = self._force(action)
        x, x_dot, theta, theta_dot = self.state
        x_acc, theta_acc = self.dynamics(self.state, force)
        x += self.tau * x_dot
        x_dot += self.tau * x_acc
        theta += self.tau * theta_dot
        theta_dot += self.tau * theta_acc

        self.clock.tick()
        self._steps += 1
        event = ""
        if self.schedule.drifts:
            self._apply_drift(self.clock.drift_level())
        if self.clock.abrupt_now():
            event = "push"
            self.recovery.disturb()
            theta_dot += 1.0 * self.schedule.abrupt_scale
            self._mass_jump = 1.0 + self.schedule.abrupt_scale
            self._apply_drift(self.clock.drift_level())
        self.state = (x, x_dot, theta, theta_dot)
        self.recovery.observe(theta)

        terminated = abs(x) > self.x_threshold or abs(theta) > self.theta_threshold
        truncated = not terminated and self._steps >= self.max_steps
        reward = 0.0 if terminated else 1.0
        self._return += reward
        info = self._info(event)
        if terminated or truncated:
            info["metrics"] = {
                "return": self._return,
                "failure": float(terminated),
                "length": float(self._steps),
                "recovery_steps": self.recovery.mean_recovery(),
            }
        return self._observation(), reward, terminated, truncated, info

    def _observation(self) -> np.ndarray:
        # Position and angle end the episode long before their bounds (twice the limits), and
        # the velocity bounds are out of reach: clipping by hand is cheaper than np.clip.
        x, x_dot, theta, theta_dot = self.state
        x_max, theta_max = 2 * self.x_threshold, 2 * self.theta_threshold
        return np.array(
            [
                min(max(x, -x_max), x_max),
                min(max(x_dot, -1e6), 1e6),
                min(max(theta, -theta_max), theta_max),
                min(max(theta_dot, -1e6), 1e6),
            ],
            dtype=np.float32,
        )

    def _info(self, event: str) -> dict[str, Any]:
        x, x_dot, theta, theta_dot = self.state
        return {
            "features": {
                "pole_angle": theta,
                "angular_velocity": theta_dot,
                "cart_position": x,
                "cart_velocity": x_dot,
            },
            "drift_level": self.clock.drift_level(),
            "shift_event": event,
            "masspole": self.masspole,
            "length": self.length,
        }

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        canvas = Canvas(
            600, 400, scale=600 / (self.x_threshold * 2), origin=(-self.x_threshold, -1.0)
        )
        x, _, theta, _ = self.state
        canvas.rectangle(-self.x_threshold, -0.02, self.x_threshold, 0.0, (0, 0, 0))
        canvas.rectangle(x - 0.25, 0.0, x + 0.25, 0.15, (40, 40, 40))
        pole_len = 2 * self.length
        top = (x + pole_len * math.sin(theta), 0.15 + pole_len * math.cos(theta))
        canvas.line(x, 0.15, top[0], top[1], 0.05, (202, 152, 101))
        canvas.circle(x, 0.15, 0.03, (129, 132, 203))
        return canvas.image

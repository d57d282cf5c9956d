"""A server cluster under a daily demand cycle, spikes and regime shifts.

Each step is 5 minutes; an episode is one day (288 steps). Requests arrive at a rate with a
daily cycle (low at night, peak in the afternoon) and 5% noise. The agent changes the number of
active servers (`scale` in [-1, 1], up to `max_step` servers per step, never below
`min_servers`) and may shed a share of arriving requests (`shed` in [0, 1]).

Latency model: each server is an exponential server (M/M/c). While the offered load is below
capacity, the mean response time is the service time plus Erlang C's mean wait (computed with
the stable Erlang B recursion, utilisation capped at 0.99 so the wait stays finite); requests
that arrive beyond capacity join a fluid backlog that drains at the spare capacity, and the
time to work through it is added. Energy: `server_kw` per active server per hour plus
`switch_kwh` per server switched on.

Shifts: the drift raises demand by up to 40% (times `drift_scale`) from 4 am to midnight (a growing
customer base); an abrupt event is a spike (demand x1.8 for 30 minutes) followed by a regime
shift (demand x1.25 for the rest of the day), both scaled by `abrupt_scale`.
Bursty demand (off by default): flash crowds start at random, `burst_rate` a day on average,
and multiply demand by 1 + U(0.5, 1) x `burst_size` for `burst_steps` steps; they do not depend
on the shift, so they make the task harder with and without it.
Metrics: return, sla_violation_rate (share of steps whose mean latency exceeds `sla_ms`),
avg_latency_ms, energy_cost (kWh), shed_rate (share of requests shed), length.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from fuzzc.agents.envs.base import ShiftingEnv
from fuzzc.agents.envs.drawing import Canvas
from fuzzc.agents.envs.shifts import ShiftSchedule, ShiftSpec

ENV_ID = "fuzzc/ClusterAlloc-v0"
DEFAULT_SHIFT = ShiftSchedule(drift_start=48, drift_steps=240, abrupt_steps=(150,))
STEP_S = 300.0  # seconds per step
MAX_LATENCY_MS = 60_000.0  # report at most a minute: beyond that the service is simply down


def erlang_c(servers: int, offered: float) -> float:
    """Probability that an arrival waits in an M/M/c queue (offered load a = lambda / mu < c).

    Erlang B by the recursion B(k) = a B(k-1) / (k + a B(k-1)), which never overflows, then
    C = B / (1 - rho (1 - B)).
    """
    b = 1.0
    for k in range(1, servers + 1):
        b = offered * b / (k + offered * b)
    rho = offered / servers
    return b / (1.0 - rho * (1.0 - b))


class ClusterAllocEnv(ShiftingEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        shift: ShiftSpec = "none",
        max_steps: int = 288,
        render_mode: str | None = None,
        max_servers: int = 64,
        min_servers: int = 2,
        max_step: int = 8,
        service_rate: float = 8.0,
        base_rate: float = 240.0,
        daily_amplitude: float = 0.6,
        noise: float = 0.05,
        sla_ms: float = 250.0,
        server_kw: float = 0.2,
        switch_kwh: float = 0.01,
        burst_rate: float = 0.0,
        burst_size: float = 1.0,
        burst_steps: int = 3,
    ) -> None:
        self._init_shifting(ENV_ID, shift, DEFAULT_SHIFT, render_mode, max_steps)
        self.max_servers = max_servers
        self.min_servers = min_servers
        self.max_step = max_step
        self.service_rate = service_rate  # requests per second per server
        self.base_rate = base_rate  # mean requests per second over the day
        self.daily_amplitude = daily_amplitude
        self.noise = noise
        self.sla_ms = sla_ms
        self.server_kw = server_kw
        self.switch_kwh = switch_kwh
        if burst_rate < 0.0 or burst_size < 0.0 or burst_steps < 1:
            raise ValueError("burst_rate and burst_size must be >= 0 and burst_steps >= 1")
        self.burst_rate = burst_rate  # flash crowds per day, on average
        self.burst_size = burst_size  # the largest burst's extra demand (1: demand doubles)
        self.burst_steps = burst_steps
        self.steps_per_day = 288

        # utilisation, backlog per server, demand trend, latency / SLA, active share, time of day
        self.observation_space = spaces.Box(
            low=np.array([0, 0, -1, 0, 0, -1, -1], dtype=np.float32),
            high=np.array([10, 1e6, 1, 1e3, 1, 1, 1], dtype=np.float32),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(
            low=np.array([-1.0, 0.0], dtype=np.float32),
            high=np.array([1.0, 1.0], dtype=np.float32),
            dtype=np.float32,
        )
        self._history = [0.0] * 4

    # ------------------------------------------------------------------------------- episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.clock.reset()
        # The whole episode's demand noise in one draw: same stream, far fewer generator calls.
        self._noise = (
            1.0 + self.noise * self.np_random.standard_normal(self.max_steps + 1)
        ).tolist()
        self._bursts = self._draw_bursts()
        self._drift_level = self.clock.drift_level()
        self._spike_left = 0
        self._regime = 1.0
        self._steps = 0
        self._return = 0.0
        self._violations = 0
        self._latency_sum = 0.0
        self._energy = 0.0
        self._requests = 0.0
        self._shed = 0.0
        self.backlog = 0.0
        self.arrival_rate = self._demand(0)
        self._history = [self.arrival_rate] * 4
        self._trend = 0.0
        # Start with enough servers for 70% utilisation, as a sensible operator would.
        needed = math.ceil(self.arrival_rate / (self.service_rate * 0.7))
        self.servers = min(max(needed, self.min_servers), self.max_servers)
        self.shed_share = 0.0
        self._update_queue(0.0)
        return self._observation(), self._info("")

    def _draw_bursts(self) -> list[float]:
        """Each step's flash-crowd factor: bursts start at random (`burst_rate` per day), each
        multiplies demand by 1 + U(0.5, 1) x `burst_size` for `burst_steps` steps.

        Drawn after the noise and only when bursts are on, so without them every episode is
        the one it was before bursts existed.
        """
        factors = [1.0] * (self.max_steps + 1)
        if self.burst_rate <= 0.0:
            return factors
        rng = self.np_random
        starts = rng.random(self.max_steps + 1) < self.burst_rate / self.steps_per_day
        sizes = rng.uniform(0.5, 1.0, size=self.max_steps + 1) * self.burst_size
        for start in np.flatnonzero(starts).tolist():
            for step in range(start, min(start + self.burst_steps, self.max_steps + 1)):
                factors[step] = max(factors[step], 1.0 + float(sizes[start]))
        return factors

    def _demand(self, step: int) -> float:
        """Arrival rate (requests/s) at `step`: daily cycle x drift x regime x spike x noise."""
        phase = 2.0 * math.pi * (step % self.steps_per_day) / self.steps_per_day
        cycle = 1.0 - self.daily_amplitude * math.cos(phase)  # lowest at midnight
        drift = 1.0 + 0.4 * self.schedule.drift_scale * self._drift_level
        spike = 1.0 + 0.8 * self.schedule.abrupt_scale if self._spike_left > 0 else 1.0
        noise = self._noise[min(step, self.max_steps)]
        burst = self._bursts[min(step, self.max_steps)]
        return max(self.base_rate * cycle * drift * self._regime * spike * noise * burst, 0.0)

    # ---------------------------------------------------------------------------------- step
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        values = action.tolist() if isinstance(action, np.ndarray) else list(action)
        scale = min(max(float(values[0]), -1.0), 1.0)
        self.shed_share = min(max(float(values[1]), 0.0), 1.0)
        change = round(scale * self.max_step)
        previous = self.servers
        self.servers = min(max(previous + change, self.min_servers), self.max_servers)
        switched_on = max(self.servers - previous, 0)

        self.clock.tick()
        self._steps += 1
        self._drift_level = self.clock.drift_level()
        event = ""
        if self.clock.abrupt_now():
            event = "demand_spike"
            self._spike_left = 6
            self._regime = 1.0 + 0.25 * self.schedule.abrupt_scale
        self.arrival_rate = self._demand(self._steps)
        if self._spike_left > 0:
            self._spike_left -= 1
        self._history = [*self._history[1:], self.arrival_rate]
        self._trend = self._demand_trend()

        served = self.arrival_rate * (1.0 - self.shed_share)
        self._update_queue(served)
        energy = self.servers * self.server_kw * STEP_S / 3600.0 + switched_on * self.switch_kwh
        violated = self.latency_ms > self.sla_ms
        self._violations += violated
        self._latency_sum += self.latency_ms
        self._energy += energy
        self._requests += self.arrival_rate * STEP_S
        self._shed += (self.arrival_rate - served) * STEP_S

        # SLA first, then energy (a full cluster all day costs about 0.5 per step), then
        # shedding (shedding everything is worse than missing the SLA).
        reward = -(
            float(violated)
            + 0.5 * self.servers / self.max_servers
            + 0.05 * abs(self.servers - previous) / self.max_step
            + 2.0 * self.shed_share
        )
        self._return += reward
        truncated = self._steps >= self.max_steps
        info = self._info(event)
        info["sla_violated"] = violated
        info["energy_kwh"] = energy
        if truncated:
            info["metrics"] = {
                "return": self._return,
                "sla_violation_rate": self._violations / self._steps,
                "avg_latency_ms": self._latency_sum / self._steps,
                "energy_cost": self._energy,
                "shed_rate": self._shed / self._requests if self._requests else 0.0,
                "length": float(self._steps),
            }
        return self._observation(), reward, False, truncated, info

    def _update_queue(self, served_rate: float) -> None:
        """Backlog, queue length and mean latency for one step at `served_rate` requests/s."""
        capacity = self.servers * self.service_rate
        self.backlog = max(self.backlog + (served_rate - capacity) * STEP_S, 0.0)
        self.utilisation = served_rate / capacity
        rho = min(self.utilisation, 0.99)
        offered = rho * self.servers
        wait_prob = erlang_c(self.servers, offered)
        wait_s = wait_prob / (capacity - offered * self.service_rate)
        waiting = wait_prob * rho / (1.0 - rho)  # Erlang C's mean number in the queue
        self.queue_length = waiting + self.backlog
        latency_s = 1.0 / self.service_rate + wait_s + self.backlog / capacity
        self.latency_ms = min(latency_s * 1000.0, MAX_LATENCY_MS)

    # ----------------------------------------------------------------------------- features
    def _demand_trend(self) -> float:
        """Relative change of the arrival rate over the last 15 minutes, clipped to [-1, 1]."""
        before = self._history[0]
        change = (self._history[-1] - before) / before if before > 0 else 0.0
        return min(max(change, -1.0), 1.0)

    def _observation(self) -> np.ndarray:
        phase = 2.0 * math.pi * (self._steps % self.steps_per_day) / self.steps_per_day
        # Only these three can leave the observation bounds (the others are bounded by design);
        # clipping them here is several times cheaper than np.clip on the array.
        return np.array(
            [
                min(self.utilisation, 10.0),
                min(self.queue_length / self.servers, 1e6),
                self._trend,
                min(self.latency_ms / self.sla_ms, 1e3),
                self.servers / self.max_servers,
                math.cos(phase),
                math.sin(phase),
            ],
            dtype=np.float32,
        )

    def _info(self, event: str) -> dict[str, Any]:
        return {
            "features": {
                "utilisation": self.utilisation,
                "queue_length": self.queue_length,
                "demand_trend": self._trend,
                "latency": self.latency_ms,
                "active_servers": float(self.servers),
            },
            "drift_level": self._drift_level,
            "shift_event": event,
            "arrival_rate": self.arrival_rate,
        }

    def render(self) -> np.ndarray | None:
        """Active servers as a grid of lit cells, with a bar for latency against the SLA."""
        if self.render_mode != "rgb_array":
            return None
        canvas = Canvas(320, 240, scale=1.0, background=(250, 250, 250))
        columns = 8
        for i in range(self.max_servers):
            row, col = divmod(i, columns)
            lit = (40, 160, 60) if i < self.servers else (200, 200, 200)
            x, y = 10 + col * 25, 230 - row * 25
            canvas.rectangle(x, y - 20, x + 20, y, lit)
        share = min(self.latency_ms / (2 * self.sla_ms), 1.0)
        colour = (200, 40, 40) if self.latency_ms > self.sla_ms else (40, 90, 200)
        canvas.rectangle(230, 10, 260, 10 + 220 * share, colour)
        canvas.rectangle(225, 119, 265, 121, (0, 0, 0))  # the SLA line
        return canvas.image

"""The shift schedule every fuzzc environment shares: when dynamics drift and when they jump.

A schedule says *when* (drift start and ramp length, the steps of abrupt events) and *how much*
(scales on each environment's nominal drift and disturbance). What drifts and what an abrupt
event does is the environment's business; every environment reports the schedule's state in
`info["drift_level"]` (0 before the drift, 1 at full strength) and `info["shift_event"]` (the
name of the abrupt event that happened on this step, or "").
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

SHIFT_KINDS = ("none", "drift", "abrupt", "both")
CLOCKS = ("episode", "global")


@dataclass(frozen=True)
class ShiftSchedule:
    """When and how much an environment changes.

    kind: "none", "drift" (a linear ramp of the environment's drifting parameters), "abrupt"
    (discrete events at `abrupt_steps`) or "both".
    drift_start, drift_steps: the ramp starts at step `drift_start` and reaches full strength
    `drift_steps` later; `drift_scale` multiplies the environment's nominal drift amount.
    abrupt_steps: the steps at which abrupt events fire; `abrupt_scale` multiplies their size.
    clock: "episode" counts steps from the last reset (every episode sees the same schedule);
    "global" counts every step since the environment was made (nonstationarity across episodes).
    """

    kind: str = "none"
    drift_start: int = 0
    drift_steps: int = 1
    drift_scale: float = 1.0
    abrupt_steps: tuple[int, ...] = ()
    abrupt_scale: float = 1.0
    clock: str = "episode"

    def __post_init__(self) -> None:
        if self.kind not in SHIFT_KINDS:
            raise ValueError(f"unknown shift kind {self.kind!r}; expected one of {SHIFT_KINDS}")
        if self.clock not in CLOCKS:
            raise ValueError(f"unknown shift clock {self.clock!r}; expected one of {CLOCKS}")
        if self.drift_steps < 1:
            raise ValueError("drift_steps must be at least 1")
        object.__setattr__(self, "abrupt_steps", tuple(int(s) for s in self.abrupt_steps))

    @property
    def drifts(self) -> bool:
        return self.kind in ("drift", "both")

    @property
    def jumps(self) -> bool:
        return self.kind in ("abrupt", "both")

    def drift_level(self, step: int) -> float:
        """How far the drift has gone at `step`: 0 before it starts, 1 once the ramp is done."""
        if not self.drifts or step < self.drift_start:
            return 0.0
        return min(1.0, (step - self.drift_start) / self.drift_steps)

    def abrupt_at(self, step: int) -> bool:
        return self.jumps and step in self.abrupt_steps


ShiftSpec = str | ShiftSchedule | Mapping[str, Any] | None


def resolve_schedule(shift: ShiftSpec, default: ShiftSchedule) -> ShiftSchedule:
    """A schedule from an environment keyword: a kind name (with the environment's default
    timing), a mapping of fields overriding that default, or a ready schedule."""
    if shift is None:
        return replace(default, kind="none")
    if isinstance(shift, ShiftSchedule):
        return shift
    if isinstance(shift, str):
        return replace(default, kind=shift)
    fields = dict(shift)
    fields.setdefault("kind", default.kind if default.kind != "none" else "both")
    return replace(default, **fields)


def with_shift(env_kwargs: Mapping[str, Any] | None, shift: str) -> dict[str, Any]:
    """A fuzzc environment's keywords with the shift kind `shift`.

    `env_kwargs` may carry a `shift` mapping (a calibrated schedule: timing and sizes); `shift`
    then only picks its kind, so the same schedule serves the runs with and without the shift.
    """
    kwargs = dict(env_kwargs or {})
    schedule = kwargs.pop("shift", None)
    if isinstance(schedule, Mapping):
        kwargs["shift"] = {**schedule, "kind": shift}
    elif schedule is not None and schedule != shift:
        raise ValueError(f"env_kwargs' shift {schedule!r} disagrees with the shift {shift!r}")
    else:
        kwargs["shift"] = shift
    return kwargs


class ShiftClock:
    """Counts steps for a schedule (per episode or globally) and says what happens on each.

    The drift level and whether an abrupt event fires are worked out once per tick and then
    read as often as the environment likes (they are read several times per step).
    """

    def __init__(self, schedule: ShiftSchedule) -> None:
        self.schedule = schedule
        self.episode_step = 0
        self.global_step = 0
        self._update()

    def reset(self) -> None:
        self.episode_step = 0
        self._update()

    @property
    def now(self) -> int:
        return self.global_step if self.schedule.clock == "global" else self.episode_step

    def tick(self) -> None:
        self.episode_step += 1
        self.global_step += 1
        self._update()

    def _update(self) -> None:
        now = self.now
        self._level = self.schedule.drift_level(now)
        self._abrupt = self.schedule.abrupt_at(now)

    def drift_level(self) -> float:
        return self._level

    def abrupt_now(self) -> bool:
        return self._abrupt


class RecoveryTracker:
    """Steps from a disturbance until a deviation signal is back near its pre-disturbance level.

    The pre-disturbance level is the largest value in the last `window` steps before the
    disturbance; the signal has recovered once it stays within `level * (1 + relative) +
    absolute` for `hold` consecutive steps (holding avoids counting a swing through the band).
    """

    def __init__(
        self, window: int = 20, relative: float = 0.5, absolute: float = 0.02, hold: int = 5
    ) -> None:
        self.window = window
        self.relative = relative
        self.absolute = absolute
        self.hold = hold
        self.reset()

    def reset(self) -> None:
        self._history: deque[float] = deque(maxlen=self.window)
        self._band: float | None = None
        self._since = 0
        self._inside = 0
        self.recoveries: list[int] = []

    def disturb(self) -> None:
        level = max(self._history) if self._history else 0.0
        self._band = level * (1.0 + self.relative) + self.absolute
        self._since = 0
        self._inside = 0

    def observe(self, deviation: float) -> None:
        deviation = abs(deviation)
        self._history.append(deviation)
        if self._band is None:
            return
        self._since += 1
        self._inside = self._inside + 1 if deviation <= self._band else 0
        if self._inside >= self.hold:
            self.recoveries.append(self._since - self.hold)
            self._band = None

    def mean_recovery(self) -> float:
        """Mean steps to recover over the disturbances that recovered; NaN when none did."""
        return sum(self.recoveries) / len(self.recoveries) if self.recoveries else float("nan")

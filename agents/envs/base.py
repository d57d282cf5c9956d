"""What every fuzzc environment shares: named features and a shift schedule with its clock."""

from __future__ import annotations

import gymnasium as gym

from fuzzc.agents.envs.shifts import ShiftClock, ShiftSchedule, ShiftSpec, resolve_schedule
from fuzzc.environments import FEATURES


class ShiftingEnv(gym.Env):
    """A Gymnasium env whose dynamics shift on a schedule and whose state has named features.

    Subclasses call `_init_shifting` first in `__init__`; `_shift_info` is the part of `info`
    that experiments read to split metrics before and after a shift.
    """

    def _init_shifting(
        self,
        env_id: str,
        shift: ShiftSpec,
        default: ShiftSchedule,
        render_mode: str | None,
        max_steps: int | None = None,
    ) -> None:
        self.feature_names = FEATURES[env_id]
        self.schedule = resolve_schedule(shift, default)
        self.clock = ShiftClock(self.schedule)
        self.render_mode = render_mode
        if max_steps is not None:
            self.max_steps = max_steps

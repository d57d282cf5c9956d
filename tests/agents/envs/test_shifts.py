"""The shared shift schedule and the recovery-time tracker."""

from __future__ import annotations

import math

import pytest

from fuzzc.agents.envs.shifts import RecoveryTracker, ShiftClock, ShiftSchedule, resolve_schedule

DEFAULT = ShiftSchedule(drift_start=10, drift_steps=20, abrupt_steps=(15,))


def test_drift_level_ramps_linearly_then_holds() -> None:
    schedule = ShiftSchedule(kind="drift", drift_start=10, drift_steps=20)
    assert [schedule.drift_level(t) for t in (0, 9, 10, 20, 30, 100)] == [0, 0, 0, 0.5, 1, 1]
    assert not schedule.abrupt_at(15)


def test_abrupt_only_fires_on_its_steps() -> None:
    schedule = ShiftSchedule(kind="abrupt", abrupt_steps=(5, 9))
    assert [t for t in range(12) if schedule.abrupt_at(t)] == [5, 9]
    assert schedule.drift_level(50) == 0.0


def test_resolve_kind_name_mapping_and_none() -> None:
    assert resolve_schedule("both", DEFAULT) == ShiftSchedule("both", 10, 20, 1.0, (15,))
    custom = resolve_schedule({"abrupt_steps": [3], "abrupt_scale": 2.0}, DEFAULT)
    assert custom.kind == "both" and custom.abrupt_steps == (3,) and custom.abrupt_scale == 2.0
    assert resolve_schedule(None, DEFAULT).kind == "none"


@pytest.mark.parametrize("fields", [{"kind": "sudden"}, {"clock": "wall"}, {"drift_steps": 0}])
def test_invalid_schedules_are_refused(fields: dict) -> None:
    with pytest.raises(ValueError):
        ShiftSchedule(**fields)


def test_global_clock_keeps_counting_across_resets() -> None:
    clock = ShiftClock(ShiftSchedule(kind="drift", drift_steps=10, clock="global"))
    for _ in range(5):
        clock.tick()
    clock.reset()
    assert clock.now == 5 and clock.drift_level() == 0.5
    episodic = ShiftClock(ShiftSchedule(kind="drift", drift_steps=10))
    for _ in range(5):
        episodic.tick()
    episodic.reset()
    assert episodic.now == 0


def test_recovery_counts_steps_back_into_the_band() -> None:
    tracker = RecoveryTracker(window=5, relative=0.5, absolute=0.0, hold=2)
    for _ in range(5):
        tracker.observe(0.1)
    tracker.disturb()  # band: 0.15
    for value in (0.5, 0.4, 0.3, 0.1, 0.12, 0.1):
        tracker.observe(value)
    assert tracker.recoveries == [3]
    assert tracker.mean_recovery() == 3
    tracker.reset()
    assert math.isnan(tracker.mean_recovery())

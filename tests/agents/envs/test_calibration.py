"""The experiments' calibrated tasks (examples/experiments/tasks.toml): every task's settings make
its environment, the schedule is the one documented, and the reference laws of
benchmarks/calibrate.py drive their environments."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import gymnasium as gym
import pytest

import fuzzc.agents.envs  # noqa: F401  (registers the fuzzc/ environments)
from fuzzc.agents.envs.shifts import with_shift
from fuzzc.environments import METRICS

ROOT = Path(__file__).parents[3]


def calibrate() -> ModuleType:
    spec = importlib.util.spec_from_file_location("calibrate", ROOT / "benchmarks" / "calibrate.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


TASKS = calibrate().read_tasks(ROOT / "examples" / "experiments" / "tasks.toml")


def test_every_task_of_the_issue_is_calibrated() -> None:
    envs = {task["env"] for task in TASKS.values()}
    assert envs == {
        "fuzzc/DynamicNav-v0",
        "fuzzc/ClusterAlloc-v0",
        "fuzzc/DriftCartPole-v0",
        "fuzzc/DriftPendulum-v0",
        "fuzzc/LaneKeep-v0",
    }
    for task in TASKS.values():
        assert task["rules"].is_file()
        assert set(task["metrics"]) <= set(METRICS[task["env"]])


@pytest.mark.parametrize("name", sorted(TASKS))
def test_task_settings_make_the_environment_with_its_schedule(name: str) -> None:
    task = TASKS[name]
    env = gym.make(task["env"], **with_shift(task["env_kwargs"], task["shift"])).unwrapped
    schedule = env.schedule
    wanted = task["env_kwargs"]["shift"]
    assert schedule.kind == task["shift"]
    assert schedule.drift_scale == wanted["drift_scale"]
    assert schedule.abrupt_steps == tuple(wanted["abrupt_steps"])
    for key, value in task["env_kwargs"].items():
        if key != "shift":
            assert getattr(env, key) == value
    calm = gym.make(task["env"], **with_shift(task["env_kwargs"], "none")).unwrapped
    assert calm.schedule.kind == "none"


@pytest.mark.parametrize("env_id", ["fuzzc/DriftCartPole-v0", "fuzzc/DriftPendulum-v0"])
def test_reference_laws_hold_the_shifted_control_tasks(env_id: str) -> None:
    # One shifted episode each: under this shift the shipped rules fail (docs/environments.md).
    task = next(t for t in TASKS.values() if t["env"] == env_id)
    means = calibrate().reference_alone(task, task["shift"], episodes=1, seed=0)
    assert means["failure"] == 0.0

"""The runs of an experiment: tasks x variants x seeds, and the tuning runs of a sweep.

Each run is plain data (`Run`), so a worker process or a Ray task gets everything it needs in one
picklable value and writes only its own run directory.

The sweep's budget is the same for every variant: each variant has as many tuning runs as the
largest grid (its points times the tuning seeds). A variant to which fewer keys apply (DRL-only has
no beta, eta or lambda) has fewer distinct points, and spends the same budget on more seeds per
point (the tuning seeds, then the tuning seeds + 1000, ...). The static rules tune nothing.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fuzzc.agents.experiments.config import Experiment, Task

# What each variant runs: TrainConfig settings on top of the task's.
VARIANT_SETTINGS: dict[str, dict[str, Any]] = {
    "drl": {},
    "rules": {},
    "advisory-additive": {"role": "advisory", "fusion": "additive"},
    "advisory-multiplicative": {"role": "advisory", "fusion": "multiplicative"},
    "advisory-mixture": {"role": "advisory", "fusion": "mixture"},
    "gating": {"role": "gating"},
    "supervisory": {"role": "supervisory"},
    "no-mf-learning": {"role": "advisory", "fusion": "additive", "learn_fuzzy": False},
    "no-warm-start": {"role": "advisory", "fusion": "additive", "warm_start": False},
}
ADVISORY = {
    "advisory-additive",
    "advisory-multiplicative",
    "advisory-mixture",
    "no-mf-learning",
    "no-warm-start",
}


def sweep_keys(variant: str) -> tuple[str, ...]:
    """The sweep keys that change what `variant` runs."""
    if variant == "rules":
        return ()
    if variant == "drl":
        return ("learning_rate",)
    keys = ["learning_rate"]
    if VARIANT_SETTINGS[variant].get("learn_fuzzy", True):
        keys += ["beta", "eta", "fuzzy_lr"]
    if variant in ADVISORY:
        keys.append("weight")  # lambda: the gating and supervisory roles do not read it
    return tuple(keys)


@dataclass(frozen=True)
class Run:
    """One run directory to complete."""

    task: Task
    variant: str
    seed: int
    out: Path
    steps: int
    point: Mapping[str, Any] = field(default_factory=dict)  # sweep values (tuning or chosen)

    @property
    def label(self) -> str:
        return f"{self.task.name}/{self.variant}/seed{self.seed}"


def points(experiment: Experiment, variant: str) -> list[dict[str, Any]]:
    """The distinct grid points of `variant` (one empty point without a sweep)."""
    if experiment.sweep is None:
        return [{}]
    grid = {k: v for k, v in experiment.sweep.grid.items() if k in sweep_keys(variant)}
    if not grid:
        return [{}]
    return [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())]


def tuning_runs(experiment: Experiment, root: Path) -> list[Run]:
    sweep = experiment.sweep
    if sweep is None:
        return []
    largest = max(len(points(experiment, v)) for v in experiment.variants)
    runs = []
    for task in experiment.tasks:
        for variant in experiment.runs_on(task):
            if variant == "rules":
                continue
            grid = points(experiment, variant)
            repeats = largest // len(grid)
            seeds = [s + 1000 * r for r in range(repeats) for s in experiment.tuning_seeds]
            for index, point in enumerate(grid):
                for seed in seeds:
                    out = root / "tuning" / task.name / variant / f"p{index}" / f"seed{seed}"
                    steps = sweep.steps or task.steps
                    runs.append(Run(task, variant, seed, out, steps, point))
    return runs


def main_runs(
    experiment: Experiment, root: Path, chosen: Mapping[tuple[str, str], Mapping[str, Any]]
) -> list[Run]:
    return [
        Run(
            task,
            variant,
            seed,
            root / "runs" / task.name / variant / f"seed{seed}",
            task.steps,
            chosen.get((task.name, variant), {}),
        )
        for task in experiment.tasks
        for variant in experiment.runs_on(task)
        for seed in experiment.seeds
    ]


def train_config(run: Run) -> Any:
    """The run's `TrainConfig` (not for the static-rules variant)."""
    from fuzzc.agents.train import TrainConfig

    task = run.task
    hybrid = run.variant != "drl"
    learner = dict(task.learner)
    settings: dict[str, Any] = dict(task.train) if hybrid else {}
    settings.update(VARIANT_SETTINGS[run.variant])
    for key, value in run.point.items():
        if key == "learning_rate":
            learner["learning_rate"] = value
        else:
            settings[key] = value
    every = min(task.eval_every, run.steps)
    return TrainConfig(
        env_id=task.env,
        out=run.out,
        algo=task.algo,
        rules=task.rules if hybrid else None,
        steps=run.steps,
        seed=run.seed,
        n_envs=task.n_envs,
        shift=task.train_shift,
        env_kwargs=dict(task.env_kwargs),
        learner=learner,
        eval_every=every,
        curve_episodes=task.eval_episodes,
        eval_episodes=task.final_episodes,
        checkpoint_every=every,  # a killed run loses at most one curve interval
        threads=1,
        **settings,
    )

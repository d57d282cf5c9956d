"""The finished run directories, read back into per-run records and per-cell figures.

Scores are oriented for the statistics (higher is better: a `down` metric is negated) only where
runs are compared (probability of improvement, sample efficiency); tables show the raw values.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fuzzc.agents.experiments import stats
from fuzzc.agents.experiments.config import Experiment, Statistics, Task
from fuzzc.agents.experiments.plan import Run


@dataclass
class Record:
    task: str
    variant: str
    seed: int
    final: dict[str, float]  # metric -> mean over the final episodes, no shift
    shifted: dict[str, float]  # the same with the task's shift
    curve_steps: list[int]
    curves: dict[str, list[float]]  # metric -> its value at each curve step
    interventions: float  # share of steps the shield changed (with shift); nan: not counted
    large_share: float  # decisions with a large fuzzy contribution (no shift)
    rules: int
    terms: int
    wall_s: float

    def value(self, metric: str, shifted: bool = False) -> float:
        return (self.shifted if shifted else self.final).get(metric, math.nan)


def _means(evaluation: Mapping[str, Any]) -> dict[str, float]:
    out = {}
    for name, summary in evaluation["metrics"].items():
        mean = summary.get("mean")
        out[name] = math.nan if mean is None else float(mean)
    return out


def _number(text: str) -> float:
    return math.nan if text in ("", None) else float(text)


def _size(rules_path: Path) -> tuple[int, int]:
    if not rules_path.exists():
        return 0, 0
    from fuzzc.language.source import load_system

    system = load_system(rules_path)
    rules = sum(len(block.rules) for block in system.rule_blocks)
    terms = sum(len(v.terms) for v in (*system.inputs, *system.outputs))
    return rules, terms


def read_record(run: Run) -> Record:
    out, task = run.out, run.task
    final = json.loads((out / "evaluation.json").read_text(encoding="utf-8"))
    shifted = json.loads((out / "evaluation_shift.json").read_text(encoding="utf-8"))
    steps: list[int] = []
    curves: dict[str, list[float]] = {task.metric: [], task.efficiency_metric: []}
    with (out / "evaluations.csv").open(newline="") as handle:
        for row in csv.DictReader(handle):
            steps.append(int(float(row["step"])))
            for name, values in curves.items():
                values.append(_number(row.get(name, "")))
    share = shifted.get("intervention_share")
    marker = json.loads((out / "run.json").read_text(encoding="utf-8"))
    rules, terms = _size(out / "rules.fz")
    return Record(
        task=task.name,
        variant=run.variant,
        seed=run.seed,
        final=_means(final),
        shifted=_means(shifted),
        curve_steps=steps,
        curves=curves,
        interventions=math.nan if share is None else float(share),
        large_share=float(final.get("fuzzy_large_share") or 0.0),
        rules=rules,
        terms=terms,
        wall_s=float(marker.get("wall_s", 0.0)),
    )


# --------------------------------------------------------------------------- per-cell figures

Interval = tuple[float, float, float]  # point, low, high


def _oriented(task: Task, values: np.ndarray) -> np.ndarray:
    return values if task.direction == "up" else -values


def _violations(task: Task, record: Record) -> float:
    """Violations per 1,000 steps (with shift)."""
    if task.violation is None:
        return math.nan
    value = record.value(task.violation, shifted=True)
    if task.violation_unit == "step":
        return 1000.0 * value
    length = record.value("length", shifted=True)
    return 1000.0 * value / length if length and not math.isnan(length) else math.nan


def mean_curve(records: Sequence[Record], steps: Sequence[int], metric: str) -> np.ndarray:
    """Each run's curve as a step function on `steps` (its latest point at or before each),
    averaged over the runs; the static rules' flat curve is their value everywhere."""
    rows = []
    for r in records:
        own = np.asarray(r.curve_steps)
        values = np.asarray(r.curves[metric], dtype=float)
        at = np.clip(np.searchsorted(own, steps, side="right") - 1, 0, len(own) - 1)
        rows.append(values[at])
    return np.nanmean(np.asarray(rows), axis=0)


def first_reaching(up: bool, curve: np.ndarray, steps: Sequence[int], target: float) -> float:
    """The first step at which `curve` is at least as good as `target`; inf if never."""
    for step, value in zip(steps, curve, strict=True):
        if not math.isnan(value) and (value >= target if up else value <= target):
            return float(step)
    return math.inf


def efficiency(task: Task, drl: Sequence[Record], other: Sequence[Record]) -> float:
    """DRL-only's steps to its own final curve value over `other`'s steps to reach it: above 1
    is faster, inf: already at step 0, 0: never reached; nan where DRL-only's curve is already
    at its final value at step 0 (it learned nothing measurable: no speed to compare with)."""
    steps = sorted({s for r in (*drl, *other) for s in r.curve_steps})
    metric, up = task.efficiency_metric, task.efficiency_direction == "up"
    drl_curve = mean_curve(drl, steps, metric)
    target = drl_curve[-1]
    mine = first_reaching(up, drl_curve, steps, target)
    theirs = first_reaching(up, mean_curve(other, steps, metric), steps, target)
    if mine == 0:
        return math.nan
    if math.isinf(theirs):
        return 0.0
    if theirs == 0:
        return math.inf
    return mine / theirs


@dataclass
class Cell:
    task: str
    variant: str
    seeds: int
    metrics: dict[str, Interval]  # no shift
    shifted: dict[str, Interval]  # with shift
    robustness: Interval  # IQM with shift / IQM without (primary metric)
    efficiency: Interval | None  # None: no DRL-only runs to compare with
    improvement: Interval | None  # P(this > DRL-only), no shift
    improvement_shifted: Interval | None
    interventions: Interval  # per 1,000 steps, with shift
    violations: Interval  # per 1,000 steps, with shift
    large_share: Interval
    rules: int
    terms: int
    wall_s: float


def cell_figures(
    task: Task,
    variant: str,
    records: Sequence[Record],
    drl: Sequence[Record] | None,
    settings: Statistics,
) -> Cell:
    reps, conf, seed = settings.bootstrap, settings.confidence, settings.seed

    def iqm_of(values: Sequence[float]) -> Interval:
        data = np.asarray(values, dtype=float)
        data = data[~np.isnan(data)]
        if data.size == 0:
            return (math.nan, math.nan, math.nan)
        return stats.iqm_interval(data, reps, conf, seed)

    metrics = {m: iqm_of([r.value(m) for r in records]) for m in task.metrics}
    shifted = {m: iqm_of([r.value(m, True) for r in records]) for m in task.metrics}
    before = np.array([r.value(task.metric) for r in records])
    after = np.array([r.value(task.metric, True) for r in records])
    paired = ~(np.isnan(before) | np.isnan(after))
    robustness = stats.ratio_interval(after[paired], before[paired], reps, conf, seed)
    sample = improvement = improvement_shifted = None
    if drl:
        ours, theirs = list(records), list(drl)

        def speedup(index: Sequence[np.ndarray]) -> float:
            mine = [ours[int(k)] for k in index[0]]
            base = [theirs[int(k)] for k in index[1]]
            return efficiency(task, base, mine)

        sample = stats.interval(
            [np.arange(len(ours)), np.arange(len(theirs))],
            speedup,
            max(200, reps // 10),  # each replicate rebuilds two mean curves
            conf,
            seed,
            method="nearest",
        )
        for shifted_flag in (False, True):
            x = _oriented(task, np.array([r.value(task.metric, shifted_flag) for r in ours]))
            y = _oriented(task, np.array([r.value(task.metric, shifted_flag) for r in theirs]))
            poi = stats.probability_of_improvement(
                [x[~np.isnan(x)]], [y[~np.isnan(y)]], reps, conf, seed
            )
            if shifted_flag:
                improvement_shifted = poi
            else:
                improvement = poi
    return Cell(
        task=task.name,
        variant=variant,
        seeds=len(records),
        metrics=metrics,
        shifted=shifted,
        robustness=robustness,
        efficiency=sample,
        improvement=improvement,
        improvement_shifted=improvement_shifted,
        interventions=iqm_of([1000.0 * r.interventions for r in records]),
        violations=iqm_of([_violations(task, r) for r in records]),
        large_share=iqm_of([r.large_share for r in records]),
        rules=records[0].rules if records else 0,
        terms=records[0].terms if records else 0,
        wall_s=float(sum(r.wall_s for r in records)),
    )


def overall_improvement(
    experiment: Experiment, records: Sequence[Record], variant: str, shifted: bool
) -> Interval | None:
    """P(variant > DRL-only) on the primary metrics, averaged over the tasks the variant runs on
    (stratified)."""
    xs, ys = [], []
    for task in experiment.tasks_of(variant):
        mine = [r for r in records if r.task == task.name and r.variant == variant]
        base = [r for r in records if r.task == task.name and r.variant == "drl"]
        if not mine or not base:
            return None
        x = _oriented(task, np.array([r.value(task.metric, shifted) for r in mine]))
        y = _oriented(task, np.array([r.value(task.metric, shifted) for r in base]))
        xs.append(x[~np.isnan(x)])
        ys.append(y[~np.isnan(y)])
    if not xs:
        return None
    s = experiment.statistics
    return stats.probability_of_improvement(xs, ys, s.bootstrap, s.confidence, s.seed)


def all_cells(experiment: Experiment, runs: Sequence[Run]) -> tuple[list[Record], list[Cell]]:
    records = [read_record(run) for run in runs]
    cells = []
    for task in experiment.tasks:
        drl = [r for r in records if r.task == task.name and r.variant == "drl"] or None
        for variant in experiment.runs_on(task):
            mine = [r for r in records if r.task == task.name and r.variant == variant]
            cells.append(cell_figures(task, variant, mine, drl, experiment.statistics))
    return records, cells


def choose(experiment: Experiment, runs: Sequence[Run]) -> dict[tuple[str, str], dict[str, Any]]:
    """Per (task, variant): the sweep point whose tuning runs have the best mean primary metric
    (final evaluation, no shift); ties go to the earlier point."""
    best: dict[tuple[str, str], tuple[float, dict[str, Any]]] = {}
    groups: dict[tuple[str, str, str], list[float]] = {}
    points: dict[tuple[str, str, str], dict[str, Any]] = {}
    for run in runs:
        key = (run.task.name, run.variant, json.dumps(dict(run.point), sort_keys=True))
        final = json.loads((run.out / "evaluation.json").read_text(encoding="utf-8"))
        groups.setdefault(key, []).append(_means(final).get(run.task.metric, math.nan))
        points[key] = dict(run.point)
    tasks = {t.name: t for t in experiment.tasks}
    for key, values in groups.items():
        task = tasks[key[0]]
        score = float(np.nanmean(values)) if not all(math.isnan(v) for v in values) else math.nan
        oriented = score if task.direction == "up" else -score
        cell = (key[0], key[1])
        if cell not in best or (not math.isnan(oriented) and oriented > best[cell][0]):
            best[cell] = (oriented, points[key])
    return {cell: point for cell, (_, point) in best.items()}

"""An experiment's outputs: RESULTS.md (the paper's layout: tasks x variants, with intervals),
results.json, and PNG plots (learning curves, before/after shift, membership functions,
performance profiles)."""

from __future__ import annotations

import io
import json
import math
import os
import platform
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from fuzzc.agents.experiments import stats
from fuzzc.agents.experiments.config import Experiment, Task
from fuzzc.agents.experiments.plan import Run
from fuzzc.agents.experiments.results import Cell, Interval, Record, mean_curve
from fuzzc.files import write_atomic


def fmt(value: float, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if math.isinf(value):
        return "inf"
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    if abs(value) >= 100:
        return f"{value:.1f}"
    return f"{value:.{digits}g}" if abs(value) < 0.001 and value else f"{value:.{digits}f}"


def interval_text(figure: Interval | None, digits: int = 3) -> str:
    if figure is None:
        return "-"
    point, low, high = figure
    if math.isnan(point):
        return "-"
    if math.isnan(low):
        return fmt(point, digits)
    return f"{fmt(point, digits)} [{fmt(low, digits)}, {fmt(high, digits)}]"


def efficiency_text(figure: Interval | None) -> str:
    if figure is None:
        return "-"

    def one(value: float) -> str:
        if math.isnan(value):
            return "drl flat"
        if value == 0:
            return "not reached"
        if math.isinf(value):
            return "step 0"
        return f"{value:.2f}x"

    point, low, high = figure
    if math.isnan(point):
        return "- (drl's curve does not improve)"
    return f"{one(point)} [{one(low)}, {one(high)}]"


def robustness_text(cell: Cell) -> str:
    if math.isnan(cell.robustness[0]):
        return "n/a (0 without shift)"
    return interval_text(cell.robustness, 2)


def verdict_text(figure: Interval | None) -> str:
    if figure is None:
        return "-"
    word = stats.verdict(figure[1], figure[2], 0.5)
    return f"{interval_text(figure, 2)} {word}"


def machine() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ""
    if hasattr(os, "getloadavg"):
        load = f", load average at the end {os.getloadavg()[0]:.1f}"
    return f"{platform.node()}: {model}, {os.cpu_count()} CPUs, {platform.platform()}{load}"


def table(experiment: Experiment, cells: Sequence[Cell]) -> str:
    """The comparison table: a row per task (its metrics, then with shift), then rows for sample
    efficiency, robustness, safety and interpretability; a column per variant ('not run' where
    a task's own `variants` leave that one out)."""
    by = {(c.task, c.variant): c for c in cells}
    variants = experiment.variants
    lines = [
        "| task / metric | " + " | ".join(variants) + " |",
        "|---|" + "---|" * len(variants),
    ]

    def row(label: str, texts: Sequence[str]) -> None:
        lines.append(f"| {label} | " + " | ".join(texts) + " |")

    for task in experiment.tasks:
        arrow = "higher is better" if task.direction == "up" else "lower is better"
        lines.append(
            f"| **{task.name}** ({task.env}, {task.algo}; {task.metric}: {arrow}) |"
            + " |" * len(variants)
        )

        def each(text: Callable[[str, Cell], str], name: str = task.name) -> list[str]:
            return [text(v, by[(name, v)]) if (name, v) in by else "not run" for v in variants]

        for metric in task.metrics:
            row(metric, each(lambda v, c, m=metric: interval_text(c.metrics[m])))
        row(
            f"{task.metric}, shift {task.shift}",
            each(lambda v, c, m=task.metric: interval_text(c.shifted[m])),
        )

        def versus(v: str, text: str) -> str:
            return "(reference)" if v == "drl" else text

        row("P(better than drl)", each(lambda v, c: versus(v, verdict_text(c.improvement))))
        row(
            "P(better than drl), shift",
            each(lambda v, c: versus(v, verdict_text(c.improvement_shifted))),
        )
        row(
            f"sample efficiency vs drl ({task.efficiency_metric})",
            each(lambda v, c: versus(v, efficiency_text(c.efficiency))),
        )
        worse = "above 1 is better" if task.direction == "up" else "above 1 is worse"
        row(f"robustness (shift / no shift; {worse})", each(lambda v, c: robustness_text(c)))
        row(
            "interventions / 1k steps, shift",
            each(lambda v, c: interval_text(c.interventions, 3)),
        )
        if task.violation is not None:
            row(
                f"violations ({task.violation}) / 1k steps, shift",
                each(lambda v, c: interval_text(c.violations, 3)),
            )
        row(
            "rules / terms",
            each(lambda v, c: f"{c.rules} / {c.terms}" if v != "drl" else "0 / 0"),
        )
        row(
            "decisions with a large fuzzy contribution",
            each(lambda v, c: interval_text(c.large_share, 2)),
        )
    return "\n".join(lines)


def write_results(
    experiment: Experiment,
    out: Path,
    records: Sequence[Record],
    cells: Sequence[Cell],
    overall: Mapping[str, Mapping[str, Interval | None]],
    chosen: Mapping[tuple[str, str], Mapping[str, Any]],
    command: str,
    wall_s: float,
    versions: Mapping[str, str],
    run_times: Mapping[str, float],
    invocations: Sequence[Mapping[str, Any]] = (),
) -> None:
    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    drawn = draw_plots(experiment, out, records, plots)
    seeds = ", ".join(map(str, experiment.seeds))
    s = experiment.statistics
    parts = [
        f"# {experiment.name}: results",
        "",
        f"- command: `{command}`",
        f"- configuration: `{experiment.path}`",
        f"- machine: {machine()}",
        "- versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()),
        f"- wall time of this invocation: {wall_s:,.0f} s; training and evaluation time summed "
        f"over the runs: {sum(run_times.values()):,.0f} s",
        *[
            f"  - invocation finished {i['finished_at']}: {i['wall_s']:,.0f} s, "
            f"{i['runs_now']} runs run, {i['runs_skipped']} already finished"
            for i in invocations
        ],
        f"- seeds per cell: {len(experiment.seeds)} ({seeds}); evaluation episodes are held out "
        "(seed + 10,000 onwards, never a training seed)",
        f"- every figure: interquartile mean over seeds [{s.confidence:.0%} stratified bootstrap "
        f"interval, {s.bootstrap} resamples, seed {s.seed}]; 'better'/'worse' only where the "
        "interval of P(better than drl) excludes 0.5, else 'undecided'",
        "",
        table(experiment, cells),
        "",
        "## Probability of improvement over drl, all tasks (primary metrics, stratified)",
        "",
        "| variant | no shift | with shift |",
        "|---|---|---|",
    ]
    for variant, figures in overall.items():
        on = experiment.tasks_of(variant)
        label = variant
        if len(on) < len(experiment.tasks):
            label += f" ({', '.join(t.name for t in on)} only)"
        parts.append(
            f"| {label} | {verdict_text(figures.get('none'))} | "
            f"{verdict_text(figures.get('shift'))} |"
        )
    if chosen:
        parts += ["", "## Sweep: chosen per variant on the tuning seeds", ""]
        for (task, variant), point in sorted(chosen.items()):
            parts.append(f"- {task} / {variant}: {json.dumps(dict(point)) or '{}'}")
    parts += [
        "",
        "## Reading the rows",
        "",
        "- sample efficiency: DRL-only's steps to reach its own final curve value, over the "
        "variant's steps to reach that value (seed-mean curves, evaluated every `eval_every` "
        "steps); above 1 is faster; 'step 0': already there before training; 'not reached': "
        "never within the budget",
        "- robustness: the primary metric's IQM with the task's shift over its IQM without",
        "- interventions: steps on which the supervisory or safety layer changed the executed "
        "action ('-' for the static rules, whose clipping `fuzzc run` does not count)",
        "- large fuzzy contribution: decisions where the fused action is at least 10% of the "
        "action's half-range away from the actor's own (all of them for the static rules)",
        "",
        "## Plots",
        "",
        *[f"- `{p.relative_to(out)}`" for p in drawn],
        "",
        "## Configuration",
        "",
        "```toml",
        experiment.text.rstrip(),
        "```",
        "",
    ]
    write_atomic(out / "RESULTS.md", "\n".join(parts))
    data = {
        "name": experiment.name,
        "command": command,
        "wall_s": wall_s,
        "versions": dict(versions),
        "seeds": list(experiment.seeds),
        "variants": list(experiment.variants),
        "tasks": [t.name for t in experiment.tasks],
        "cells": [_plain(asdict(c)) for c in cells],
        "overall_improvement": _plain({k: dict(v) for k, v in overall.items()}),
        "chosen": [
            {"task": t, "variant": v, "point": dict(p)} for (t, v), p in sorted(chosen.items())
        ],
        "runs": [_plain(asdict(r)) for r in records],
    }
    write_atomic(out / "results.json", json.dumps(data, indent=1) + "\n")


def _plain(value: Any) -> Any:
    """JSON without NaN or infinity (null and the strings "inf" / "-inf")."""
    if isinstance(value, float):
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


# --------------------------------------------------------------------------------- plots


def _png(figure: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90)
    plt.close(figure)
    write_atomic(path, buffer.getvalue())
    return path


def draw_plots(
    experiment: Experiment, out: Path, records: Sequence[Record], plots: Path
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    drawn = []
    for task in experiment.tasks:
        mine = [r for r in records if r.task == task.name]
        drawn.append(_curves(experiment, task, mine, plots / f"curves_{task.name}.png"))
        drawn.append(_shift_bars(experiment, task, mine, plots / f"shift_{task.name}.png"))
    drawn.append(_profiles(experiment, records, plots / "profiles.png"))
    drawn += _membership(experiment, out, plots)
    return drawn


def _curves(experiment: Experiment, task: Task, records: Sequence[Record], path: Path) -> Path:
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(8, 4.5))
    rng = np.random.default_rng(experiment.statistics.seed)
    for variant in experiment.variants:
        mine = [r for r in records if r.variant == variant]
        if not mine:
            continue
        steps = sorted({s for r in mine for s in r.curve_steps})
        rows = np.array([mean_curve([r], steps, task.metric) for r in mine])
        centre = np.nanmean(rows, axis=0)
        draws = rows[rng.integers(0, len(rows), size=(500, len(rows)))]
        low, high = np.nanpercentile(np.nanmean(draws, axis=1), [2.5, 97.5], axis=0)
        (line,) = axis.plot(steps, centre, label=variant)
        axis.fill_between(steps, low, high, color=line.get_color(), alpha=0.2)
    axis.set_xlabel("environment steps")
    axis.set_ylabel(f"{task.metric} (evaluation, mean over seeds, 95% band)")
    axis.set_title(f"{task.name}: {task.env}")
    axis.legend(fontsize=8, loc="best")
    figure.tight_layout()
    return _png(figure, path)


def _shift_bars(experiment: Experiment, task: Task, records: Sequence[Record], path: Path) -> Path:
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(9, 4.5))
    s = experiment.statistics
    width = 0.38
    for k, shifted in enumerate((False, True)):
        centres, errors = [], [[], []]
        for variant in experiment.variants:
            values = [r.value(task.metric, shifted) for r in records if r.variant == variant]
            values = [v for v in values if not math.isnan(v)]
            point, low, high = (
                stats.iqm_interval(values, s.bootstrap, s.confidence, s.seed)
                if values
                else (math.nan, math.nan, math.nan)
            )
            centres.append(point)
            errors[0].append(max(point - low, 0) if not math.isnan(low) else 0)
            errors[1].append(max(high - point, 0) if not math.isnan(high) else 0)
        x = np.arange(len(experiment.variants)) + (k - 0.5) * width
        label = f"shift {task.shift}" if shifted else "no shift"
        axis.bar(x, centres, width, yerr=errors, capsize=3, label=label)
    axis.set_xticks(
        np.arange(len(experiment.variants)), experiment.variants, rotation=30, ha="right"
    )
    axis.set_ylabel(f"{task.metric} (IQM, 95% interval)")
    axis.set_title(f"{task.name}: before and after the shift")
    axis.legend(fontsize=8)
    figure.tight_layout()
    return _png(figure, path)


def _profiles(experiment: Experiment, records: Sequence[Record], path: Path) -> Path:
    import matplotlib.pyplot as plt

    tasks = experiment.tasks
    figure, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.8), squeeze=False)
    for axis, task in zip(axes[0], tasks, strict=True):
        values = np.array([r.value(task.metric) for r in records if r.task == task.name])
        values = values[~np.isnan(values)]
        if values.size == 0:
            continue
        grid = np.linspace(values.min(), values.max(), 101)
        for variant in experiment.variants:
            mine = np.array(
                [
                    r.value(task.metric)
                    for r in records
                    if r.task == task.name and r.variant == variant
                ]
            )
            mine = mine[~np.isnan(mine)]
            if mine.size == 0:
                continue
            if task.direction == "up":
                share = stats.profile(mine, grid)
            else:  # lower is better: the share of runs at or below each threshold
                share = 1.0 - stats.profile(mine, grid)
            axis.step(grid, share, where="post", label=variant)
        relation = ">" if task.direction == "up" else "<="
        axis.set_xlabel(f"{task.metric} threshold tau")
        axis.set_ylabel(f"share of runs with {task.metric} {relation} tau")
        axis.set_title(task.name, fontsize=10)
    axes[0][-1].legend(fontsize=7, loc="best")
    figure.suptitle("Performance profiles (final evaluation, no shift)", fontsize=10)
    figure.tight_layout()
    return _png(figure, path)


def _membership(experiment: Experiment, out: Path, plots: Path) -> list[Path]:
    """Membership functions before and after learning, for the first seed of each hybrid
    variant whose rules learn (fuzzc.learning.plot_compare draws them)."""
    from fuzzc.errors import FuzzcError
    from fuzzc.language.source import load_system
    from fuzzc.learning.plot_compare import write_comparison

    drawn = []
    seed = experiment.seeds[0]
    for task in experiment.tasks:
        for variant in experiment.variants:
            if variant in ("drl", "rules", "no-mf-learning"):
                continue
            run = out / "runs" / task.name / variant / f"seed{seed}"
            before, after = run / "rules.fz", run / "learned.fz"
            if not (before.exists() and after.exists()):
                continue
            path = plots / f"mf_{task.name}_{variant}.png"
            try:
                write_comparison(load_system(before), load_system(after), path)
            except FuzzcError:
                continue  # nothing drawable (only Takagi-Sugeno outputs, say)
            drawn.append(path)
    return drawn


def run_times(runs: Sequence[Run]) -> dict[str, float]:
    times = {}
    for run in runs:
        marker = run.out / "run.json"
        if marker.exists():
            times[run.label] = float(json.loads(marker.read_text()).get("wall_s", 0.0))
    return times

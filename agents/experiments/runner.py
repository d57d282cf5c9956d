"""`fuzzc experiment`: check everything, run the tuning sweep, run the cells, write the report.

    summary = run_experiment(load_experiment("examples/experiments/tiny.toml"), Path("runs/tiny"))

Each phase goes through `backends.execute`, so an interrupted experiment resumes where it
stopped: finished runs are skipped (`cells.finished`), half-written ones resumed or redone.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fuzzc.agents.experiments import backends, cells, plan, report, results
from fuzzc.agents.experiments.config import Experiment
from fuzzc.errors import FuzzcError
from fuzzc.files import check_writable, write_atomic

Started = Callable[[str, int], None]  # (phase, how many runs), before a phase
Done = Callable[[dict[str, Any]], None]


@dataclass
class Summary:
    out: Path
    runs: int
    trained: int  # runs trained, resumed or evaluated now (not skipped)
    skipped: int
    wall_s: float
    chosen: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    table: str = ""


def check_builds(experiment: Experiment) -> None:
    """Build every (task, variant)'s agent once, so settings, bindings and the rule file fail
    here, naming the task and variant, before anything trains."""
    from fuzzc.agents.train import build_agent
    from fuzzc.language.source import load_system

    for task in experiment.tasks:
        system = load_system(task.rules) if task.rules is not None else None
        for variant in experiment.runs_on(task):
            if variant == "rules":  # the hybrids' builds check the same bindings
                continue
            run = plan.Run(task, variant, 0, Path("unused"), task.steps)
            try:
                config = plan.train_config(run)
                agent = build_agent(config, system if config.rules is not None else None)
                agent.learner.close()
            except FuzzcError as err:
                raise _located(experiment, task.name, variant, err) from None


def _located(experiment: Experiment, task: str, variant: str, err: FuzzcError) -> FuzzcError:
    return FuzzcError(f"{experiment.path}: tasks.{task} ({variant}): {err}", hint=err.hint)


def pending(runs: Sequence[plan.Run]) -> list[plan.Run]:
    return [r for r in runs if not cells.finished(r)]


def run_experiment(
    experiment: Experiment,
    out: Path,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    force: bool = False,
    started: Started | None = None,
    done: Done | None = None,
    command: str = "",
) -> Summary:
    began = time.perf_counter()
    if out.exists() and not out.is_dir():
        raise FuzzcError(f"--out {out}: exists and is not a directory")
    check_builds(experiment)
    workers = workers or experiment.workers or os.cpu_count() or 1
    try:
        out.mkdir(parents=True, exist_ok=True)
        check_writable(out / "results.json")
    except OSError as err:
        raise FuzzcError(f"--out {out}: cannot write there ({err.strerror})") from None
    if force:  # every run is redone: what would let it be skipped, or only evaluated, or resumed
        # goes first (its marker, final evaluations, checkpoint), so a stopped --force resumes
        # as one
        for marker in (*out.glob("runs/**/run.json"), *out.glob("tuning/**/run.json")):
            for name in ("run.json", "evaluation.json", "evaluation_shift.json", "checkpoint.pt"):
                (marker.parent / name).unlink(missing_ok=True)
    counts = {"trained": 0, "skipped": 0}

    def counted(result: dict[str, Any]) -> None:
        counts["skipped" if result["done"] == "skipped" else "trained"] += 1
        if done is not None:
            done(result)

    def phase(name: str, runs: Sequence[plan.Run]) -> None:
        if started is not None:
            started(name, len(runs))
        outcome = backends.execute(runs, workers, backend, address, counted)
        failed = [r for r in outcome if r["done"] == "failed"]
        if failed:
            first = failed[0]
            more = f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""
            raise FuzzcError(f"run {first['label']} failed: {first['error']}{more}")

    tuning = plan.tuning_runs(experiment, out)
    chosen: dict[tuple[str, str], dict[str, Any]] = {}
    if tuning:
        phase("tuning", tuning)
        chosen = results.choose(experiment, tuning)
        write_atomic(
            out / "tuning" / "chosen.json",
            json.dumps([{"task": t, "variant": v, "point": p} for (t, v), p in chosen.items()])
            + "\n",
        )
    main = plan.main_runs(experiment, out, chosen)
    phase("runs", main)
    records, figures = results.all_cells(experiment, main)
    overall = {
        variant: {
            "none": results.overall_improvement(experiment, records, variant, False),
            "shift": results.overall_improvement(experiment, records, variant, True),
        }
        for variant in experiment.variants
        if variant != "drl" and "drl" in experiment.variants
    }
    wall = time.perf_counter() - began
    invocations = _log_invocation(out, command, wall, counts)
    report.write_results(
        experiment,
        out,
        records,
        figures,
        overall,
        chosen,
        command,
        wall,
        versions(backend),
        report.run_times([*tuning, *main]),
        invocations,
    )
    return Summary(
        out,
        len(tuning) + len(main),
        counts["trained"],
        counts["skipped"],
        wall,
        chosen,
        report.table(experiment, figures),
    )


def _log_invocation(
    out: Path, command: str, wall: float, counts: dict[str, int]
) -> list[dict[str, Any]]:
    """DIR/invocations.json: every invocation's wall time and what it ran, so the report of a
    resumed experiment still says how long the whole took."""
    path = out / "invocations.json"
    try:
        logged = json.loads(path.read_text(encoding="utf-8")) if path.exists() else []
    except ValueError:
        logged = []
    logged.append(
        {
            "finished_at": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
            "command": command,
            "wall_s": round(wall, 1),
            "runs_now": counts["trained"],
            "runs_skipped": counts["skipped"],
        }
    )
    write_atomic(path, json.dumps(logged, indent=1) + "\n")
    return logged


def versions(backend: str) -> dict[str, str]:
    import scipy

    from fuzzc.agents.train import versions as train_versions

    found = {**train_versions(), "scipy": scipy.__version__}
    if backend == "ray":
        import ray

        found["ray"] = ray.__version__
    return found

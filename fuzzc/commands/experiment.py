"""CLI command: `fuzzc experiment CONFIG.toml` (tasks x variants x seeds, statistics, report).

A thin wrapper: the work is in `fuzzc.agents.experiments`.
"""

from __future__ import annotations

import shlex
from enum import Enum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from fuzzc.commands.common import Debug, console, err_console, flag, reporting


class Backend(str, Enum):
    local = "local"
    ray = "ray"


def experiment(
    config: Annotated[Path, typer.Argument(help="The experiment's TOML configuration.")],
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="The experiment directory (default: runs/<name>)."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option("--workers", "-j", help="Runs at a time (default: the config's, or CPUs)."),
    ] = None,
    backend: Annotated[
        Backend, typer.Option("--backend", help="Local worker processes, or Ray tasks.")
    ] = Backend.local,
    ray_address: Annotated[
        str | None,
        typer.Option("--ray-address", help="A Ray cluster to join (default: a local instance)."),
    ] = None,
    dry_run: Annotated[
        bool, flag("--dry-run", help="Check the configuration and list the runs; run nothing.")
    ] = False,
    force: Annotated[bool, flag("--force", help="Redo every run, finished or not.")] = False,
    quiet: Annotated[bool, flag("--quiet", "-q", help="No progress bar.")] = False,
    debug: Debug = False,
) -> None:
    """Run an experiment: every task x variant x seed as a `fuzzc train` run, then RESULTS.md.

    Example: fuzzc experiment examples/experiments/quick.toml --out runs/quick --workers 2
    """
    with reporting(debug):
        from fuzzc.agents.experiments import plan
        from fuzzc.agents.experiments.config import load_experiment
        from fuzzc.agents.experiments.runner import check_builds, pending, run_experiment
        from fuzzc.errors import FuzzcError

        if workers is not None and workers < 1:
            raise FuzzcError("--workers must be at least 1")
        if ray_address is not None and backend is not Backend.ray:
            raise FuzzcError("--ray-address needs --backend ray")
        settings = load_experiment(config)
        out = out or Path("runs") / settings.name
        if dry_run:
            check_builds(settings)
            tuning = plan.tuning_runs(settings, out)
            main = plan.main_runs(settings, out, {})
            left = len(pending(tuning)) + len(pending(main))
            fewer = " (fewer on some tasks)" if any(t.variants for t in settings.tasks) else ""
            console.print(
                f"{config}: {len(settings.tasks)} tasks x {len(settings.variants)} variants"
                f"{fewer} x {len(settings.seeds)} seeds = {len(main)} runs, {len(tuning)} "
                "tuning runs; "
                f"{left} to do in {out}",
                markup=False,
            )
            for task in settings.tasks:
                console.print(
                    f"  {task.name}: {task.env} {task.algo}, {task.steps:,} steps, "
                    f"{task.metric} {task.direction}, shift {task.shift}, "
                    f"{len(settings.runs_on(task))} variants",
                    markup=False,
                )
            return
        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:,.0f}/{task.total:,.0f} runs"),
            TextColumn("{task.fields[last]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        hidden = quiet or not err_console.is_terminal
        progress = Progress(*columns, console=err_console, disable=hidden)
        state: dict[str, Any] = {"task": None, "done": 0, "total": 0}

        def started(phase: str, total: int) -> None:
            state["task"] = progress.add_task(phase, total=total, last="")
            state["total"] += total

        def done(result: dict[str, Any]) -> None:
            state["done"] += 1
            progress.update(state["task"], advance=1, last=f"{result['label']} {result['done']}")

        words = ["fuzzc", "experiment", str(config), "--out", str(out)]
        words += ["--workers", str(workers)] if workers else []
        words += ["--backend", backend.value] if backend is not Backend.local else []
        words += ["--ray-address", ray_address] if ray_address else []
        command = shlex.join(words + (["--force"] if force else []))
        try:
            with progress:
                summary = run_experiment(
                    settings,
                    out,
                    workers=workers,
                    backend=backend.value,
                    address=ray_address,
                    force=force,
                    started=started,
                    done=done,
                    command=command,
                )
        except KeyboardInterrupt:
            err_console.print(
                f"interrupted: {state['done']} runs finished this time; "
                f"rerun the same command to resume ({out})",
                style="red",
                markup=False,
            )
            raise typer.Exit(130) from None
        console.print(
            f"{summary.runs} runs ({summary.trained} run now, {summary.skipped} already "
            f"finished) in {summary.wall_s:,.0f} s; {out / 'RESULTS.md'}",
            markup=False,
        )


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("experiment")(experiment)

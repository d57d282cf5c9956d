"""CLI commands: runs (`fuzzc run`: drive an environment with the compiled rules alone)."""

from __future__ import annotations

import json
import math
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from fuzzc.commands.common import (
    Debug,
    EnvKwargs,
    check_writable,
    console,
    err_console,
    flag,
    parse_env_kwargs,
    reporting,
    write_atomic,
)


class Mode(str, Enum):
    exact = "exact"
    smooth = "smooth"


class Shift(str, Enum):
    none = "none"
    drift = "drift"
    abrupt = "abrupt"
    both = "both"


def _format(value: float) -> str:
    if math.isnan(value):
        return "-"
    return f"{value:,.3f}" if abs(value) < 1000 else f"{value:,.1f}"


def run(
    rules: Annotated[Path, typer.Argument(help="The .fz rule file.")],
    env: Annotated[
        str | None,
        typer.Option("--env", help="Environment id (default: the file's `environment`)."),
    ] = None,
    episodes: Annotated[int, typer.Option("--episodes", "-n", help="How many episodes.")] = 10,
    seed: Annotated[int, typer.Option("--seed", help="Episode i is reset with seed S + i.")] = 0,
    shift: Annotated[
        Shift, typer.Option("--shift", help="The environment's shift schedule.")
    ] = Shift.none,
    mode: Annotated[Mode, typer.Option("--mode", help="How the rules are compiled.")] = Mode.exact,
    env_kwarg: EnvKwargs = None,
    blend: Annotated[
        bool,
        flag(
            "--blend",
            help="Evaluate every rule block as one fuzzylite controller, ignoring roles "
            "(default: gating and supervisory blocks act as a hybrid agent executes them).",
        ),
    ] = False,
    output: Annotated[
        Path | None,
        typer.Option("--output", "-o", help="Also write every episode's metrics as JSON here."),
    ] = None,
    debug: Debug = False,
) -> None:
    """Drive an environment with the rules alone and print its episode metrics.

    Example: fuzzc run rules/control.fz --env fuzzc/DriftCartPole-v0 --episodes 20 --shift drift
    """
    with reporting(debug):
        from fuzzc.agents.episodes import run_rules
        from fuzzc.api import load_system, read_source
        from fuzzc.errors import FuzzcError

        if output is not None:  # before the episodes, so that they are not run for nothing
            check_writable(output)
        system = load_system(rules)
        try:
            columns = (SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn())
            quiet = not err_console.is_terminal  # no progress line in logs or pipes
            with Progress(*columns, transient=True, console=err_console, disable=quiet) as progress:
                task = progress.add_task(f"0/{episodes} episodes done", total=None)

                def show(step: int, finished: int) -> None:
                    progress.update(task, description=f"step {step}: {finished}/{episodes} done")

                report = run_rules(
                    system,
                    env,
                    episodes=episodes,
                    seed=seed,
                    shift=shift.value,
                    mode=mode.value,
                    env_kwargs=parse_env_kwargs(env_kwarg or []),
                    on_step=show,
                    roles=not blend,
                )
        except FuzzcError as err:  # a binding error points into the file: show the line
            if err.source is None and err.span is not None and err.span.file == str(rules):
                err.source = read_source(rules)
            raise
        table = Table(
            title=f"{rules}: {report.env_id}, {episodes} episodes, shift={report.shift}, "
            f"seeds {seed}..{seed + episodes - 1}"
        )
        table.add_column("metric")
        table.add_column("mean", justify="right")
        table.add_column("std", justify="right")
        table.add_column("episodes", justify="right")
        for name, (mean, std, count) in report.summary().items():
            table.add_row(name, _format(mean), _format(std), str(count))
        console.print(table)
        if output is not None:
            data = {
                "rules": str(rules),
                "mode": mode.value,
                "roles": not blend,
                **report.to_data(),
            }
            write_atomic(output, json.dumps(data, indent=2) + "\n")


def envs() -> None:
    """List the environments rules can run on: their features, actions and episode metrics.

    Example: fuzzc envs
    """
    from fuzzc.environments import ACTIONS, FEATURES, METRICS

    table = Table(
        title="fuzzc environments (bind inputs with `from FEATURE`, outputs with `to action N`)"
    )
    table.add_column("environment")
    table.add_column("features")
    table.add_column("actions")
    table.add_column("metrics")
    for env_id, features in FEATURES.items():
        actions = ", ".join(f"{i}: {name}" for i, name in enumerate(ACTIONS[env_id]))
        table.add_row(env_id, ", ".join(features), actions, ", ".join(METRICS[env_id]))
    console.print(table)


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("run")(run)
    app.command("envs")(envs)

"""CLI commands: `fuzzc train` (a hybrid or DRL-only agent into a run directory), `fuzzc evaluate`.

Thin wrappers: the work is in `fuzzc.agents.train`.
"""

from __future__ import annotations

import json
import math
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from fuzzc.commands.common import (
    Debug,
    EnvKwargs,
    console,
    err_console,
    flag,
    parse_env_kwargs,
    reporting,
)


class Algo(str, Enum):
    ppo = "ppo"
    sac = "sac"


class Role(str, Enum):
    advisory = "advisory"
    gating = "gating"
    supervisory = "supervisory"


class Fusion(str, Enum):
    additive = "additive"
    multiplicative = "multiplicative"
    mixture = "mixture"
    selector = "selector"


class Shift(str, Enum):
    none = "none"
    drift = "drift"
    abrupt = "abrupt"
    both = "both"


class Schedule(str, Enum):
    fixed = "fixed"
    linear = "linear"
    learned = "learned"


def _number(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:,.3f}" if abs(value) < 1000 else f"{value:,.1f}"
    return str(value)


def evaluation_table(evaluation: dict[str, Any], title: str) -> Table:
    table = Table(title=title)
    table.add_column("metric")
    table.add_column("mean", justify="right")
    table.add_column("std", justify="right")
    table.add_column("episodes", justify="right")
    for name, row in evaluation["metrics"].items():
        table.add_row(name, _number(row["mean"]), _number(row["std"]), str(row["episodes"]))
    table.add_row("intervention share", _number(float(evaluation["intervention_share"])), "", "")
    contribution = float(evaluation.get("fuzzy_contribution", 0.0))
    table.add_row("fuzzy contribution", _number(contribution), "", "")
    return table


def train(
    out: Annotated[Path, typer.Option("--out", "-o", help="The run directory to create.")],
    env: Annotated[
        str | None,
        typer.Option("--env", help="Environment id (fuzzc/... or any Gymnasium id)."),
    ] = None,
    rules: Annotated[
        Path | None, typer.Option("--rules", help="The .fz rules to fuse (none: DRL only).")
    ] = None,
    algo: Annotated[Algo, typer.Option("--algo", help="The learner.")] = Algo.ppo,
    role: Annotated[
        Role | None, typer.Option("--role", help="Give every rule block this role.")
    ] = None,
    fusion: Annotated[
        Fusion | None, typer.Option("--fusion", help="Advisory fusion (default: the file's).")
    ] = None,
    steps: Annotated[int, typer.Option("--steps", help="Environment steps in all.")] = 20_000,
    seed: Annotated[int, typer.Option("--seed", help="Seeds networks, rules and envs.")] = 0,
    n_envs: Annotated[int, typer.Option("--n-envs", help="Parallel environments.")] = 4,
    shift: Annotated[
        Shift, typer.Option("--shift", help="The fuzzc environment's shift schedule.")
    ] = Shift.none,
    env_kwarg: EnvKwargs = None,
    learn_fuzzy: Annotated[
        bool,
        flag("--learn-fuzzy/--no-learn-fuzzy", help="Train what the rules mark `learn`."),
    ] = True,
    beta: Annotated[float, typer.Option("--beta", help="Weight of L_reg on the sets.")] = 0.01,
    eta: Annotated[float, typer.Option("--eta", help="Weight of L_interp (rule weights).")] = 0.001,
    fuzzy_lr: Annotated[
        float | None, typer.Option("--fuzzy-lr", help="Rate of the fuzzy parameters.")
    ] = None,
    weight: Annotated[float, typer.Option("--weight", help="Fusion weight lambda.")] = 1.0,
    weight_schedule: Annotated[
        Schedule, typer.Option("--weight-schedule", help="lambda fixed, linear, or learned.")
    ] = Schedule.fixed,
    weight_final: Annotated[
        float, typer.Option("--weight-final", help="lambda at the end of a linear schedule.")
    ] = 0.0,
    critic_warmup: Annotated[
        int, typer.Option("--critic-warmup", help="Steps in which only the critic learns.")
    ] = 0,
    warm_start: Annotated[
        bool,
        flag("--warm-start/--no-warm-start", help="Rules as written, actor head at zero."),
    ] = True,
    init_from: Annotated[
        Path | None, typer.Option("--init-from", help="Start from an earlier run's networks.")
    ] = None,
    intervention_penalty: Annotated[
        float, typer.Option("--intervention-penalty", help="Reward cost per shielded step.")
    ] = 0.0,
    checkpoint_every: Annotated[
        int, typer.Option("--checkpoint-every", help="Steps between checkpoints (0: the end).")
    ] = 0,
    threads: Annotated[
        int, typer.Option("--threads", help="torch threads (1 keeps runs bit-reproducible).")
    ] = 1,
    eval_episodes: Annotated[
        int, typer.Option("--eval-episodes", help="Episodes of the final evaluation.")
    ] = 10,
    eval_every: Annotated[
        int,
        typer.Option(
            "--eval-every", help="Steps between curve evaluations (evaluations.csv; 0: none)."
        ),
    ] = 0,
    curve_episodes: Annotated[
        int, typer.Option("--curve-episodes", help="Episodes per curve evaluation.")
    ] = 5,
    verify: Annotated[
        bool,
        flag(
            "--verify",
            help="Refuse learned rules that lose a property the expert rules prove (fuzzc verify).",
        ),
    ] = False,
    verify_warn: Annotated[
        bool, flag("--verify-warn", help="As --verify, but only warn and keep learned.fz.")
    ] = False,
    resume: Annotated[
        bool, flag("--resume", help="Continue the run in --out (with its own settings).")
    ] = False,
    force: Annotated[
        bool, flag("--force", help="Replace the run already in --out (its files only).")
    ] = False,
    quiet: Annotated[bool, flag("--quiet", "-q", help="No progress bar.")] = False,
    debug: Debug = False,
) -> None:
    """Train an agent, fused with rules when --rules is given, into a run directory.

    Example: fuzzc train --env fuzzc/DriftPendulum-v0 --rules rules/pendulum.fz -o runs/pendulum
    """
    with reporting(debug):
        from fuzzc.agents.train import TrainConfig
        from fuzzc.agents.train import train as run_training
        from fuzzc.errors import FuzzcError

        if env is None and not resume:
            raise FuzzcError("--env is required (except with --resume)")
        if rules is not None and not resume:
            from fuzzc.api import load_system

            load_system(rules)  # a bad rule file is refused before --out is created
        config = TrainConfig(
            env_id=env or "",
            out=out,
            algo=algo.value,
            rules=rules,
            role=role.value if role else None,
            fusion=fusion.value if fusion else None,
            steps=steps,
            seed=seed,
            n_envs=n_envs,
            shift=shift.value,
            env_kwargs=parse_env_kwargs(env_kwarg or []),
            learn_fuzzy=learn_fuzzy,
            beta=beta,
            eta=eta,
            fuzzy_lr=fuzzy_lr,
            weight=weight,
            weight_schedule=weight_schedule.value,
            weight_final=weight_final,
            critic_warmup=critic_warmup,
            warm_start=warm_start,
            init_from=init_from,
            intervention_penalty=intervention_penalty,
            checkpoint_every=checkpoint_every,
            eval_episodes=eval_episodes,
            eval_every=eval_every,
            curve_episodes=curve_episodes,
            threads=threads,
            verify="warn" if verify_warn else "refuse" if verify else "off",
        )
        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
            TextColumn("{task.fields[status]}"),
            TimeRemainingColumn(),
        )
        hidden = quiet or not err_console.is_terminal
        try:
            with Progress(*columns, console=err_console, disable=hidden, transient=True) as bar:
                task = bar.add_task("training", total=steps, status="")

                def show(row: dict[str, Any]) -> None:
                    status = (
                        f"episodes {row['episodes']}  return {_number(row['return_mean'])}  "
                        f"{row['steps_per_second']:,.0f} steps/s"
                    )
                    bar.update(task, completed=row["step"], status=status)

                summary = run_training(
                    config, resume=resume, progress=show, argv=sys.argv, force=force
                )
        except KeyboardInterrupt:
            checkpoint = out / "checkpoint.pt"
            where = (
                f"{checkpoint} holds the last checkpoint"
                if checkpoint.exists()
                else ("no checkpoint was written yet (see --checkpoint-every)")
            )
            err_console.print(
                f"interrupted: {where}; continue with `fuzzc train --out {out} --resume`",
                style="red",
                markup=False,
            )
            raise typer.Exit(130) from None
        console.print(
            evaluation_table(
                summary.evaluation,
                f"{out}: {summary.steps:,} steps, {summary.episodes:,} episodes; "
                f"evaluation over {summary.evaluation['episodes']} episodes",
            )
        )
        if summary.learned is not None:
            console.print(f"learned rules: {summary.learned}")
        if summary.broken:
            err_console.print(
                f"warning: learning broke {len(summary.broken)} guarantee(s) the expert rules "
                f"prove: {'; '.join(summary.broken)} (see {out / 'verification.json'})",
                style="yellow",
                markup=False,
            )
        elif config.verify != "off" and summary.learned is not None:
            console.print(
                f"verified: the learned rules keep every guarantee ({out}/verification.json)"
            )


def evaluate(
    run: Annotated[Path, typer.Argument(help="A run directory written by `fuzzc train`.")],
    episodes: Annotated[int, typer.Option("--episodes", "-n", help="How many episodes.")] = 10,
    seed: Annotated[int, typer.Option("--seed", help="Episode i is reset with seed S + i.")] = 0,
    shift: Annotated[
        Shift | None, typer.Option("--shift", help="Shift schedule (default: the run's).")
    ] = None,
    as_json: Annotated[bool, flag("--json", help="Print the evaluation as JSON.")] = False,
    debug: Debug = False,
) -> None:
    """Evaluate a trained run: the environment's metrics and the shield's share of steps.

    Example: fuzzc evaluate runs/pendulum --episodes 20 --shift drift
    """
    with reporting(debug):
        from fuzzc.agents.train import evaluate_agent, load_run

        config, agent = load_run(run)
        result = evaluate_agent(agent, config, episodes, seed, shift=shift.value if shift else None)
        agent.learner.close()
        if as_json:
            sys.stdout.write(json.dumps(result, indent=2) + "\n")
            return
        title = f"{run}: {config.env_id}, {episodes} episodes, shift={result['shift']}"
        console.print(evaluation_table(result, title))


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("train")(train)
    app.command("evaluate")(evaluate)

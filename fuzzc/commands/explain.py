"""CLI commands: `fuzzc explain` (why a rule file or a trained hybrid acted) and `fuzzc record`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Group
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from fuzzc.commands.common import (
    Debug,
    check_writable,
    console,
    flag,
    load_any,
    notes_from_warnings,
    reporting,
    stdout_write,
    write_atomic,
)
from fuzzc.errors import FuzzcError

Values = Annotated[
    list[str] | None,
    typer.Option("--set", metavar="NAME=VALUE", help="A rule file's input value (repeat)."),
]


def _fmt(value: float | None) -> str:
    return "" if value is None else f"{value:.4g}"


def _rule_tables(decision: Any, outputs_title: str = "output") -> list[Table]:
    inputs = Table(title="inputs")
    for column in ("input", "value", "top terms"):
        inputs.add_column(column)
    for i in decision.inputs:
        top = ", ".join(f"{t} {d:.3f}" for t, d in i.top(3)) or "(no term)"
        inputs.add_row(i.name, f"{i.value:.4g} {i.unit}".strip(), top)
    rules = Table(title="rules that fired, strongest first")
    for column in ("rule", "line", "strength", "share of each output", "text"):
        rules.add_column(column, overflow="fold")
    for r in decision.fired:
        shares = ", ".join(f"{o} {s:.0%}" for o, s in r.shares.items())
        rules.add_row(r.label, str(r.line or ""), f"{r.strength:.3f}", shares, r.text)
    outputs = Table(title="outputs")
    for column in (outputs_title, "value", "default used"):
        outputs.add_column(column)
    for o in decision.outputs:
        outputs.add_row(o.name, _fmt(o.value), "yes" if o.default_used else "")
    tables = [inputs, rules, outputs]
    if decision.safety:
        safety = Table(title="safety constraints")
        for column in ("constraint", "line", "condition", "before", "after", "acted"):
            safety.add_column(column)
        for s in decision.safety:
            safety.add_row(
                s.label,
                str(s.line or ""),
                "always" if s.condition is None else f"{s.condition:.3f}",
                _fmt(s.before),
                _fmt(s.after),
                f"[yellow]yes ({s.change:+.4g})[/yellow]" if s.acted else "",
            )
        tables.append(safety)
    return tables


def _agent_tables(decision: Any) -> list[Table]:
    stages = Table(
        title=f"the action (fusion {decision.fusion}, lambda {decision.weight:.4g}"
        + (f", alpha {decision.alpha:.3f})" if decision.alpha is not None else ")")
    )
    for column in (
        "action",
        "actor",
        "fuzzy F",
        "fused",
        "contribution",
        "gate",
        "override",
        "executed",
    ):
        stages.add_column(column, justify="right")
    for a in decision.actions:
        stages.add_row(
            f"{a.action} ({a.output})" if a.output else str(a.action),
            _fmt(a.proposal),
            _fmt(a.advisory),
            _fmt(a.fused),
            f"{a.contribution:+.4g}",
            _fmt(a.gate),
            _fmt(a.supervisory) if a.overridden else "",
            _fmt(a.executed),
        )
    shield = Table(title="supervisory overrides and safety clips")
    for column in ("by", "action", "change"):
        shield.add_column(column)
    for r in decision.interventions:
        shield.add_row(str(r["by"]), str(r["action"]), f"{float(r['change']):+.4g}")
    if not decision.interventions:
        shield.add_row("(none)", "", "")
    return [stages, shield, *_rule_tables(decision.rules, "output@role")]


def _global_tables(view: Any) -> list[Table]:
    usage = Table(
        title=f"rule usage over {view.episodes} episodes, {view.steps} steps (seed {view.seed})"
    )
    for column in ("rule", "line", "fired", "share", "mean strength", "moved", "text"):
        usage.add_column(column, overflow="fold")
    for r in view.usage.rows():
        usage.add_row(
            r["rule"],
            str(r["line"] or ""),
            str(r["fired"]),
            f"{r['fired_share']:.0%}",
            f"{r['mean_strength']:.3f}",
            f"{r['moved']:.4f}",
            r["text"],
        )
    never = Table(title="rules that never fired (candidates to delete)")
    never.add_column("rule")
    for label in view.usage.never_fired or ["(none)"]:
        never.add_row(label)
    shield = Table(title="interventions")
    for column in ("by", "steps", "mean |change|", "max |change|"):
        shield.add_column(column)
    for by, e in view.interventions.items():
        shield.add_row(
            by, str(int(e["count"])), f"{e['mean_change']:.4g}", f"{e['max_change']:.4g}"
        )
    if not view.interventions:
        shield.add_row("(none)", "", "", "")
    return [usage, never, shield]


def explain_command(
    target: Annotated[
        Path, typer.Argument(help="A rule file (.fz, .fll, .fis, .fcl, .pt) or a run directory.")
    ],
    sets: Values = None,
    obs: Annotated[
        list[str] | None,
        typer.Option(
            "--obs",
            metavar="NAME=VALUE",
            help="A run's state by hand: every obs[i] and every feature the rules read (repeat).",
        ),
    ] = None,
    episode: Annotated[
        int | None, typer.Option("--episode", help="A run: this evaluation episode (from 0).")
    ] = None,
    step: Annotated[
        int | None, typer.Option("--step", help="A run: this step of --episode (from 0).")
    ] = None,
    episodes: Annotated[
        int, typer.Option("--episodes", help="A run's global view over N evaluation episodes.")
    ] = 5,
    max_steps: Annotated[
        int | None, typer.Option("--max-steps", help="Global view: at most N steps an episode.")
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(
            "--seed",
            help="Episode i resets with seed S + i (default: the run's own "
            "evaluation seed, its seed + 10000).",
        ),
    ] = None,
    as_json: Annotated[bool, flag("--json", help="Print JSON instead of tables.")] = False,
    html: Annotated[
        Path | None, typer.Option("--html", help="Also write a self-contained HTML report.")
    ] = None,
    mode: Annotated[str, typer.Option("--mode", help="A rule file: exact or smooth.")] = "exact",
    debug: Debug = False,
) -> None:
    """Why the rules (or a trained hybrid) gave this output: memberships, rules fired, shares.

    Examples:
      fuzzc explain rules/nav.fz --set distance=3 --set heading=0.4 --set clearance=0.3 ...
      fuzzc explain runs/cartpole --episode 0 --step 40
      fuzzc explain runs/cartpole --episodes 10 --html report.html
    """
    with reporting(debug):
        if html is not None:
            check_writable(html)
        if target.is_dir():
            if sets:
                raise FuzzcError(
                    f"{target}: a directory; --set is for a rule file",
                    hint="a run directory takes --obs or --episode/--step",
                )
            data, tables, page = _explain_run(
                target, obs or [], episode, step, episodes, max_steps, seed, html is not None
            )
        else:
            if obs or episode is not None or step is not None:
                raise FuzzcError(
                    f"{target}: --obs, --episode and --step are for a run directory",
                    hint="a rule file takes --set name=value",
                )
            data, tables, page = _explain_file(target, sets or [], mode, html is not None)
        if html is not None:
            write_atomic(html, page or "")
        if as_json:
            stdout_write(json.dumps(data, indent=2) + "\n")
        else:
            parts: list[Any] = []
            for table in tables:  # titles above, unwrapped: a narrow table would fold its title
                parts += [Text(str(table.title or ""), style="bold"), table]
                table.title = None
            console.print(Panel(Group(*parts), title=str(target), expand=False))
            if html is not None:
                console.print(f"wrote {html}")


def _explain_file(
    path: Path, sets: list[str], mode: str, page: bool
) -> tuple[dict[str, Any], list[Table], str | None]:
    from fuzzc.analysis.explain import explain, parse_values

    if mode not in ("exact", "smooth"):
        raise FuzzcError(f"--mode: expected exact or smooth, got {mode!r}")
    system = load_any(path)
    if not sets:
        raise FuzzcError(
            "nothing to explain",
            hint="give every input: " + " ".join(f"--set {v.name}=..." for v in system.inputs),
        )
    values = parse_values(sets, [v.name for v in system.inputs])
    with notes_from_warnings():
        decision = explain(system, values, mode)
    text = None
    if page:
        from fuzzc.analysis.report import Heading, Image, decision_tables, membership_png, render

        text = render(
            f"fuzzc explain {path.name}",
            [
                Heading(f"{system.name}: one decision"),
                *decision_tables(decision),
                Image("membership functions, dashed at the input", membership_png(system, values)),
            ],
        )
    return decision.to_data(), _rule_tables(decision), text


def _explain_run(
    out: Path,
    obs: list[str],
    episode: int | None,
    step: int | None,
    episodes: int,
    max_steps: int | None,
    seed: int | None,
    page: bool,
) -> tuple[dict[str, Any], list[Table], str | None]:
    from fuzzc.agents import explain as agent_explain
    from fuzzc.agents.train import load_run

    if (episode is None) != (step is None):
        raise FuzzcError("--episode and --step go together")
    if obs and episode is not None:
        raise FuzzcError("give either --obs or --episode/--step, not both")
    if max_steps is not None and max_steps < 1:
        raise FuzzcError("--max-steps must be at least 1")
    config, agent = load_run(out)
    start = config.seed + 10_000 if seed is None else seed
    rules = None
    if agent.layer is not None:
        rules = agent_explain.learned_rules(agent)
    with notes_from_warnings():
        if obs:
            decision = agent_explain.decision_at(agent, config, _pairs(obs))
        elif episode is not None and step is not None:
            decision = agent_explain.find_step(agent, config, episode, step, start).decision
        else:
            view = agent_explain.global_view(agent, config, episodes, start, max_steps)
            text = None
            if page:
                from fuzzc.analysis.report import render

                text = render(f"fuzzc explain {out.name}", agent_explain.global_blocks(view, rules))
            return view.to_data(), _global_tables(view), text
    text = None
    if page:
        from fuzzc.analysis.report import render

        text = render(f"fuzzc explain {out.name}", agent_explain.decision_blocks(decision, rules))
    return decision.to_data(), _agent_tables(decision), text


def _pairs(items: list[str]) -> dict[str, float]:
    import math

    values: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep:
            raise FuzzcError(f"--obs {item!r}: expected name=value")
        try:
            value = float(text)
        except ValueError:
            raise FuzzcError(f"--obs {name}={text}: {text!r} is not a number") from None
        if math.isnan(value):
            raise FuzzcError(f"--obs {name}={text}: not a number")
        values[name.strip()] = value
    return values


def record_command(
    run: Annotated[Path, typer.Argument(help="A run directory (from fuzzc train).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="The .gif (or .mp4) to write.")],
    episodes: Annotated[int, typer.Option("--episodes", help="Evaluation episodes.")] = 1,
    max_steps: Annotated[
        int | None, typer.Option("--max-steps", help="At most N steps an episode.")
    ] = None,
    every: Annotated[int, typer.Option("--every", help="Keep every Nth frame.")] = 1,
    fps: Annotated[int, typer.Option("--fps", help="Frames per second.")] = 25,
    seed: Annotated[
        int | None, typer.Option("--seed", help="Episode i resets with seed S + i.")
    ] = None,
    debug: Debug = False,
) -> None:
    """Film a trained run's evaluation episodes with the rules firing most written on each frame.

    Example: fuzzc record runs/cartpole --episodes 1 -o cartpole.gif
    """
    from fuzzc.agents import explain as agent_explain
    from fuzzc.agents.train import load_run

    with reporting(debug):
        suffix = output.suffix.lower()
        if suffix not in (".gif", ".mp4"):
            raise FuzzcError(f"-o {output}: write a .gif or an .mp4")
        if fps < 1:
            raise FuzzcError("--fps must be at least 1")
        if max_steps is not None and max_steps < 1:
            raise FuzzcError("--max-steps must be at least 1")
        check_writable(output)
        config, agent = load_run(run)
        start = config.seed + 10_000 if seed is None else seed
        with notes_from_warnings():
            frames = agent_explain.record_frames(
                agent, config, episodes, start, max_steps=max_steps, every=every
            )
        write_atomic(output, agent_explain.encode(frames, suffix, fps))
        console.print(f"wrote {output} ({len(frames)} frames)")


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("explain")(explain_command)
    app.command("record")(record_command)

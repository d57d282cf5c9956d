"""`fuzzc verify`: proofs or counterexamples for a rule file's output ranges and safety promises."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from fuzzc.commands.common import Debug, console, err_console, flag, load_any, reporting
from fuzzc.errors import FuzzcError

PREFIX = "system property safety "


def _boxes(values: list[str]) -> dict[str, tuple[float, float]]:
    found: dict[str, tuple[float, float]] = {}
    for item in values:
        name, sep, bounds = item.partition("=")
        lo, colon, hi = bounds.partition(":")
        try:
            if not (sep and colon and name):
                raise ValueError
            found[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise FuzzcError(
                f"--box {item!r}: expected NAME=LO:HI", hint="for example --box clearance=0:1"
            ) from None
    return found


def parse_property(text: str) -> Any:
    """A property in safety-constraint syntax: `[if COND then] OUTPUT <= v` (or >= v, in [a, b])."""
    from fuzzc.language.parser import parse

    try:
        system = parse(PREFIX + text + " end", "--property")
    except FuzzcError as err:
        raise FuzzcError(f"--property {text!r}: {err.message}", None, hint=err.hint) from None
    if len(system.safety) != 1:
        raise FuzzcError(
            f"--property {text!r}: expected one property",
            hint="for example --property 'if clearance is near then acceleration <= 0'",
        )
    return system.safety[0]


def _check_names(system: Any, constraint: Any, text: str) -> None:
    from fuzzc import ir

    outputs = [o.name for o in system.outputs]
    if constraint.output not in outputs:
        raise FuzzcError(
            f"--property {text!r}: {constraint.output!r} is not an output "
            f"(outputs: {', '.join(outputs)})"
        )
    if constraint.condition is None:
        return
    for p in ir.propositions(constraint.condition):
        try:
            variable = system.input(p.variable)
        except KeyError:
            inputs = ", ".join(v.name for v in system.inputs)
            raise FuzzcError(
                f"--property {text!r}: the condition reads {p.variable!r}, which is not an input "
                f"(inputs: {inputs})"
            ) from None
        if p.term is not None and p.term not in [t.name for t in variable.terms]:
            terms = ", ".join(t.name for t in variable.terms)
            raise FuzzcError(
                f"--property {text!r}: input {p.variable!r} has no term {p.term!r} (terms: {terms})"
            )


def action_bounds(system: Any) -> tuple[dict[str, tuple[float, float]] | None, bool, str]:
    """The action bounds of each output that drives an action of the file's environment."""
    if system.environment is None:
        return None, False, "no environment: any actor value, no action bounds"
    import gymnasium as gym

    import fuzzc.agents.envs  # noqa: F401  (registers fuzzc/)
    from fuzzc.agents.controller import output_bounds

    try:
        env = gym.make(system.environment)
    except Exception as err:  # an unknown id, a missing optional dependency
        return None, False, f"environment {system.environment} unavailable ({err}): no bounds"
    space, observations = env.action_space, env.observation_space
    env.close()
    bounds, discrete = output_bounds(system, system.environment, observations, space)
    return bounds, discrete, f"action bounds of {system.environment}"


def confirm_with_shield(system: Any, results: list[Any]) -> None:
    """Re-run each refuted supervisory guarantee through the agents' own shield
    (`FuzzyLayer.shield`); a counterexample it does not reproduce becomes `unknown`."""
    import gymnasium as gym
    import torch

    from fuzzc.agents.fusion import FuzzyLayer

    env = gym.make(system.environment)
    space = env.action_space
    env.close()
    layer = FuzzyLayer.build(system, system.environment, space)
    outputs = [o.name for o in system.outputs]
    constraints = {c.name or f"safety {k + 1}": c for k, c in enumerate(system.safety)}
    for r in results:
        if r.verdict != "refuted" or r.counterexample is None:
            continue
        label = r.name.rsplit(" (", 1)[0]
        constraint = constraints[label]
        output = constraint.output
        dim = layer.binding.actions[outputs.index(output)]
        x = torch.tensor([[r.counterexample[v.name] for v in system.inputs]], dtype=torch.float32)
        advice = layer.advise(x)
        action = torch.zeros((1, layer.action_dim))
        action[0, dim] = r.witness[f"actor {output}"]
        executed = float(layer.shield(action, advice).executed[0, dim])
        lo, hi = constraint.bounds
        if constraint.op == "<=":
            broken = executed > hi
        elif constraint.op == ">=":
            broken = executed < lo
        else:
            broken = not lo <= executed <= hi
        if broken:
            r.witness[f"executed {output}"] = executed
            r.detail = "confirmed by FuzzyLayer.shield"
        else:
            r.verdict, r.counterexample = "unknown", None
            r.detail = f"the shield executes {executed:.6g} there: counterexample not confirmed"


def _describe(result: Any) -> str:
    if result.counterexample is not None:
        where = ", ".join(f"{k}={v:.6g}" for k, v in result.counterexample.items())
        gives = ", ".join(f"{k}={v:.6g}" for k, v in result.witness.items())
        return f"counterexample {where} gives {gives}"
    if result.bounds is not None:
        text = f"[{result.bounds.lo:.6g}, {result.bounds.hi:.6g}]"
        if result.may_be_nan:
            text += " or NaN"
        if result.sampled is not None:
            text += f"; sampled [{result.sampled.lo:.6g}, {result.sampled.hi:.6g}]"
        return text
    return result.detail


def _verify(
    system: Any,
    boxes: dict[str, tuple[float, float]],
    parsed: list[tuple[str, Any]],
    limits: Any,
) -> tuple[Any, list[Any], str]:
    from fuzzc.analysis.verify import Constraint, Verifier

    for text, constraint in parsed:
        _check_names(system, constraint, text)
    verifier = Verifier(system, boxes, limits)
    results = [verifier.output_range(o.name) for o in system.outputs]
    results += verifier.safety()
    bounds, discrete, source = action_bounds(system) if system.safety else (None, False, "")
    shielded = verifier.supervisory(bounds, discrete)
    if bounds is not None and any(r.verdict == "refuted" for r in shielded):
        confirm_with_shield(system, shielded)
    results += shielded
    for output in system.outputs:
        for m in output.monotone:
            results.append(verifier.monotone(output.name, m.input, m.direction))
    for text, constraint in parsed:
        results.append(verifier.bound(Constraint.of(constraint), text))
    return verifier, results, source


def _table(title: str, results: list[Any]) -> Table:
    table = Table(title=title)
    for column in ("property", "verdict", "seconds", "boxes", "result"):
        table.add_column(column, justify="right" if column in ("seconds", "boxes") else "left")
    colours = {"proved": "green", "refuted": "red", "unknown": "yellow"}
    for r in results:
        table.add_row(
            r.name,
            f"[{colours[r.verdict]}]{r.verdict}[/]",
            f"{r.seconds:.3f}",
            str(r.boxes),
            _describe(r),
        )
    return table


def _run_files(run: Path) -> tuple[Path, Path]:
    expert, learned = run / "rules.fz", run / "learned.fz"
    if not run.is_dir():
        raise FuzzcError(f"--run {run}: not a run directory")
    for path in (expert, learned):
        if not path.is_file():
            raise FuzzcError(
                f"--run {run}: no {path.name}",
                hint="a run directory from `fuzzc train` holds rules.fz and learned.fz",
            )
    return expert, learned


def verify_command(
    file: Annotated[
        Path | None, typer.Argument(help="A .fz rule file (or .fll / .fis / .fcl).")
    ] = None,
    run: Annotated[
        Path | None,
        typer.Option(
            "--run",
            help="A training run directory: verify its learned.fz beside its expert rules.fz.",
        ),
    ] = None,
    box: Annotated[
        list[str] | None,
        typer.Option(
            "--box",
            metavar="NAME=LO:HI",
            help="Narrow an input to [LO, HI] (default: its universe). Repeatable.",
        ),
    ] = None,
    properties: Annotated[
        list[str] | None,
        typer.Option(
            "--property",
            metavar="PROPERTY",
            help="'if COND then OUTPUT <= v' (or >= v, in \\[a, b]): wherever COND's degree "
            ">= 0.5, the rule file's output (before its safety section) keeps the limit. "
            "Repeatable.",
        ),
    ] = None,
    time_limit: Annotated[
        float, typer.Option("--time-limit", help="Seconds per property.", min=0.01)
    ] = 10.0,
    max_boxes: Annotated[
        int, typer.Option("--max-boxes", help="Boxes explored per property.", min=1)
    ] = 20000,
    as_json: Annotated[bool, flag("--json", help="Print the results as JSON.")] = False,
    debug: Debug = False,
) -> None:
    """Prove or refute a rule file's output ranges, safety section and properties.

    Every output's range over the box; each safety constraint for the rule file's executed
    outputs and, after fusion with any actor action in the action bounds, for the shield (the
    supervisory guarantee); each `monotone increasing in INPUT` the file declares; each
    --property. Verdicts: proved, refuted (with a counterexample
    that plain evaluation gives), unknown (time or box limit, or an unsupported construct).
    With --run, the learned rules of a training run beside the expert rules it started from,
    and which proofs learning lost. Exit status 1 when a property of the (learned) file is
    refuted.

    Example: fuzzc verify rules/nav.fz --property 'if clearance is near then acceleration <= 0'
    """
    from fuzzc.analysis.verify import Limits

    with reporting(debug):
        if (file is None) == (run is None):
            raise FuzzcError("give a rule file or --run RUN_DIR (one of the two)")
        limits = Limits(time=time_limit, boxes=max_boxes)
        boxes = _boxes(box or [])
        parsed = [(text, parse_property(text)) for text in properties or []]
        files = [file] if file is not None else list(_run_files(run))  # type: ignore[arg-type]
        reports = []
        for path in files:
            system = load_any(path, artifacts=False)
            verifier, results, source = _verify(system, boxes, parsed, limits)
            reports.append((path, system, verifier, results, source))
        checked = reports[-1][3]
        lost: list[str] = []
        if len(reports) == 2:
            expert = {r.name: r.verdict for r in reports[0][3]}
            lost = [r.name for r in checked if expert.get(r.name) == "proved" != r.verdict]
        if as_json:
            data: dict[str, Any] = {
                "files": [
                    {
                        "file": str(path),
                        "box": {
                            v.name: [i.lo, i.hi]
                            for v, i in zip(system.inputs, verifier.root, strict=True)
                        },
                        "action_bounds": source,
                        "results": [r.to_data() for r in results],
                    }
                    for path, system, verifier, results, source in reports
                ],
            }
            if run is not None:
                data["lost_by_learning"] = lost
            typer.echo(json.dumps(data, indent=2))
        else:
            for path, _, _, results, source in reports:
                title = f"verify {path}" + (f" ({source})" if source else "")
                console.print(_table(title, results))
            if run is not None:
                if lost:
                    console.print(f"learning lost: {', '.join(lost)}", style="red")
                else:
                    console.print("learning kept every proof of the expert rules", style="green")
        refuted = [r.name for r in checked if r.verdict == "refuted"]
        if refuted:
            err_console.print(f"refuted: {', '.join(refuted)}", style="red", markup=False)
            raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("verify")(verify_command)

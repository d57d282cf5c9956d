"""CLI commands: learning from data and reading the result back as rules.

    fuzzc init DATA.csv --target COL -o START.fz                a starting rule file from data
    fuzzc fit RULES.fz DATA.csv --target COL -o LEARNED.fz     train, write the learned rules
    fuzzc export-learned RUN/last.pt -o LEARNED.fz [--digits N] [--simplify]
    fuzzc diff BEFORE.fz AFTER.fz                               how the sets and rules moved

Thin wrappers: the work is in `fuzzc.learning` (init, fit, export, simplify and diff).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from fuzzc.commands.common import (
    Debug,
    check_writable,
    console,
    err_console,
    flag,
    load_any,
    reporting,
    write_atomic,
)
from fuzzc.errors import FuzzcError


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("init")(init_command)
    app.command("fit")(fit_command)
    app.command("export-learned")(export_learned_command)
    app.command("diff")(diff_command)


def fit_command(
    rules: Annotated[Path, typer.Argument(help="The .fz file to learn from.")],
    data: Annotated[Path, typer.Argument(help="CSV with a header row: inputs and targets.")],
    target: Annotated[
        list[str],
        typer.Option(
            "--target",
            "-t",
            metavar="COLUMN",
            help="Column to fit: COLUMN (an output) or OUTPUT=COLUMN.",
        ),
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="Where to write the .fz.")],
    run_dir: Annotated[
        Path | None, typer.Option(help="Checkpoint directory (default: LEARNED.run beside -o).")
    ] = None,
    resume: Annotated[
        bool, flag("--resume", help="Continue from the run's last checkpoint.")
    ] = False,
    method: Annotated[
        str,
        typer.Option(
            help="auto (hybrid for Takagi-Sugeno outputs, else adam), hybrid, adam or lbfgs."
        ),
    ] = "auto",
    epochs: Annotated[int, typer.Option(help="Most epochs to run.")] = 2000,
    lr: Annotated[float, typer.Option(help="Adam learning rate (start of its schedule).")] = 0.01,
    lr_final: Annotated[
        float, typer.Option(help="The cosine schedule ends at lr * this (1: constant).")
    ] = 0.01,
    schedule: Annotated[
        str,
        typer.Option(
            help="Adam's step size: cosine (from lr to lr * lr-final), or jang (Jang's rule: "
            "+10% after 4 decreases of the error, -10% after 2 alternations)."
        ),
    ] = "cosine",
    batch_size: Annotated[int, typer.Option(help="Rows per step; 0 = all training rows.")] = 0,
    beta: Annotated[float, typer.Option(help="Weight of L_reg (set width/order/universe).")] = 0.01,
    eta: Annotated[float, typer.Option(help="Weight of L_interp (L1 on rule weights).")] = 0.001,
    val_fraction: Annotated[float, typer.Option(help="Share of rows held out.")] = 0.2,
    patience: Annotated[int, typer.Option(help="Epochs without improvement to stop.")] = 200,
    seed: Annotated[int, typer.Option(help="Seed of the split and batch order.")] = 0,
    threads: Annotated[int, typer.Option(help="Torch threads (1: bit-reproducible).")] = 1,
    checkpoint_every: Annotated[int, typer.Option(help="Epochs between checkpoints.")] = 10,
    simplify: Annotated[
        bool, flag("--simplify", help="Simplify the learned rules on export.")
    ] = False,
    quiet: Annotated[bool, flag("--quiet", "-q", help="No progress bar.")] = False,
    force: Annotated[
        bool, flag("--force", help="Let -o overwrite the rules file it learns from.")
    ] = False,
    debug: Debug = False,
) -> None:
    """Fit a rule file's learnable parameters to data and write the learned rules.

    Example: fuzzc fit examples/sinc/sinc.fz train.csv --target z -o sinc.learned.fz
    """
    from fuzzc.api import load_system, read_source
    from fuzzc.learning.export import export_text
    from fuzzc.learning.fit import FitConfig, fit, make_dataset, read_table

    with reporting(debug):
        run = run_dir if run_dir is not None else output.with_suffix(".run")
        _check_destinations(rules, output, run, force)
        system = load_system(rules)
        try:
            header, rows = read_table(data)
        except csv.Error as err:  # a NUL byte, a field over the size limit: not a CSV at all
            raise FuzzcError(f"{data}: not a CSV file ({err})") from None
        dataset = make_dataset(system, header, rows, target, where=str(data))
        config = FitConfig(
            epochs=epochs,
            lr=lr,
            method=method,
            lr_final=lr_final,
            schedule=schedule,
            batch_size=batch_size,
            beta=beta,
            eta=eta,
            val_fraction=val_fraction,
            patience=patience,
            seed=seed,
            threads=threads,
            checkpoint_every=checkpoint_every,
        )
        source = read_source(rules)  # its comments go back into the learned file
        with _progress(quiet) as on_epoch:
            result = fit(
                system,
                dataset,
                config,
                run_dir=run,
                resume=resume,
                on_epoch=on_epoch,
                source=source,
            )
        exported = export_text(
            system, result.learned, sample=dataset.inputs, simplify_rules=simplify, source=source
        )
        write_atomic(output, exported.text)
        _print_export_notes(exported)
        val = f"{result.val_rmse:.6g}" if result.val_rmse is not None else "-"
        stop = "early stop" if result.stopped_early else "epoch budget"
        err_console.print(
            f"fit ({result.method}): {result.epochs} epochs ({stop}), "
            f"best at epoch {result.best_epoch}; "
            f"RMSE train {result.train_rmse:.6g}, validation {val}; "
            f"wrote {output} (checkpoints in {run})"
        )


def init_command(
    data: Annotated[Path, typer.Argument(help="CSV with a header row: inputs and the target.")],
    target: Annotated[
        str, typer.Option("--target", "-t", metavar="COLUMN", help="The column to predict.")
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="Where to write the .fz.")],
    inputs: Annotated[
        str | None,
        typer.Option(metavar="A,B,...", help="Input columns (default: every other column)."),
    ] = None,
    terms: Annotated[int, typer.Option(help="Sets per input (grid) or clusters.")] = 3,
    method: Annotated[
        str, typer.Option(help="grid (evenly spaced, genfis1) or cluster (fuzzy c-means).")
    ] = "grid",
    margin: Annotated[float, typer.Option(help="Universe margin, a fraction of the range.")] = 0.05,
    name: Annotated[str, typer.Option(help="The system's name.")] = "learned",
    seed: Annotated[int, typer.Option(help="Seed of the clustering's start.")] = 0,
    debug: Debug = False,
) -> None:
    """Write a starting rule file from data: Gaussian sets, first-order rules, all `learn`.

    Example: fuzzc init train.csv --target y --terms 3 -o start.fz && fuzzc fit start.fz ...
    """
    from fuzzc.learning.fit import read_table
    from fuzzc.learning.init import initial_rules

    with reporting(debug):
        check_writable(output)
        try:
            header, rows = read_table(data)
        except csv.Error as err:
            raise FuzzcError(f"{data}: not a CSV file ({err})") from None
        chosen = [c.strip() for c in inputs.split(",")] if inputs is not None else None
        text = initial_rules(
            header,
            rows,
            target,
            inputs=chosen,
            terms=terms,
            method=method,
            margin=margin,
            name=name,
            source=str(data),
            seed=seed,
        )
        write_atomic(output, text)
        rules = sum(line.lstrip().startswith("if ") for line in text.splitlines())
        err_console.print(f"init: {rules} rules; wrote {output}")


def export_learned_command(
    checkpoint: Annotated[Path, typer.Argument(help="A fit's checkpoint or run directory.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Where to write the .fz.")],
    digits: Annotated[
        int | None, typer.Option(help="Round learned numbers to N significant digits.")
    ] = None,
    simplify: Annotated[
        bool, flag("--simplify", help="Merge, drop and prune (Setnes 1998).")
    ] = False,
    similarity: Annotated[float, typer.Option(help="Merge sets with Jaccard above this.")] = 0.8,
    min_weight: Annotated[
        float, typer.Option(help="Prune rules weighing less than this x the block's largest.")
    ] = 0.05,
    min_firing: Annotated[
        float, typer.Option(help="Prune rules firing less on average than this x the largest.")
    ] = 0.01,
    universe: Annotated[float, typer.Option(help="Drop sets this alike to the universe.")] = 0.8,
    debug: Debug = False,
) -> None:
    """Write the rules a fit learned, with the original structure and names and new numbers.

    Example: fuzzc export-learned sinc.learned.run -o sinc.learned.fz --digits 4
    """
    from fuzzc.learning.export import export_checkpoint
    from fuzzc.learning.simplify import SimplifyConfig

    with reporting(debug):
        check_writable(output)
        exported = export_checkpoint(
            checkpoint,
            digits=digits,
            simplify_config=SimplifyConfig(similarity, min_weight, min_firing, universe)
            if simplify
            else None,
        )
        write_atomic(output, exported.text)
        _print_export_notes(exported)
        err_console.print(f"wrote {output}")


def diff_command(
    before: Annotated[
        Path, typer.Argument(help="The rules before (e.g. hand-written): .fz, .fll, .fis, .fcl.")
    ],
    after: Annotated[Path, typer.Argument(help="The rules after (e.g. learned), any format.")],
    debug: Debug = False,
) -> None:
    """Show how each set moved and which rules were added, removed or reweighted.

    Example: fuzzc diff examples/sinc/sinc.fz sinc.learned.fz
    """
    from fuzzc.learning.diff import diff_systems

    with reporting(debug):
        changes = diff_systems(load_any(before), load_any(after))
        console.print(_sets_table(changes, before, after))
        if changes.rules:
            console.print(_rules_table(changes))
        else:
            console.print("rules: no rule added, removed or reweighted")


# ------------------------------------------------------------------------------------ helpers


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and a.samefile(b)
    except OSError:
        return False


def _check_destinations(rules: Path, output: Path, run: Path, force: bool) -> None:
    """Refuse before training what would fail or do harm after it: an unwritable -o or run
    directory, or -o overwriting the hand-written rules the fit starts from."""
    if not force and _same_file(rules, output):
        raise FuzzcError(
            f"-o {output}: that is the rules file being fitted; its hand-written rules would be "
            "overwritten",
            hint="write the learned rules elsewhere (e.g. NAME.learned.fz), or add --force",
        )
    check_writable(output)
    if run.exists() and not run.is_dir():
        raise FuzzcError(f"--run-dir {run}: cannot write checkpoints: it is not a directory")
    check_writable(run / "last.pt")


class _progress:
    """A rich progress bar on stderr showing the losses; yields the fit's epoch callback."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.bar = Progress(
            TextColumn("[bold]fit"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[losses]}"),
            TimeElapsedColumn(),
            console=err_console,
            transient=False,
            disable=quiet,
        )
        self.task: int | None = None

    def __enter__(self):  # type: ignore[no-untyped-def]
        self.bar.__enter__()
        return self.on_epoch

    def __exit__(self, *exc: object) -> None:
        self.bar.__exit__(*exc)  # type: ignore[arg-type]

    def on_epoch(self, epoch: int, total: int, stats: dict[str, float]) -> None:
        if self.task is None:
            self.task = self.bar.add_task("fit", total=total, completed=epoch - 1, losses="")
        losses = f"train {stats['train']:.4g}  val {stats['val']:.4g}  reg {stats['reg']:.3g}"
        self.bar.update(self.task, completed=epoch, losses=losses)


def _print_export_notes(exported) -> None:  # type: ignore[no-untyped-def]
    for warning in exported.warnings:
        err_console.print(f"warning: {warning}", style="yellow", markup=False)
    for line in exported.report:
        err_console.print(line, markup=False)


def _number(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def _sets_table(changes, before: Path, after: Path) -> Table:  # type: ignore[no-untyped-def]
    table = Table(title=f"sets: {before} -> {after}")
    for column in ("variable", "term", "change", "centre (or parameters)", "width", "jaccard"):
        table.add_column(column, justify="right" if column in ("jaccard",) else "left")
    styles = {"added": "green", "removed": "red", "moved": "yellow", "reshaped": "magenta"}
    for change in changes.sets:
        if change.centre_before is not None or change.centre_after is not None:
            centre = f"{_number(change.centre_before)} -> {_number(change.centre_after)}"
        else:
            centre = _params(change.params_before) + " -> " + _params(change.params_after)
        width = (
            f"{_number(change.width_before)} -> {_number(change.width_after)}"
            if change.width_before is not None or change.width_after is not None
            else "-"
        )
        table.add_row(
            change.variable,
            change.term,
            change.status,
            centre,
            width,
            _number(change.jaccard),
            style=styles.get(change.status),
        )
    return table


def _params(params: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{p:.4g}" for p in params) + ")" if params else "-"


def _rules_table(changes) -> Table:  # type: ignore[no-untyped-def]
    table = Table(title="rules")
    for column in ("block", "rule", "change", "weight", "consequents"):
        table.add_column(column)
    styles = {"added": "green", "removed": "red", "reweighted": "yellow"}
    for change in changes.rules:
        consequents = (
            f"{change.consequents_before} -> {change.consequents_after}"
            if change.status == "consequent changed"
            else ""
        )
        table.add_row(
            change.block,
            change.rule,
            change.status,
            f"{_number(change.weight_before)} -> {_number(change.weight_after)}",
            consequents,
            style=styles.get(change.status),
        )
    return table

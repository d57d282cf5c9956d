"""CLI commands on compiled systems: compile, eval, plot, conform."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from fuzzc.commands.common import (
    Debug,
    check_writable,
    console,
    load_any,
    notes_from_warnings,
    reporting,
    short_lived,
    stdout_write,
    write_atomic,
)
from fuzzc.errors import FuzzcError
from fuzzc.language.numbers import parse_number

FILE_HELP = "A .fz rule file, or .fll / .fis / .fcl, or a compiled .pt artifact."


File = Annotated[Path, typer.Argument(help=FILE_HELP)]
Mode = Annotated[str, typer.Option("--mode", help="exact (fuzzylite semantics) or smooth.")]


def compile_command(
    file: File,
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Default: build/<name>.pt")
    ] = None,
    mode: Mode = "exact",
    dtype: Annotated[str, typer.Option("--dtype", help="float32 or float64.")] = "float32",
    layout: Annotated[
        str,
        typer.Option(
            "--layout",
            help="packed (a few tensors per group of terms: fast, small) or named (a tensor "
            "per term parameter).",
        ),
    ] = "packed",
    debug: Debug = False,
) -> None:
    """Compile a fuzzy system to a torch module and save it (IR + state dict).

    Example: fuzzc compile rules/tipper.fz -o build/tipper.pt
    """
    with short_lived(), reporting(debug):
        import torch

        from fuzzc.compiler.compile import compile_system, count_parameters, save_artifact

        if dtype not in ("float32", "float64"):
            raise FuzzcError(f"--dtype: expected float32 or float64, got {dtype!r}")
        target = output or Path("build") / f"{file.stem}.pt"
        check_writable(target)
        system = load_any(file)
        module = compile_system(system, mode, getattr(torch, dtype), layout=layout)
        save_artifact(module, target)
        learnable, fixed = count_parameters(module)
        table = Table(title=f"{system.name or file.stem} ({mode}) -> {target}")
        for column in ("inputs", "outputs", "rules", "learnable parameters", "fixed parameters"):
            table.add_column(column, justify="right")
        table.add_row(
            str(len(system.inputs)),
            str(len(system.outputs)),
            str(sum(1 for _ in system.rules())),
            str(learnable),
            str(fixed),
        )
        console.print(table)


def _parse_sets(values: list[str], names: tuple[str, ...]) -> list[float]:
    given: dict[str, float] = {}
    for item in values:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise FuzzcError(f"--set {item!r}: expected name=value")
        if name not in names:
            from fuzzc.errors import suggest

            raise FuzzcError(
                f"--set {name}: no input named {name!r}",
                hint=suggest(name, names) or f"inputs: {', '.join(names)}",
            )
        try:
            given[name] = parse_number(text.strip())
        except ValueError:
            raise FuzzcError(f"--set {name}={text}: {text!r} is not a number") from None
    missing = [n for n in names if n not in given]
    if missing:
        raise FuzzcError(
            f"--set: missing a value for {', '.join(missing)}",
            hint="give every input, e.g. " + " ".join(f"--set {n}=0" for n in names),
        )
    return [given[n] for n in names]


def _read_points(path: Path, names: tuple[str, ...]) -> list[list[float]]:
    try:
        data = path.read_bytes()
    except OSError as err:
        raise FuzzcError(f"--input {path}: cannot read: {err.strerror}") from None
    try:
        text = data.decode("utf-8-sig")  # Excel's "CSV UTF-8" starts with a byte-order mark
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise FuzzcError(
            f"--input {path}:{line}: not a UTF-8 text file (invalid byte at offset {err.start})",
            hint="save the CSV as UTF-8",
        ) from None
    reader = csv.reader(io.StringIO(text))
    try:
        rows = [row for row in reader if row and any(cell.strip() for cell in row)]
    except csv.Error as err:  # a NUL byte, a field over the size limit: not a CSV of numbers
        raise FuzzcError(f"--input {path}:{reader.line_num}: not a CSV file ({err})") from None
    if not rows:
        raise FuzzcError(f"--input {path}: empty file; expected a header of input names")
    header = [h.strip() for h in rows[0]]
    for later, name in enumerate(header):
        if name in header[:later]:  # which copy a name means would be a guess
            raise FuzzcError(
                f"--input {path}:1: column {name!r} appears twice "
                f"(columns {header.index(name) + 1} and {later + 1})",
                hint="rename or drop one of them",
            )
    unknown = [h for h in header if h not in names]
    if unknown:
        raise FuzzcError(
            f"--input {path}:1: unknown column {unknown[0]!r}",
            hint=f"the inputs are {', '.join(names)}",
        )
    missing = [n for n in names if n not in header]
    if missing:
        raise FuzzcError(f"--input {path}:1: no column for the input {missing[0]!r}")
    points = []
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise FuzzcError(
                f"--input {path}:{number}: {len(row)} values for {len(header)} columns"
            )
        try:
            values = dict(zip(header, (parse_number(cell.strip()) for cell in row), strict=True))
        except ValueError:
            raise FuzzcError(f"--input {path}:{number}: not a number in {row!r}") from None
        points.append([values[n] for n in names])
    return points


def eval_command(
    file: File,
    sets: Annotated[
        list[str] | None,
        typer.Option("--set", metavar="NAME=VALUE", help="An input value, name=value (repeat)."),
    ] = None,
    points: Annotated[
        Path | None, typer.Option("--input", help="CSV with a header of input names.")
    ] = None,
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Write the CSV here.")
    ] = None,
    mode: Mode = "exact",
    samples: Annotated[
        int | None,
        typer.Option(
            "--samples",
            help="Integral defuzzifiers sample N points including both ends "
            "(MATLAB evalfis uses 101) instead of fuzzylite's midpoints.",
        ),
    ] = None,
    debug: Debug = False,
) -> None:
    """Evaluate a system; print CSV with the inputs, then the outputs, in full precision.

    Example: fuzzc eval rules/tipper.fz --set service=3 --set food=8
    """
    import torch

    from fuzzc.compiler.compile import compile_system, with_sampling

    sets = sets or []
    with reporting(debug):
        if sets and points is not None:
            raise FuzzcError("give either --set values or --input points.csv, not both")
        if not sets and points is None:
            raise FuzzcError(
                "nothing to evaluate", hint="add --set name=value or --input points.csv"
            )
        if output is not None:
            check_writable(output)
        system = load_any(file)
        if samples is not None:
            system = with_sampling(system, samples)
        names = tuple(v.name for v in system.inputs)
        rows = [_parse_sets(sets, names)] if sets else _read_points(points, names)  # type: ignore[arg-type]
        module = compile_system(system, mode, torch.float64)
        x = torch.tensor(rows, dtype=torch.float64).reshape(len(rows), len(names))
        with torch.no_grad(), notes_from_warnings():
            y = module(x)
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow([*names, *(v.name for v in system.outputs)])
        for xi, yi in zip(x.tolist(), y.tolist(), strict=True):
            writer.writerow([repr(float(v)) for v in (*xi, *yi)])
        if output is not None:
            write_atomic(output, buffer.getvalue())
        else:
            stdout_write(buffer.getvalue())


def _plot_range(variable) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    lo, hi = variable.minimum, variable.maximum
    if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
        return lo, hi
    knots = [p for t in variable.terms for p in t.params if math.isfinite(p)] or [0.0, 1.0]
    lo = lo if math.isfinite(lo) else min(knots)
    hi = hi if math.isfinite(hi) else max(knots)
    return (lo, hi) if hi > lo else (lo - 1.0, lo + 1.0)


def plot_command(
    file: File,
    output: Annotated[
        Path, typer.Option("-o", "--output", help="The image to write (.png, .svg).")
    ],
    compare: Annotated[
        Path | None,
        typer.Option(help="A second file (e.g. learned): FILE dashed, this one solid."),
    ] = None,
    debug: Debug = False,
) -> None:
    """Plot the membership functions of every variable, one panel per variable.

    Example: fuzzc plot rules/tipper.fz -o tipper.png
    Before/after learning: fuzzc plot sinc.fz --compare sinc.learned.fz -o mf.png
    """
    with reporting(debug):
        image = _image_format(output)
        check_writable(output)
        system = load_any(file)
        if compare is not None:
            from fuzzc.learning.plot_compare import comparison_figure

            figure = comparison_figure(system, load_any(compare))
        else:
            figure = plot_system(system)
        buffer = io.BytesIO()
        figure.savefig(buffer, format=image, dpi=120)
        write_atomic(output, buffer.getvalue())
        console.print(f"wrote {output}")


def _image_format(output: Path) -> str:
    """The image format -o names by its extension (png without one); an error for others."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    image = output.suffix.lstrip(".").lower() or "png"
    known = FigureCanvasAgg.get_supported_filetypes()
    if image not in known:
        raise FuzzcError(
            f"-o {output}: matplotlib cannot write .{image} images",
            hint=f"use one of .{', .'.join(sorted(known))}",
        )
    return image


def plot_system(system):  # type: ignore[no-untyped-def]
    """A matplotlib figure with every variable's terms (Agg backend, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from fuzzc.compiler.compile import compile_system

    module = compile_system(system, "exact", torch.float64)
    values = module._term_values()
    variables = [*system.inputs, *system.outputs]
    figure, axes = plt.subplots(
        max(len(variables), 1), 1, figsize=(7, 2.2 * max(len(variables), 1)), squeeze=False
    )
    for axis, variable in zip(axes[:, 0], variables, strict=False):
        lo, hi = _plot_range(variable)
        x = torch.linspace(lo, hi, 501, dtype=torch.float64)
        for k, term in enumerate(variable.terms):
            params, height = values[(variable.name, term.name)]
            color = f"C{k % 10}"
            if term.kind == "constant":  # a singleton: a spike at its value
                axis.axvline(
                    float(params[0]), color=color, linestyle="--", label=f"{term.name} (constant)"
                )
                continue
            if term.kind in ("linear", "function"):  # depends on the inputs: nothing to draw
                axis.plot([], [], color=color, label=f"{term.name} ({term.kind})")
                continue
            from fuzzc.compiler.membership import membership

            y = membership(term.kind, x, params, height)
            axis.plot(x.numpy(), y.detach().numpy(), color=color, label=term.name)
        kind = "input" if variable in system.inputs else "output"
        axis.set_title(f"{kind} {variable.name}", fontsize=10)
        margin = 0.02 * (hi - lo)  # so sets and singletons on the edges stay visible
        axis.set_xlim(lo - margin, hi + margin)
        axis.set_ylim(-0.05, 1.05)
        if variable.terms:
            axis.legend(fontsize=7, loc="upper right")
    figure.tight_layout()
    return figure


def conform_command(
    directory: Annotated[
        Path, typer.Argument(help="A folder of .fll/.fis/.fcl systems with .fld data.")
    ],
    rtol: Annotated[
        float, typer.Option("--rtol", help="Largest relative error that passes.")
    ] = 1e-6,
    rows: Annotated[
        int | None, typer.Option("--rows", help="Evaluate at most N rows per system.")
    ] = None,
    debug: Debug = False,
) -> None:
    """Evaluate reference systems in exact mode and compare with fuzzylite's outputs.

    Example: fuzzc conform ../shared/reference/fuzzylite
    """
    from fuzzc.interop.conform import conform_dir

    with reporting(debug):
        with console.status("evaluating reference systems...") as status:
            results = conform_dir(
                directory, rtol, rows, progress=lambda name: status.update(f"evaluating {name}")
            )
        if not results:
            raise FuzzcError(
                f"{directory}: no reference systems found",
                hint="conform reads a folder of .fll/.fis/.fcl files, each with its .fld data",
            )
        table = Table(title=f"conformance with fuzzylite: {directory}")
        table.add_column("system", no_wrap=True)
        table.add_column("engine")
        for column in ("rows", "max abs", "max rel", "fuzzylite rel"):
            table.add_column(column, justify="right")
        table.add_column("result")
        for r in results:
            verdict = "[green]pass[/green]" if r.passed else "[red]FAIL[/red]"
            table.add_row(
                r.system,
                r.engine_type,
                str(r.rows),
                f"{r.max_abs:.2e}",
                f"{r.max_rel:.2e}",
                f"{r.baseline_rel:.2e}" if r.baseline_rel is not None else "",
                f"{verdict} {r.note}".strip(),
            )
        console.print(table)
        passed = sum(r.passed for r in results)
        total_rows = sum(r.rows for r in results)
        worst = max((r.max_rel for r in results if r.passed), default=0.0)
        at_baseline = [r.system for r in results if r.passed and r.max_rel > rtol]
        summary = (
            f"{passed}/{len(results)} systems pass ({total_rows} rows; worst relative error "
            f"{worst:.2e}"
        )
        if at_baseline:
            summary += f"; at pyfuzzylite's own accuracy: {', '.join(at_baseline)}"
        console.print(summary + ")", style="green" if passed == len(results) else "red")
        if passed != len(results) or not results:
            raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("compile")(compile_command)
    app.command("eval")(eval_command)
    app.command("plot")(plot_command)
    app.command("conform")(conform_command)

"""`fuzzc bench FILE`: what a system's rules cost, in batches and one row at a time."""

from __future__ import annotations

import math
import statistics
import time
import warnings
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from fuzzc.commands.common import Debug, console, load_any, reporting
from fuzzc.errors import FuzzcError

FILE_HELP = "A .fz rule file, or .fll / .fis / .fcl, or a compiled .pt artifact."
_BATCH = 16_384


def bench_command(
    file: Annotated[Path, typer.Argument(help=FILE_HELP)],
    points: Annotated[
        int, typer.Option("--points", help="Points for the batch rate (uniform in the ranges).")
    ] = 200_000,
    rows: Annotated[
        int, typer.Option("--rows", help="One-row calls for the latency (a new row each).")
    ] = 2_000,
    seconds: Annotated[
        float, typer.Option("--seconds", help="Stop a batch measurement after this long.")
    ] = 3.0,
    debug: Debug = False,
) -> None:
    """What a system's rules cost: evaluations per second in batches, microseconds per row.

    Exact mode in float64, smooth mode in float32 (the default) and float64.

    Batches of 16,384 rows; one-row calls are what an agent's step, run and explain make.

    Example: fuzzc bench rules/nav.fz --points 100000
    """
    import torch

    from fuzzc.compiler.compile import compile_system

    with reporting(debug):
        if points < 1:
            raise FuzzcError(f"--points: need at least 1, got {points}")
        if rows < 1:
            raise FuzzcError(f"--rows: need at least 1, got {rows}")
        if not seconds > 0:
            raise FuzzcError(f"--seconds: need a positive duration, got {seconds}")
        system = load_any(file)
        if not system.inputs:
            raise FuzzcError(f"{file}: the system has no inputs to vary")
        generator = torch.Generator().manual_seed(0)
        lower, upper = zip(*(_range(v) for v in system.inputs), strict=True)
        lo = torch.tensor(lower, dtype=torch.float64)
        span = torch.tensor(upper, dtype=torch.float64) - lo
        batch_x = lo + span * torch.rand(points, len(lo), generator=generator, dtype=torch.float64)
        row_x = lo + span * torch.rand(rows, len(lo), generator=generator, dtype=torch.float64)
        rule_count = sum(1 for _ in system.rules())
        title = f"{system.name or file.stem}: {len(system.inputs)} inputs, "
        table = Table(title=title + f"{len(system.outputs)} outputs, {rule_count} rules")
        for column in ("mode", "evals/s (batches)", "measured on", "one row: median us",
                       "one row: 90th percentile us"):  # fmt: skip
            table.add_column(column, justify="left" if column == "mode" else "right")
        for mode, dtype in (("exact", torch.float64), ("smooth", torch.float32),
                            ("smooth", torch.float64)):  # fmt: skip
            label = f"{mode} {str(dtype).removeprefix('torch.')}"
            try:
                module = compile_system(system, mode, dtype)
            except FuzzcError as why:
                table.add_row(label, f"n/a ({why.message})", "", "", "")
                continue
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                rate, measured = _batches(module, batch_x.to(dtype), seconds)
                median, p90 = _latency(module, row_x.to(dtype))
            table.add_row(label, f"{rate:,.0f}", f"{measured:,}", f"{median:.1f}", f"{p90:.1f}")
        console.print(table)


def _range(variable) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    lo, hi = variable.minimum, variable.maximum
    if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
        return lo, hi
    knots = [p for t in variable.terms for p in t.params if math.isfinite(p)] or [0.0, 1.0]
    lo = lo if math.isfinite(lo) else min(knots)
    hi = hi if math.isfinite(hi) else max(knots)
    return (lo, hi) if hi > lo else (lo - 1.0, lo + 1.0)


def _batches(module, x, seconds: float) -> tuple[float, int]:  # type: ignore[no-untyped-def]
    module(x[: min(len(x), 64)])  # plans built, allocations made
    module.reset()
    done = 0
    start = time.perf_counter()
    while done < len(x):
        module(x[done : done + _BATCH])
        done += min(_BATCH, len(x) - done)
        if time.perf_counter() - start > seconds:
            break
    return done / (time.perf_counter() - start), done


def _latency(module, x) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    rows = [x[i : i + 1] for i in range(len(x))]
    for row in rows[:20]:
        module(row)
    times = []
    for row in rows:
        start = time.perf_counter()
        module(row)
        times.append(time.perf_counter() - start)
    times.sort()
    return statistics.median(times) * 1e6, times[min(len(times) - 1, int(0.9 * len(times)))] * 1e6


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("bench")(bench_command)

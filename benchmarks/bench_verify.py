"""Tightness and speed of `fuzzc verify` on the shipped rule files.

    python benchmarks/bench_verify.py [--time-limit 10] [--samples 100000] [--seed 0]

For every output of every rules/*.fz file: the range proven by branch and bound (over the
inputs' universes, `--time-limit` seconds per output, split between its maximum and minimum),
the extremes of `--samples` uniform random inputs and of the box centres the search evaluated
(exact mode, float64, fixed seed), the gap between the two at each end (proven minus sampled:
0 is tight; the sampled range can only lie inside the proven one), the boxes explored and the
seconds. Then every safety constraint's two proofs (the rule file, the supervisory guarantee)
with their verdicts and time; then every `monotone` declaration of the shipped files and of
examples/monotone.fz, and, for each file, every (output, input, direction) the file could have
declared, to show how often the slope bounds settle a monotonicity that holds and how fast a
false one is refuted.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from rich.console import Console
from rich.table import Table

from fuzzc.analysis.verify import Concrete, Limits, Verifier
from fuzzc.commands.verify import action_bounds
from fuzzc.language.parser import parse

RULES = Path(__file__).resolve().parents[1] / "rules"
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "monotone.fz"


def sampled_extremes(concrete: Concrete, verifier: Verifier, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor([i.lo for i in verifier.root], dtype=torch.float64)
    hi = torch.tensor([i.hi for i in verifier.root], dtype=torch.float64)
    x = lo + (hi - lo) * torch.rand(n, len(lo), generator=g, dtype=torch.float64)
    return concrete.outputs(x)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=10.0)
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    console = Console(width=160)
    limits = Limits(time=args.time_limit, boxes=10**9)

    ranges = Table(title=f"proven ranges vs {args.samples:,} samples (exact, float64)")
    for column in (
        "file", "output", "proven", "sampled", "gap low", "gap high", "boxes", "seconds"
    ):  # fmt: skip
        ranges.add_column(column, justify="left" if column in ("file", "output") else "right")
    safety = Table(title="safety sections")
    for column in ("file", "constraint", "verdict", "boxes", "seconds"):
        safety.add_column(column, justify="right" if column in ("boxes", "seconds") else "left")

    for path in sorted(RULES.glob("*.fz")):
        system = parse(path.read_text(), str(path))
        verifier = Verifier(system, limits=limits)
        y = sampled_extremes(verifier.concrete, verifier, args.samples, args.seed)
        for j, out in enumerate(system.outputs):
            result = verifier.output_range(out.name)
            column = y[:, j][~torch.isnan(y[:, j])]
            if result.bounds is None or not column.numel():
                ranges.add_row(path.stem, out.name, result.verdict, "", "", "", "", "")
                continue
            low, high = float(column.min()), float(column.max())
            if result.sampled is not None:  # the search's own evaluated box centres count too
                low, high = min(low, result.sampled.lo), max(high, result.sampled.hi)
            b = result.bounds
            ranges.add_row(
                path.stem,
                out.name,
                f"[{b.lo:.4g}, {b.hi:.4g}]",
                f"[{low:.4g}, {high:.4g}]",
                f"{low - b.lo:.2g}",
                f"{b.hi - high:.2g}",
                str(result.boxes),
                f"{result.seconds:.2f}",
            )
        if system.safety:
            start = time.perf_counter()
            bounds, discrete, _ = action_bounds(system)
            setup = time.perf_counter() - start
            for r in verifier.safety() + verifier.supervisory(bounds, discrete):
                safety.add_row(path.stem, r.name, r.verdict, str(r.boxes), f"{r.seconds:.3f}")
            console.print(f"{path.stem}: action bounds read in {setup:.2f} s", style="dim")
    console.print(ranges)
    console.print(safety)
    console.print(monotonicity(limits))


def monotonicity(limits: Limits) -> Table:
    table = Table(title="monotonicity: declared (*) and every other candidate")
    for column in ("file", "property", "verdict", "boxes", "seconds", "detail"):
        table.add_column(column, justify="right" if column in ("boxes", "seconds") else "left")
    counts = {"proved": 0, "refuted": 0, "unknown": 0}
    for path in [*sorted(RULES.glob("*.fz")), EXAMPLE]:
        system = parse(path.read_text(), str(path))
        verifier = Verifier(system, limits=limits)
        declared = {(o.name, m.input, m.direction) for o in system.outputs for m in o.monotone}
        for out in system.outputs:
            for v in system.inputs:
                for direction in ("increasing", "decreasing"):
                    r = verifier.monotone(out.name, v.name, direction)
                    counts[r.verdict] += 1
                    star = "*" if (out.name, v.name, direction) in declared else ""
                    table.add_row(
                        path.stem,
                        star + r.name,
                        r.verdict,
                        str(r.boxes),
                        f"{r.seconds:.3f}",
                        r.detail[:60],
                    )
    table.caption = ", ".join(f"{k} {v}" for k, v in counts.items())
    return table


if __name__ == "__main__":
    main()

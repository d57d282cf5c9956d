"""Front-end speed: parse + check + compile of generated .fz files of 100, 1,000 and 10,000 rules.

    python benchmarks/bench_compile.py [--sizes 100 1000 10000] [--repeats 3] [--mode exact]

Each file has 8 inputs with 5 triangle terms each (universe [0, 10], fully covered), 2 outputs
with 5 terms each, and N distinct rules on 4 of the inputs (`if a is .. and b is .. and c is ..
and d is .. then y is .. and z is ..`, 43,750 possible), drawn with a fixed seed. The table
shows the best of `repeats` runs for each stage (time.perf_counter) and seconds per 1,000
rules: a constant last column is linear growth (the 100-rule row carries fixed costs).
Target: 10,000 rules in under 2 s for the three stages together.
"""

from __future__ import annotations

import argparse
import random
import time
from collections.abc import Callable
from typing import Any

from rich.console import Console
from rich.table import Table

from fuzzc.language.check import check
from fuzzc.language.parser import parse

INPUTS = tuple(f"x{i}" for i in range(8))
OUTPUTS = ("y", "z")
TERMS = ("nb", "ns", "ze", "ps", "pb")


def _variable(keyword: str, name: str, extra: str = "") -> list[str]:
    lines = [f"{keyword} {name} [0, 10]"]
    for index, term in enumerate(TERMS):
        peak = index * 2.5
        lines.append(f"    term {term} triangle({peak - 2.5}, {peak}, {peak + 2.5})")
    return [*lines, *([extra] if extra else []), "end", ""]


def generate(rules: int, seed: int = 0) -> str:
    """A valid .fz file with `rules` distinct rules (no check errors or warnings)."""
    if rules > 43_750:
        raise ValueError("at most 43,750 distinct rules")
    rng = random.Random(seed)
    lines = [f'system generated_{rules} "benchmark: {rules} rules"', ""]
    for name in INPUTS:
        lines += _variable("input", name)
    for name in OUTPUTS:
        lines += _variable("output", name, "    defuzzifier centroid resolution 100\n    default 5")
    lines.append("rules generated")
    seen: set[tuple[str, ...]] = set()
    while len(seen) < rules:
        chosen = rng.sample(INPUTS, 4)
        condition = tuple(f"{v} is {rng.choice(TERMS)}" for v in sorted(chosen))
        if condition in seen:
            continue
        seen.add(condition)
        conclusion = " and ".join(f"{o} is {rng.choice(TERMS)}" for o in OUTPUTS)
        lines.append(f"    if {' and '.join(condition)} then {conclusion}")
    lines.append("end")
    # Every term of every variable must be used: the generator draws enough rules for that at
    # 100 rules and more (checked below, not assumed).
    return "\n".join(lines) + "\n"


def best(repeats: int, stage: Callable[[], Any]) -> tuple[float, Any]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = stage()
        times.append(time.perf_counter() - start)
    return min(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1_000, 10_000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--mode", default="exact", choices=["exact", "smooth"])
    args = parser.parse_args()

    try:
        from fuzzc.compiler.compile import compile_system
    except ImportError:  # the compiler may not be installed in a language-only checkout
        compile_system = None

    # Lark builds the LALR tables once per process; the table below times warm parses.
    from fuzzc.language.parser import _parser

    start = time.perf_counter()
    _parser()
    grammar_s = time.perf_counter() - start

    table = Table(title=f"parse + check + compile ({args.mode}), best of {args.repeats}")
    for column in ("rules", "source KiB", "parse s", "check s", "compile s", "total s"):
        table.add_column(column, justify="right")
    table.add_column("s per 1,000 rules", justify="right")
    for size in args.sizes:
        text = generate(size)
        parse_s, system = best(
            args.repeats, lambda text=text, size=size: parse(text, f"generated_{size}.fz")
        )
        check_s, diagnostics = best(args.repeats, lambda system=system: check(system))
        errors = [d for d in diagnostics if d.severity == "error"]
        if errors:
            raise SystemExit(f"the generated file has errors: {errors[0].message}")
        compile_s = float("nan")
        if compile_system is not None:
            compile_s, _ = best(
                args.repeats, lambda system=system: compile_system(system, args.mode)
            )
        total = parse_s + check_s + (0.0 if compile_system is None else compile_s)
        table.add_row(
            f"{size:,}",
            f"{len(text.encode()) / 1024:,.0f}",
            f"{parse_s:.3f}",
            f"{check_s:.3f}",
            f"{compile_s:.3f}",
            f"{total:.3f}",
            f"{total / size * 1000:.3f}",
        )
    console = Console()
    console.print(table)
    console.print(f"grammar tables built once per process in {grammar_s:.3f} s (not in the table)")


if __name__ == "__main__":
    main()

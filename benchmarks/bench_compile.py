"""Front-end speed: parse + check + compile of generated .fz files, and `fuzzc compile` end to end.

    python benchmarks/bench_compile.py [--sizes 100 1000 10000] [--repeats 3] [--mode exact]
    python benchmarks/bench_compile.py --cli [--sizes 1000 3000 10000] [--repeats 3]
        [--baseline DIR]

Each file has 8 inputs with 5 triangle terms each (universe [0, 10], fully covered), 2 outputs
with 5 terms each, and N distinct rules on 4 of the inputs (`if a is .. and b is .. and c is ..
and d is .. then y is .. and z is ..`, 43,750 possible), drawn with a fixed seed. The table
shows the best of `repeats` runs for each stage (time.perf_counter) and seconds per 1,000
rules: a constant last column is linear growth (the 100-rule row carries fixed costs).

`--cli` times the command a user runs, `fuzzc compile FILE -o OUT.pt`, in a fresh process
(Python start and every import included), median of `repeats`, next to its stages: the CLI's
imports and `import torch` (each timed inside a fresh interpreter), then, in this process, parse,
check, compile (the module), save (the artifact) and the summary table's parameter counts.
Each repeat also runs the API on the same file in a fresh process (load_system, compile_system,
save_artifact, timed inside it after its imports) and, with `--baseline DIR`, the command from
another source tree, alternately, so all see the same load; the table gives wall and CPU (user +
system) seconds and the load average before and after. Target (issue 9): 10,000 rules in under
2 s end to end.
"""

from __future__ import annotations

import argparse
import os
import random
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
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


def _seconds(code: str) -> float:
    """What a fresh interpreter prints for `code` (a time it measured itself)."""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(done.stdout.strip().splitlines()[-1])


# The API in a fresh process: the same work as `fuzzc compile` (read, parse, check, compile,
# save), timed inside the process after its imports; prints wall and CPU seconds.
_API_CODE = """
import sys, time
import torch
from fuzzc.api import compile_system, load_system, save_artifact
wall, cpu = time.perf_counter(), time.process_time()
save_artifact(compile_system(load_system(sys.argv[1])), sys.argv[2])
print(time.perf_counter() - wall, time.process_time() - cpu)
"""


def _child(argv: list[str], source: Path | None = None) -> tuple[float, float, str]:
    """(wall s, CPU s as user + system, stdout) of a child process: what /usr/bin/time says.

    `source`: a folder holding another fuzzc/ to run instead of this checkout's (`-m` puts the
    working folder first on the path, so the child runs there)."""
    env = None if source is None else {**os.environ, "PYTHONPATH": str(source)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, check=True, env=env, cwd=source)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, done.stdout


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def cli_stages(path: Path, target: Path, mode: str = "exact") -> dict[str, float]:
    """Seconds per stage of `fuzzc compile`, measured in one process (imports excluded)."""
    from fuzzc.api import read_source
    from fuzzc.compiler.compile import compile_system, count_parameters, save_artifact
    from fuzzc.language.check import check
    from fuzzc.language.parser import parse

    times: dict[str, float] = {}
    start = time.perf_counter()
    system = parse(read_source(path), str(path))
    times["parse"] = time.perf_counter() - start
    start = time.perf_counter()
    check(system)
    times["check"] = time.perf_counter() - start
    start = time.perf_counter()
    module = compile_system(system, mode)
    times["compile"] = time.perf_counter() - start
    start = time.perf_counter()
    save_artifact(module, target)
    times["save"] = time.perf_counter() - start
    start = time.perf_counter()
    count_parameters(module)
    times["summary"] = time.perf_counter() - start
    return times


def cli_table(sizes: list[int], repeats: int, baseline: Path | None = None) -> Table:
    """`fuzzc compile` in a fresh process against the API doing the same work, alternated.

    Each repeat runs the command (wall and CPU of the whole process, Python's start and every
    import included), then the API in a fresh process (timed inside it, after its imports),
    then, with `baseline`, the command from that source tree (e.g. `git archive` of an older
    commit): on a shared machine the three see the same load. Medians of `repeats`.
    """
    start_code = "import time; t = time.perf_counter(); import {0}; print(time.perf_counter() - t)"
    median = statistics.median
    table = Table(title=f"fuzzc compile end to end (fresh process), median of {repeats}")
    columns = ["rules", "CLI wall s", "CLI CPU s", "API wall s", "API CPU s", "CLI/API wall"]
    if baseline is not None:
        columns += ["baseline wall s", "baseline CPU s"]
    columns += ["CLI imports s", "import torch s", "parse s", "check s", "compile s", "save s"]
    for column in columns:
        table.add_column(column, justify="right")
    imports = median(_seconds(start_code.format("fuzzc.cli")) for _ in range(repeats))
    torch_s = median(_seconds(start_code.format("torch")) for _ in range(repeats))
    baseline = None if baseline is None else baseline.resolve()
    with tempfile.TemporaryDirectory() as folder:
        for size in sizes:
            path = Path(folder) / f"generated_{size}.fz"
            path.write_text(generate(size))
            target = Path(folder) / f"generated_{size}.pt"
            command = [sys.executable, "-m", "fuzzc.cli", "compile", str(path), "-o", str(target)]
            cli, api, old = [], [], []
            for _ in range(repeats):
                cli.append(_child(command)[:2])
                out = _child([sys.executable, "-c", _API_CODE, str(path), str(target)])[2]
                api.append(tuple(float(v) for v in out.split()))
                if baseline is not None:
                    old.append(_child(command, baseline)[:2])
            stages = [cli_stages(path, target) for _ in range(repeats)]
            split = {k: median(s[k] for s in stages) for k in stages[0]}
            cli_wall, cli_cpu = median(w for w, _ in cli), median(c for _, c in cli)
            api_wall, api_cpu = median(w for w, _ in api), median(c for _, c in api)
            row = [
                f"{size:,}",
                f"{cli_wall:.2f}",
                f"{cli_cpu:.2f}",
                f"{api_wall:.2f}",
                f"{api_cpu:.2f}",
                f"{cli_wall / api_wall:.2f}",
            ]
            if old:
                row += [f"{median(w for w, _ in old):.2f}", f"{median(c for _, c in old):.2f}"]
            row += [f"{imports:.2f}", f"{torch_s:.2f}"]
            row += [f"{split[k]:.3f}" for k in ("parse", "check", "compile", "save")]
            table.add_row(*row)
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=None)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--mode", default="exact", choices=["exact", "smooth"])
    parser.add_argument("--cli", action="store_true", help="time `fuzzc compile` end to end")
    parser.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="with --cli: also time the command from this source tree (holding fuzzc/)",
    )
    args = parser.parse_args()
    if args.cli:
        console = Console(width=200)
        console.print(f"load average before: {_load()}")
        table = cli_table(args.sizes or [1_000, 3_000, 10_000], args.repeats, args.baseline)
        console.print(table)
        console.print(f"load average after: {_load()}")
        return
    args.sizes = args.sizes or [100, 1_000, 10_000]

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

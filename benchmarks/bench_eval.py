"""Speed of smooth-mode inference: throughput on a shipped rule file, and training cost vs an MLP.

    python benchmarks/bench_eval.py [--points 1000000] [--repeats 50]

1. `smooth` forward (no gradient) on 1,000,000 points of `rules/nav.fz`, evaluations per second
   with torch.set_num_threads(1) and (2). If the file is missing or does not load, a generated
   nav-like system (5 inputs, 3 terms each, 243 rules, constant consequents) stands in, and the
   table says so.
2. forward + backward at batch 4096 of a first-order Takagi-Sugeno system with 4 inputs, 3
   gaussian terms each and all 81 rules (membership and consequent parameters learnable, rule
   weights fixed, as in ANFIS; also zeroth order, constant consequents) against an MLP
   4-64-64-1 (ReLU), in the same run: the two are timed alternately, `repeats` times each, and
   the table shows the medians (time.perf_counter) and their ratio. The default layout (packed)
   stores one tensor per group of terms, `layout=named` one per term parameter; the general path
   (log firing strengths, a row maximum and a softmax over the rules) is what a grid partition
   such as this one skips by normalising per input, its output one autograd Function with a
   hand-written backward (`fuzzc.compiler.smooth._GridTakagiSugeno`, term-major: (cells, N)
   firing strengths as outer products of the inputs' memberships). The CPU time of the timing
   thread (time.thread_time) is shown too: on a machine shared with other work it is the
   steadier of the two.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import torch
from rich.console import Console
from rich.table import Table

from fuzzc import ir
from fuzzc.compiler.compile import compile_system

ROOT = Path(__file__).resolve().parents[1]


def grid_tsk(
    n_inputs: int = 4, n_terms: int = 3, learn_weights: bool = False, order: int = 1
) -> ir.FuzzySystem:
    """All n_terms ** n_inputs rules of a first-order TSK system on [0, 1]^n_inputs."""
    inputs = tuple(
        ir.InputVariable(
            f"x{i}",
            0.0,
            1.0,
            tuple(
                ir.Term(f"t{j}", "gaussian", (j / (n_terms - 1), 0.5 / n_terms))
                for j in range(n_terms)
            ),
        )
        for i in range(n_inputs)
    )
    consequents, rules = [], []
    for k, combination in enumerate(itertools.product(range(n_terms), repeat=n_inputs)):
        antecedent: ir.Expression | None = None
        for i, j in enumerate(combination):
            p = ir.Proposition(f"x{i}", f"t{j}")
            antecedent = p if antecedent is None else ir.And(antecedent, p)
        assert antecedent is not None
        if order == 1:
            consequents.append(ir.Term(f"r{k}", "linear", (0.1,) * n_inputs + (0.0,)))
        else:
            consequents.append(ir.Term(f"r{k}", "constant", ((k % 7) / 3 - 1,)))
        rules.append(
            ir.Rule(
                antecedent,
                (ir.Proposition("y", f"r{k}"),),
                learn_weight=None if learn_weights else ir.Learn(enabled=False),
            )
        )
    output = ir.OutputVariable(
        "y",
        -10.0,
        10.0,
        tuple(consequents),
        aggregation=None,
        defuzzifier=ir.Defuzzifier("weighted_average", ts_type="takagi_sugeno"),
        default=0.0,
    )
    block = ir.RuleBlock("grid", tuple(rules), conjunction="algebraic_product", implication=None)
    return ir.FuzzySystem(f"tsk{len(rules)}", inputs, (output,), (block,), learn=ir.Learn())


def nav_like() -> ir.FuzzySystem:
    """A stand-in for rules/nav.fz: 5 inputs x 3 terms, 243 rules with constant consequents."""
    system = grid_tsk(n_inputs=5, n_terms=3)
    out = system.outputs[0]
    constants = tuple(
        ir.Term(t.name, "constant", ((i % 7) / 3 - 1,)) for i, t in enumerate(out.terms)
    )
    return replace(system, name="nav_like", outputs=(replace(out, terms=constants),))


def load_nav() -> tuple[ir.FuzzySystem, str]:
    path = ROOT / "rules" / "nav.fz"
    if not path.exists():
        return nav_like(), "generated nav-like system (rules/nav.fz not found)"
    try:
        from fuzzc.api import load_system

        return load_system(path), "rules/nav.fz"
    except Exception as err:  # noqa: BLE001 - the benchmark still runs on a stand-in
        try:
            from fuzzc.api import parse_text, read_source

            return parse_text(read_source(path), str(path)), "rules/nav.fz (parsed, not checked)"
        except Exception:  # noqa: BLE001
            return nav_like(), f"generated nav-like system (rules/nav.fz: {type(err).__name__})"


def throughput(system: ir.FuzzySystem, points: int, threads: int, repeats: int = 3) -> float:
    torch.set_num_threads(threads)
    module = compile_system(system, "smooth", torch.float32)
    generator = torch.Generator().manual_seed(0)
    lo = torch.tensor([v.minimum for v in system.inputs])
    hi = torch.tensor([v.maximum for v in system.inputs])
    x = lo + (hi - lo) * torch.rand(points, len(system.inputs), generator=generator)
    times = []
    with torch.no_grad():
        module(x[:1000])
        for _ in range(repeats):
            start = time.perf_counter()
            module(x)
            times.append(time.perf_counter() - start)
    return points / statistics.median(times)


def alternate(
    a: Callable[[], None], b: Callable[[], None], repeats: int
) -> tuple[list[float], list[float], list[float], list[float]]:
    """Time a and b alternately: wall-clock and thread CPU seconds of each call."""
    for _ in range(5):
        a()
        b()
    wall_a, wall_b, cpu_a, cpu_b = [], [], [], []
    for _ in range(repeats):
        for f, wall, cpu in ((a, wall_a, cpu_a), (b, wall_b, cpu_b)):
            w, c = time.perf_counter(), time.thread_time()
            f()
            cpu.append(time.thread_time() - c)
            wall.append(time.perf_counter() - w)
    return wall_a, wall_b, cpu_a, cpu_b


def training_step_ratio(
    threads: int,
    repeats: int,
    batch: int = 4096,
    learnable: bool = True,
    order: int = 1,
    layout: str = "packed",
    grid: bool = True,
) -> dict[str, float]:
    """One training step of each model. With `learnable=False` the fuzzy system's parameters are
    fixed and the gradient flows to the inputs instead: the same computation minus the
    bookkeeping of one autograd leaf per term parameter."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    system = grid_tsk(order=order)
    if not learnable:
        system = replace(system, learn=None)
    fuzzy = compile_system(system, "smooth", torch.float32, layout=layout)
    if not grid:  # the general path: log firing strengths, row maximum, softmax over rules
        fuzzy.engine.grid = None
    mlp = torch.nn.Sequential(
        torch.nn.Linear(4, 64),
        torch.nn.ReLU(),
        torch.nn.Linear(64, 64),
        torch.nn.ReLU(),
        torch.nn.Linear(64, 1),
    )
    x = torch.rand(batch, 4, requires_grad=not learnable)
    target = torch.rand(batch, 1)

    def step(model: torch.nn.Module) -> Callable[[], None]:
        def run() -> None:
            model.zero_grad(set_to_none=True)
            x.grad = None
            torch.nn.functional.mse_loss(model(x), target).backward()

        return run

    wall_f, wall_m, cpu_f, cpu_m = alternate(step(fuzzy), step(mlp), repeats)
    med = statistics.median
    return {
        "fuzzy_ms": med(wall_f) * 1e3,
        "mlp_ms": med(wall_m) * 1e3,
        "ratio": med(wall_f) / med(wall_m),
        "fuzzy_cpu_ms": med(cpu_f) * 1e3,
        "mlp_cpu_ms": med(cpu_m) * 1e3,
        "cpu_ratio": med(cpu_f) / med(cpu_m),
        "fuzzy_parameters": sum(p.numel() for p in fuzzy.parameters()),
        "fuzzy_tensors": len(list(fuzzy.parameters())),
        "mlp_parameters": sum(p.numel() for p in mlp.parameters()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    console = Console(width=140)  # the full table even when piped

    system, source = load_nav()
    table = Table(title=f"smooth forward, {args.points:,} points of {source}")
    table.add_column("threads", justify="right")
    table.add_column("evaluations / s", justify="right")
    for threads in (1, 2):
        table.add_row(str(threads), f"{throughput(system, args.points, threads):,.0f}")
    console.print(table)

    table = Table(
        title="forward + backward, batch 4096: TSK 4 inputs x 3 terms, 81 rules vs MLP 4-64-64-1"
    )
    table.add_column("fuzzy system", no_wrap=True)
    for column in (
        "threads",
        "fuzzy ms",
        "MLP ms",
        "ratio",
        "fuzzy CPU ms",
        "MLP CPU ms",
        "CPU ratio",
    ):
        table.add_column(column, justify="right")
    learned: dict[str, float] = {}
    cases = (
        ("1st order, learnable (packed, the default)", True, 1, 1, "packed", True),
        ("1st order, learnable (packed, the default)", True, 2, 1, "packed", True),
        ("1st order, learnable, general path", True, 1, 1, "packed", False),
        ("1st order, learnable, layout=named", True, 1, 1, "named", True),
        ("0th order, learnable", True, 1, 0, "packed", True),
        ("1st order, fixed (grad to x)", False, 1, 1, "packed", True),
    )
    for label, learnable, threads, order, layout, grid in cases:
        r = training_step_ratio(
            threads, args.repeats, learnable=learnable, order=order, layout=layout, grid=grid
        )
        learned = learned or r
        table.add_row(
            label,
            str(threads),
            f"{r['fuzzy_ms']:.2f}",
            f"{r['mlp_ms']:.2f}",
            f"{r['ratio']:.2f}x",
            f"{r['fuzzy_cpu_ms']:.2f}",
            f"{r['mlp_cpu_ms']:.2f}",
            f"{r['cpu_ratio']:.2f}x",
        )
    console.print(table)
    console.print(
        f"fuzzy: {learned['fuzzy_parameters']:.0f} learnable parameters in "
        f"{learned['fuzzy_tensors']:.0f} tensors (packed: one per group of terms; named: one "
        f"per term parameter); MLP: {learned['mlp_parameters']:.0f} in 6 tensors. The general "
        "path is the one any rule base takes; a grid partition normalises per input instead. "
        "Target (issue 12): ratio <= 1.0x."
    )


if __name__ == "__main__":
    main()

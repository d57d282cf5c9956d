"""fuzzc against its peers: the same systems, points and centroid resolution, one run.

    python benchmarks/bench_peers.py [--sizes 10000 1000000] [--budget 8] [--loop-points 200]
                                     [--resolution 1000] [--busy] [--sections ...]

Sections (`--sections peers grid reference latency`, all by default):

- peers: the systems below against pyfuzzylite, scikit-fuzzy and simpful;
- grid: grid-partitioned first-order Takagi-Sugeno systems (2 to 4 inputs, 2 to 5 gaussian sets
  each, every rule, product conjunction: ANFIS's shape), fuzzc exact f64 against pyfuzzylite;
- reference: every system of the reference set (../shared/reference/fuzzylite) at
  --reference-points uniform points, fuzzc exact f64 against pyfuzzylite: the median and the
  worst ratio, and the five slowest;
- latency: one row per call (an agent's step, `fuzzc run`), rules/nav.fz, rules/tipper.fz and
  rules/control.fz in exact (float64) and smooth (float32 and float64) mode, the median over
  --latency-calls calls; pyfuzzylite's one point for comparison;
- phases (only when named): where one call's time goes, phase by phase of the stacked plan,
  for the 2 x 2 and 3 x 2 grids at --phases-rows rows and at 2 rows (the fixed cost).

`--busy` starts a process that spins on one core for the whole run (the situation of a machine
shared with other work), then measures fuzzc exact f64 on the peers systems in a child process
with torch's defaults (no OMP_WAIT_POLICY, as in a user's program), its own spinner stopped and
resumed between alternate quiet and busy measurements: the last table shows the busy speed as a
fraction of the quiet one. The run ends with the issue's
targets, each marked met or not with the figure measured. The header gives the load average
before and after: on a shared machine compare ratios from the same run only.

Systems: the MATLAB tipper (reference mamdani/matlab/tipper.fll: 2 inputs, Mamdani), a 3-input
Mamdani tipper written below (the reference set has no Mamdani system with more than 2 inputs),
and a Takagi-Sugeno one (reference takagi_sugeno/octave/linear_tip_calculator.fll). Points are
uniform in each input's range (seed 0). Every library integrates the output at --resolution
samples, 1000 by default (fuzzylite and fuzzc: that many midpoints; scikit-fuzzy: a universe of
that many points; simpful: that many subdivisions).

- fuzzc: `compile_system` in exact mode (float64 and float32) and smooth mode (float32), in
  batches of --batch points, torch on every core the machine has (OMP_WAIT_POLICY=PASSIVE
  unless set: see below);
- pyfuzzylite 8: vectorised, `engine.input_values = array`, `engine.process()`;
- scikit-fuzzy and simpful: their per-point loops on --loop-points points.

A measurement runs batches until all points are done or --budget seconds have passed (passes
over the points repeat until --min-seconds have passed: a 10,000-point call is a millisecond),
and reports points / seconds; the `measured on` column says how many points that was (a peer's
rate on a subset stands for the full size: their cost is linear in the points). fuzzc exact f64
and pyfuzzylite are measured alternately, --repeats rounds: the rates are the medians of the
rounds, the ratios the median of each round's ratio (adjacent measurements share the moment's
load). `max |diff|` is the
largest difference from pyfuzzylite on the points both evaluated; `ratio` is fuzzc exact
(float64)'s evals/s divided by the row's.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import statistics
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

# Idle OpenMP workers sleep instead of spinning (set before torch loads): exact mode runs many
# small cache-sized operations, and on a shared machine a spinning worker takes the core the
# main thread needs, which made fuzzc's figures swing by 10x from run to run.
# The --busy comparison runs in a child process that keeps torch's defaults, as a user's does.
if os.environ.get("BENCH_PEERS_USER_DEFAULTS") != "1":
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from fuzzc import ir
from fuzzc.compiler.compile import compile_system
from fuzzc.interop import fll

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference" / "fuzzylite"

TIPPER3 = """\
Engine: tipper3
InputVariable: service
  range: 0.000 10.000
  term: poor Gaussian 0.000 1.500
  term: good Gaussian 5.000 1.500
  term: excellent Gaussian 10.000 1.500
InputVariable: food
  range: 0.000 10.000
  term: rancid Trapezoid 0.000 0.000 1.000 3.000
  term: delicious Trapezoid 7.000 9.000 10.000 10.000
InputVariable: ambience
  range: 0.000 10.000
  term: dull Triangle 0.000 0.000 5.000
  term: nice Triangle 0.000 5.000 10.000
  term: great Triangle 5.000 10.000 10.000
OutputVariable: tip
  range: 0.000 30.000
  aggregation: Maximum
  defuzzifier: Centroid 1000
  default: nan
  term: cheap Triangle 0.000 5.000 10.000
  term: average Triangle 10.000 15.000 20.000
  term: generous Triangle 20.000 25.000 30.000
RuleBlock:
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if service is poor or food is rancid then tip is cheap
  rule: if service is good and ambience is dull then tip is cheap
  rule: if service is good and ambience is nice then tip is average
  rule: if service is good and ambience is great then tip is generous
  rule: if food is delicious and ambience is great then tip is generous
  rule: if service is excellent or food is delicious then tip is generous
  rule: if service is excellent and ambience is dull then tip is average
"""


@dataclass(frozen=True)
class Case:
    name: str
    fll_text: str

    def system(self, resolution: int) -> ir.FuzzySystem:
        system = fll.read(self.fll_text, self.name)
        outputs = []
        for o in system.outputs:
            d = o.defuzzifier
            if d is not None and d.kind in ir.INTEGRAL_DEFUZZIFIERS:
                o = replace(o, defuzzifier=replace(d, resolution=resolution))
            outputs.append(o)
        return replace(system, outputs=tuple(outputs))


def cases() -> list[Case]:
    found = [Case("tipper (2-in Mamdani)", (REFERENCE / "mamdani/matlab/tipper.fll").read_text())]
    found.append(Case("tipper3 (3-in Mamdani)", TIPPER3))
    ts = REFERENCE / "takagi_sugeno/octave/linear_tip_calculator.fll"
    found.append(Case("linear_tip (Takagi-Sugeno)", ts.read_text()))
    portfolio = REFERENCE / "mamdani/octave/investment_portfolio.fll"
    found.append(Case("investment_portfolio (Einstein)", portfolio.read_text()))
    return found


def grid_case(n_inputs: int, n_sets: int) -> Case:
    """All n_sets ** n_inputs rules over gaussian sets, first-order consequents (bench_eval's
    generator), written as FLL so that both libraries read the same text."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_eval import grid_tsk

    system = grid_tsk(n_inputs, n_sets)
    return Case(f"grid {n_inputs} in x {n_sets} sets ({n_sets**n_inputs} rules)", fll.write(system))


def points(system: ir.FuzzySystem, n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    lo = np.array([v.minimum for v in system.inputs])
    hi = np.array([v.maximum for v in system.inputs])
    return lo + (hi - lo) * rng.random((n, len(system.inputs)))


@dataclass
class Measurement:
    rate: float  # evaluations per second
    measured: int  # points evaluated for the rate
    outputs: np.ndarray  # (measured, outputs) of the first points


def timed(evaluate: Callable[[np.ndarray], np.ndarray], x: np.ndarray, batch: int,
          budget: float, min_seconds: float = 0.0) -> Measurement:  # fmt: skip
    """Evaluate batches until done or out of time; the rate is points / seconds. With
    `min_seconds`, passes over all the points repeat until that much time has gone (a single
    call of 10,000 points takes a millisecond: one timing of it is mostly the moment's load)."""
    evaluate(x[: min(len(x), 64)])  # warm-up: first-call allocations and imports
    done, results = 0, []
    start = time.perf_counter()
    while True:
        position = 0
        while position < len(x):
            step = min(batch, len(x) - position)
            y = evaluate(x[position : position + step])
            if done < len(x):  # the first pass's outputs (for max |diff|)
                results.append(y)
            position += step
            done += step
            if time.perf_counter() - start > budget:
                break
        elapsed = time.perf_counter() - start
        if position < len(x) or elapsed >= min_seconds:
            break
    return Measurement(done / elapsed, done, np.concatenate(results))


@dataclass
class Paired:
    """fuzzc exact f64 and pyfuzzylite measured alternately, `repeats` rounds: each rate the
    median of its rounds, the ratio the median of the rounds' ratios (adjacent measurements see
    about the same load, so their ratio moves less than either rate)."""

    fuzzc: Measurement
    peer: Measurement
    ratio: float


def paired(ours: Callable[[np.ndarray], np.ndarray], peer: Callable[[np.ndarray], np.ndarray],
           x: np.ndarray, args) -> Paired:  # type: ignore[no-untyped-def]  # fmt: skip
    rounds: list[tuple[Measurement, Measurement]] = []
    for _ in range(args.repeats):
        theirs = timed(peer, x, min(len(x), 20_000), args.budget, args.min_seconds)
        mine = timed(ours, x, args.batch, args.budget, args.min_seconds)
        rounds.append((mine, theirs))

    def median_of(ms: list[Measurement]) -> Measurement:
        return sorted(ms, key=lambda m: m.rate)[len(ms) // 2]

    return Paired(
        median_of([m for m, _ in rounds]),
        median_of([t for _, t in rounds]),
        statistics.median(m.rate / t.rate for m, t in rounds),
    )


# ------------------------------------------------------------------------------------ fuzzc


def fuzzc_evaluator(system: ir.FuzzySystem, mode: str, dtype: torch.dtype) -> Callable:
    module = compile_system(system, mode, dtype)

    def evaluate(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return module(torch.as_tensor(x, dtype=dtype)).double().numpy()

    return evaluate


# ------------------------------------------------------------------------------ pyfuzzylite


def pyfuzzylite_evaluator(case: Case, resolution: int) -> Callable:
    import fuzzylite as fl

    engine = fl.FllImporter().from_string(case.fll_text)
    for output in engine.output_variables:
        if isinstance(output.defuzzifier, fl.IntegralDefuzzifier):
            output.defuzzifier.resolution = resolution

    def evaluate(x: np.ndarray) -> np.ndarray:
        engine.input_values = x
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            engine.process()
        return np.asarray(engine.output_values, dtype=float).reshape(len(x), -1)

    return evaluate


# ----------------------------------------------------------------------------- scikit-fuzzy


class Unsupported(Exception):
    """The peer cannot express this system (the table says n/a)."""


def _shape(kind: str, params: tuple[float, ...], universe: np.ndarray) -> np.ndarray:
    import skfuzzy as fuzz

    if kind == "triangle":
        return fuzz.trimf(universe, list(params))
    if kind == "trapezoid":
        return fuzz.trapmf(universe, list(params))
    if kind == "gaussian":
        return fuzz.gaussmf(universe, params[0], params[1])
    raise Unsupported(kind)


def skfuzzy_evaluator(system: ir.FuzzySystem, resolution: int) -> Callable:
    from skfuzzy import control as ctrl

    if any(o.defuzzifier.kind != "centroid" for o in system.outputs):
        raise Unsupported("scikit-fuzzy has no Takagi-Sugeno inference")
    variables: dict[str, object] = {}
    for v in system.inputs:
        # inputs are fuzzified by interpolation on this universe: sample it finely
        variables[v.name] = ctrl.Antecedent(np.linspace(v.minimum, v.maximum, 10001), v.name)
    for v in system.outputs:
        universe = np.linspace(v.minimum, v.maximum, resolution)
        variables[v.name] = ctrl.Consequent(universe, v.name)
    for v in (*system.inputs, *system.outputs):
        for t in v.terms:
            variables[v.name][t.name] = _shape(t.kind, t.params, variables[v.name].universe)  # type: ignore[index, attr-defined]

    def expression(node: ir.Expression):  # type: ignore[no-untyped-def]
        if isinstance(node, ir.Proposition):
            if node.hedges:
                raise Unsupported("hedges")
            return variables[node.variable][node.term]  # type: ignore[index]
        if isinstance(node, ir.Not):
            return ~expression(node.operand)
        left, right = expression(node.left), expression(node.right)
        return left & right if isinstance(node, ir.And) else left | right

    rules = [
        ctrl.Rule(expression(r.antecedent), [variables[c.variable][c.term] for c in r.consequents])  # type: ignore[index]
        for _, r in system.rules()
    ]
    simulation = ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))
    names = [v.name for v in system.inputs]
    outputs = [v.name for v in system.outputs]

    def evaluate(x: np.ndarray) -> np.ndarray:
        rows = []
        for row in x:
            for name, value in zip(names, row, strict=True):
                simulation.input[name] = value
            simulation.compute()
            rows.append([simulation.output[o] for o in outputs])
        return np.asarray(rows, dtype=float)

    return evaluate


# ---------------------------------------------------------------------------------- simpful


def simpful_evaluator(system: ir.FuzzySystem, resolution: int) -> Callable:
    import simpful as sf

    fs = sf.FuzzySystem(show_banner=False, verbose=False)
    quiet = contextlib.redirect_stdout(io.StringIO())  # simpful prints what it detects
    sugeno = all(o.defuzzifier.kind == "weighted_average" for o in system.outputs)
    variables = system.inputs if sugeno else (*system.inputs, *system.outputs)
    for v in variables:
        sets = []
        for t in v.terms:
            p = t.params
            if t.kind == "triangle":
                sets.append(sf.FuzzySet(points=[[p[0], 0], [p[1], 1], [p[2], 0]], term=t.name))
            elif t.kind == "trapezoid":
                points_ = [[p[0], 0], [p[1], 1], [p[2], 1], [p[3], 0]]
                sets.append(sf.FuzzySet(points=points_, term=t.name))
            elif t.kind == "gaussian":
                sets.append(sf.FuzzySet(function=sf.Gaussian_MF(p[0], p[1]), term=t.name))
            else:
                raise Unsupported(t.kind)
        fs.add_linguistic_variable(
            v.name, sf.LinguisticVariable(sets, universe_of_discourse=[v.minimum, v.maximum])
        )
    if sugeno:
        names = [v.name for v in system.inputs]
        for o in system.outputs:
            for t in o.terms:
                if t.kind == "constant":
                    fs.set_crisp_output_value(t.name, t.params[0])
                elif t.kind == "linear":
                    terms = [f"{c!r}*{n}" for c, n in zip(t.params, names, strict=False)]
                    fs.set_output_function(t.name, " + ".join([*terms, repr(t.params[-1])]))
                else:
                    raise Unsupported(t.kind)

    def expression(node: ir.Expression) -> str:
        if isinstance(node, ir.Proposition):
            if node.hedges:
                raise Unsupported("hedges")
            return f"({node.variable} IS {node.term})"
        if isinstance(node, ir.Not):
            return f"(NOT {expression(node.operand)})"
        word = "AND" if isinstance(node, ir.And) else "OR"
        return f"({expression(node.left)} {word} {expression(node.right)})"

    rules = []
    for _, r in system.rules():
        (c,) = r.consequents
        rules.append(f"IF {expression(r.antecedent)} THEN ({c.variable} IS {c.term})")
    fs.add_rules(rules)
    inputs = [v.name for v in system.inputs]
    outputs = [v.name for v in system.outputs]

    def evaluate(x: np.ndarray) -> np.ndarray:
        rows = []
        for row in x:
            for name, value in zip(inputs, row, strict=True):
                fs.set_variable(name, float(value))
            with quiet:
                if sugeno:
                    result = fs.Sugeno_inference(outputs)
                else:
                    result = fs.Mamdani_inference(outputs, subdivisions=resolution)
            rows.append([result[o] for o in outputs])
        return np.asarray(rows, dtype=float)

    return evaluate


# ------------------------------------------------------------------------------------- main


def fmt_rate(rate: float) -> str:
    return f"{rate:,.0f}"


@dataclass
class Target:
    what: str
    measured: str
    met: bool


def load_text() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f}"


def peers_section(args, console: Console, targets: list[Target]) -> None:  # type: ignore[no-untyped-def]
    table = Table(title="fuzzc vs peers: evaluations per second (higher is better)")
    columns = ("system", "points", "library", "evals/s", "measured on", "fuzzc exact f64 / this",
               "max |diff| vs pyfuzzylite")  # fmt: skip
    for column in columns:
        table.add_column(column, justify="left" if column in ("system", "library") else "right")
    for case in cases():
        system = case.system(args.resolution)
        for size in args.sizes:
            x = points(system, size)
            rows: list[tuple[str, Measurement | str]] = []
            pyfuzzylite = pyfuzzylite_evaluator(case, args.resolution)
            pair = paired(fuzzc_evaluator(system, "exact", torch.float64), pyfuzzylite, x, args)
            reference = pair.peer
            rows.append(("fuzzc exact f64", pair.fuzzc))
            for label, mode, dtype in (
                ("fuzzc exact f32", "exact", torch.float32),
                ("fuzzc smooth f32", "smooth", torch.float32),
            ):
                evaluate = fuzzc_evaluator(system, mode, dtype)
                rows.append((label, timed(evaluate, x, args.batch, args.budget, args.min_seconds)))
            rows.append(("pyfuzzylite (vectorised)", reference))
            subset = x[: args.loop_points]
            for label, make in (
                ("scikit-fuzzy (per point)", skfuzzy_evaluator),
                ("simpful (per point)", simpful_evaluator),
            ):
                try:
                    with contextlib.redirect_stdout(io.StringIO()):  # simpful's notices
                        evaluate = make(system, args.resolution)
                    rows.append((label, timed(evaluate, subset, len(subset), args.budget)))
                except Unsupported as why:
                    rows.append((label, f"n/a ({why})"))
            base = rows[0][1]
            assert isinstance(base, Measurement)
            for label, m in rows:
                if isinstance(m, str):
                    table.add_row(case.name, f"{size:,}", label, m, "", "", "")
                    continue
                table.add_row(
                    case.name,
                    f"{size:,}",
                    label,
                    fmt_rate(m.rate),
                    f"{m.measured:,}",
                    f"{pair.ratio if m is reference else base.rate / m.rate:.2f}x"
                    if label != rows[0][0]
                    else "1",
                    f"{max_diff(m, reference):.1e}",
                )
            table.add_section()
            ratio = pair.ratio
            need = 100.0 if case.name.startswith("tipper") else 10.0
            if case.name.startswith("tipper") and size < 1_000_000:
                continue  # the Mamdani targets are at 1M points
            targets.append(
                Target(
                    f"{case.name} at {size:,} points: >= {need:.0f}x pyfuzzylite",
                    f"{ratio:.1f}x",
                    ratio >= need,
                )  # fmt: skip
            )
    console.print(table)


def max_diff(m: Measurement, reference: Measurement) -> float:
    shared = min(len(m.outputs), len(reference.outputs))
    diff = np.abs(m.outputs[:shared] - reference.outputs[:shared])
    return float(np.nanmax(diff)) if shared and not np.isnan(diff).all() else math.nan


def grid_section(args, console: Console, targets: list[Target]) -> None:  # type: ignore[no-untyped-def]
    table = Table(title="grid-partitioned Takagi-Sugeno (gaussian sets, product, linear "
                  "consequents): evaluations per second")  # fmt: skip
    for column in ("system", "points", "fuzzc exact f64", "pyfuzzylite", "measured on",
                   "ratio", "max |diff|"):  # fmt: skip
        table.add_column(column, justify="left" if column == "system" else "right")
    worst: tuple[float, str] = (math.inf, "")
    for n_inputs in (2, 3, 4):
        for n_sets in (2, 3, 4, 5):
            case = grid_case(n_inputs, n_sets)
            system = case.system(args.resolution)
            for size in args.sizes:
                x = points(system, size)
                pair = paired(fuzzc_evaluator(system, "exact", torch.float64),
                              pyfuzzylite_evaluator(case, args.resolution), x, args)  # fmt: skip
                fuzzc, reference, ratio = pair.fuzzc, pair.peer, pair.ratio
                worst = min(worst, (ratio, f"{case.name} at {size:,}"))
                table.add_row(
                    case.name,
                    f"{size:,}",
                    fmt_rate(fuzzc.rate),
                    fmt_rate(reference.rate),
                    f"{reference.measured:,}",
                    f"{ratio:.1f}x",
                    f"{max_diff(fuzzc, reference):.1e}",
                )
            table.add_section()
    console.print(table)
    targets.append(Target("every grid system (2-4 inputs x 2-5 sets), every size: >= 10x",
                          f"worst {worst[0]:.1f}x ({worst[1]})", worst[0] >= 10.0))  # fmt: skip


def reference_section(args, console: Console, targets: list[Target]) -> None:  # type: ignore[no-untyped-def]
    import fuzzylite as fl

    ratios: list[tuple[float, str, float, float]] = []
    n = args.reference_points
    for path in sorted(REFERENCE.rglob("*.fll")):
        text = path.read_text()
        system = fll.read(text, path.stem)
        x = points(system, n)
        module = compile_system(system, "exact", torch.float64)
        xt = torch.as_tensor(x)
        engine = fl.FllImporter().from_string(text)

        def peer(engine=engine, x=x) -> None:  # type: ignore[no-untyped-def]
            engine.input_values = x
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                engine.process()

        def ours(module=module, xt=xt) -> None:  # type: ignore[no-untyped-def]
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                module(xt)

        peer_s = median_seconds(peer, 3)
        ours_s = median_seconds(ours, 7)
        ratios.append((peer_s / ours_s, str(path.relative_to(REFERENCE)), n / ours_s, n / peer_s))
    ratios.sort()
    median = statistics.median(r for r, *_ in ratios)
    table = Table(title=f"the reference set: {len(ratios)} systems at {n:,} uniform points, fuzzc "
                  "exact f64 / pyfuzzylite (median of repeated calls each)")  # fmt: skip
    for column in ("", "system", "fuzzc evals/s", "pyfuzzylite evals/s", "ratio"):
        table.add_column(column, justify="left" if column in ("", "system") else "right")
    table.add_row("median", "", "", "", f"{median:.1f}x")
    for i, (ratio, name, ours_rate, peer_rate) in enumerate(ratios[:5]):
        label = "worst" if i == 0 else f"{i + 1}th slowest" if i > 2 else f"{i + 1}nd slowest"
        table.add_row(label if i else "worst", name, fmt_rate(ours_rate), fmt_rate(peer_rate),
                      f"{ratio:.1f}x")  # fmt: skip
    table.add_row("best", ratios[-1][1], fmt_rate(ratios[-1][2]), fmt_rate(ratios[-1][3]),
                  f"{ratios[-1][0]:.1f}x")  # fmt: skip
    console.print(table)
    targets.append(Target(f"reference set median at {n:,} points: >= 10x",
                          f"{median:.1f}x (worst {ratios[0][0]:.1f}x: {ratios[0][1]})",
                          median >= 10.0))  # fmt: skip


def median_seconds(f: Callable[[], None], repeats: int) -> float:
    f()  # warm-up: compiled plans, allocations
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def latency_section(args, console: Console, targets: list[Target]) -> None:  # type: ignore[no-untyped-def]
    import fuzzylite as fl

    from fuzzc.interop import load

    table = Table(title=f"one row per call: microseconds (median of {args.latency_calls:,} calls, "
                  "a new row each; lower is better)")  # fmt: skip
    for column in ("rules", "fuzzc exact f64", "fuzzc smooth f32", "fuzzc smooth f64",
                   "pyfuzzylite (one point)"):  # fmt: skip
        table.add_column(column, justify="left" if column == "rules" else "right")
    worst = 0.0
    for name in ("nav.fz", "tipper.fz", "control.fz"):
        system = load(ROOT / "rules" / name)
        rows = points(system, args.latency_calls)
        cells = []
        for mode, dtype in (("exact", torch.float64), ("smooth", torch.float32),
                            ("smooth", torch.float64)):  # fmt: skip
            module = compile_system(system, mode, dtype)
            tensors = [torch.tensor(row, dtype=dtype)[None] for row in rows]
            with torch.no_grad():
                for t in tensors[:50]:
                    module(t)
                times = []
                for t in tensors:
                    start = time.perf_counter()
                    module(t)
                    times.append(time.perf_counter() - start)
            micro = statistics.median(times) * 1e6
            if name in ("nav.fz", "tipper.fz"):
                worst = max(worst, micro)
            cells.append(f"{micro:.1f}")
        engine = fl.FllImporter().from_string(fll.write(replace(system, safety=())))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            times = []
            for row in rows[: min(len(rows), 500)]:
                start = time.perf_counter()
                for variable, value in zip(engine.input_variables, row, strict=True):
                    variable.value = value
                engine.process()
                times.append(time.perf_counter() - start)
        cells.append(f"{statistics.median(times) * 1e6:.1f}")
        table.add_row(f"rules/{name}", *cells)
    console.print(table)
    targets.append(Target("one row, rules/nav.fz and rules/tipper.fz, exact and smooth: <= 50 us",
                          f"slowest {worst:.1f} us", worst <= 50.0))  # fmt: skip


def phases_section(args, console: Console, targets: list[Target]) -> None:  # type: ignore[no-untyped-def]
    """Where one call's time goes: the small grids at --phases-rows rows and at 2 rows (the
    fixed cost), each phase of the stacked plan timed by wrapping its function, the median
    over repeated calls (microseconds of wall time, one thread, no gradients)."""
    from fuzzc.compiler import stacked

    phases = [
        (stacked, "_columns", "inputs transposed (numpy)"),
        (stacked.StackedExact, "_memberships", "memberships"),
        (stacked.StackedExact, "_degrees", "rule degrees"),
        (stacked, "_dense_value", "outputs from the product's rows"),
        (stacked, "_default_and_range", "default and range"),
        (stacked.StackedExact, "_block", "block"),
        (stacked.StackedExact, "__call__", "plan"),
    ]
    spent: dict[str, float] = {}
    originals = []

    def timing(function, label):  # type: ignore[no-untyped-def]
        def timed_phase(*a, **k):  # type: ignore[no-untyped-def]
            start = time.perf_counter()
            try:
                return function(*a, **k)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - start

        return timed_phase

    for owner, name, label in phases:
        originals.append((owner, name, getattr(owner, name)))
        setattr(owner, name, timing(getattr(owner, name), label))
    threads_before = torch.get_num_threads()
    torch.set_num_threads(1)
    table = Table(title="one call of fuzzc exact f64, by phase: microseconds (median of "
                  f"{args.phases_calls:,} calls; {load_text()})")  # fmt: skip
    table.add_column("phase", justify="left")
    cells = [(n_inputs, n_sets, rows) for n_inputs, n_sets in ((2, 2), (3, 2))
             for rows in (args.phases_rows, 2)]  # fmt: skip
    for n_inputs, n_sets, rows in cells:
        table.add_column(f"grid {n_inputs} x {n_sets}, {rows:,} rows", justify="right")
    columns = []
    try:
        for n_inputs, n_sets, rows in cells:
            system = grid_case(n_inputs, n_sets).system(args.resolution)
            module = compile_system(system, "exact", torch.float64)
            x = points(system, rows)
            per: dict[str, list[float]] = {}
            with torch.no_grad():
                for call in range(args.phases_calls + 100):
                    spent.clear()
                    start = time.perf_counter()
                    module(torch.as_tensor(x, dtype=torch.float64)).double().numpy()
                    total = time.perf_counter() - start
                    if call >= 100:  # warm-up first
                        per.setdefault("the call (as bench_peers times it)", []).append(total)
                        for label, seconds in spent.items():
                            per.setdefault(label, []).append(seconds)
            m = {label: statistics.median(v) * 1e6 for label, v in per.items()}
            m["module dispatch (the call less the plan)"] = (
                m["the call (as bench_peers times it)"] - m["plan"]
            )
            m["plan outside the block (clamp, finiteness)"] = (
                m["plan"] - m["block"] - m["inputs transposed (numpy)"]
            )
            m["block: the product, views, glue"] = m["block"] - sum(
                m[label] for label in ("memberships", "rule degrees",
                                       "outputs from the product's rows", "default and range")
            )  # fmt: skip
            columns.append(m)
    finally:
        for owner, name, function in originals:
            setattr(owner, name, function)
        torch.set_num_threads(threads_before)
    for label in columns[0]:
        table.add_row(label, *(f"{m[label]:.1f}" for m in columns))
    console.print(table)


def spinner() -> subprocess.Popen[bytes]:
    """A process that keeps one core busy until terminated, in a session of its own, as
    another program's would be. (With the kernel's autogroup scheduling,
    /proc/sys/kernel/sched_autogroup_enabled = 1 here, a busy machine's CPU time is shared
    between sessions first: a spinner in the benchmark's own session halved the benchmark's
    share whatever fuzzc did, 43-61% of the quiet speed at 85-98% of its speed per CPU second,
    while one in its own session takes only its share of the machine.)"""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)


def robustness(args, console: Console) -> Target:  # type: ignore[no-untyped-def]
    """fuzzc exact f64 on the peers systems with and without a spinning process, alternately.

    Runs in the child process `--busy` starts, with torch's default OpenMP settings (no
    OMP_WAIT_POLICY: what a user's program has). The spinner is stopped (SIGSTOP) for each
    quiet measurement and resumed (SIGCONT) for the busy one, three times, so both see the same
    background load of the rest of the machine; the medians are compared. A third measurement
    per round, quiet on one thread (FUZZC_THREADS=1), says what one core alone gives: where
    the quiet speed used both cores, the busy one can only approach this.
    """
    import signal

    busy = spinner()
    # (evals per wall second, evals per CPU second of this process) per measurement
    quiet_runs: dict[tuple[str, int], list[tuple[float, float]]] = {}
    busy_runs: dict[tuple[str, int], list[tuple[float, float]]] = {}
    single_runs: dict[tuple[str, int], list[tuple[float, float]]] = {}
    try:
        for case in cases():
            system = case.system(args.resolution)
            evaluate = fuzzc_evaluator(system, "exact", torch.float64)
            for size in args.sizes:
                x = points(system, size)
                for _ in range(3):
                    for runs, signal_, one_thread in (
                        (quiet_runs, signal.SIGSTOP, False),
                        (busy_runs, signal.SIGCONT, False),
                        (single_runs, signal.SIGSTOP, True),
                    ):
                        busy.send_signal(signal_)
                        if one_thread:  # threads.py reads it per call
                            os.environ["FUZZC_THREADS"] = "1"
                        time.sleep(0.05)
                        cpu = time.process_time()
                        try:  # repeated passes: a 10,000-point call alone is a millisecond
                            m = timed(evaluate, x, args.batch, args.budget, args.min_seconds)
                        finally:
                            os.environ.pop("FUZZC_THREADS", None)
                        cpu_rate = m.measured / max(time.process_time() - cpu, 1e-9)
                        runs.setdefault((case.name, size), []).append((m.rate, cpu_rate))
    finally:
        busy.send_signal(signal.SIGCONT)
        busy.terminate()
        busy.wait()
    table = Table(title="fuzzc exact f64 with a core kept busy, against the same without (torch "
                  f"defaults: OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}; medians of 3 "
                  "alternations)")  # fmt: skip
    for column in ("system", "points", "quiet evals/s", "busy evals/s", "busy / quiet",
                   "busy / quiet per CPU second", "quiet, one thread",
                   "busy / one thread"):  # fmt: skip
        table.add_column(column, justify="left" if column == "system" else "right")
    lowest = lowest_single = math.inf
    for key, runs in quiet_runs.items():
        quiet = statistics.median(r for r, _ in runs)
        loaded = statistics.median(r for r, _ in busy_runs[key])
        single = statistics.median(r for r, _ in single_runs[key])
        cpu = statistics.median(c for _, c in busy_runs[key]) / statistics.median(
            c for _, c in runs
        )
        lowest = min(lowest, loaded / quiet)
        lowest_single = min(lowest_single, loaded / single)
        table.add_row(key[0], f"{key[1]:,}", fmt_rate(quiet), fmt_rate(loaded),
                      f"{loaded / quiet:.0%}", f"{cpu:.0%}", fmt_rate(single),
                      f"{loaded / single:.0%}")  # fmt: skip
    console.print(table)
    console.print(f"{load_text()} after the busy measurements")
    return Target("busy machine: >= 80% of the quiet speed",
                  f"lowest {lowest:.0%} (of one quiet thread's: {lowest_single:.0%})",
                  lowest >= 0.8)  # fmt: skip


def robustness_in_child(args) -> str:  # type: ignore[no-untyped-def]
    """`robustness` in a process with torch's default environment; its printed output."""
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    env["BENCH_PEERS_USER_DEFAULTS"] = "1"
    command = [sys.executable, __file__, "--robustness", "--budget", str(args.budget),
               "--batch", str(args.batch), "--resolution", str(args.resolution),
               "--min-seconds", str(args.min_seconds),
               "--sizes", *map(str, args.sizes)]  # fmt: skip
    return subprocess.run(command, env=env, capture_output=True, text=True, check=True).stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 1_000_000])
    parser.add_argument("--budget", type=float, default=8.0, help="seconds per measurement")
    parser.add_argument("--batch", type=int, default=16_384, help="points per fuzzc call")
    parser.add_argument("--loop-points", type=int, default=200, help="per-point peers' subset")
    parser.add_argument("--resolution", type=int, default=1000, help="integration samples")
    parser.add_argument("--busy", action="store_true", help="a spinning process beside the run")
    parser.add_argument("--sections", nargs="+", default=["peers", "grid", "reference", "latency"],
                        choices=["peers", "grid", "reference", "latency", "phases"])  # fmt: skip
    parser.add_argument("--phases-rows", type=int, default=10_000)
    parser.add_argument("--phases-calls", type=int, default=600)
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="alternate rounds of fuzzc and pyfuzzylite per row (medians)",
    )
    parser.add_argument(
        "--min-seconds",
        type=float,
        default=0.3,
        help="repeat passes over the points until a measurement is this long",
    )
    parser.add_argument("--reference-points", type=int, default=10_000)
    parser.add_argument("--latency-calls", type=int, default=2_000)
    parser.add_argument("--robustness", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()

    console = Console(width=170)
    console.print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads (fuzzc picks per call, "
        f"see fuzzc/compiler/threads.py), OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}; "
        f"budget {args.budget} s per measurement; centroid resolution {args.resolution} "
        f"everywhere; {os.cpu_count()} cores; {load_text()}"
    )
    targets: list[Target] = []
    if args.robustness:  # the child process of --busy
        target = robustness(args, console)
        print(f"TARGET|{target.measured}|{int(target.met)}", flush=True)
        return
    busy = spinner() if args.busy else None
    try:
        if busy is not None:
            console.print(f"busy: process {busy.pid} spins on a core for the whole run")
        sections = {"peers": peers_section, "grid": grid_section,
                    "reference": reference_section, "latency": latency_section,
                    "phases": phases_section}  # fmt: skip
        for name, section in sections.items():
            if name in args.sections:
                section(args, console, targets)
    finally:
        if busy is not None:
            busy.terminate()
            busy.wait()
    if args.busy:
        for line in robustness_in_child(args).splitlines():
            if line.startswith("TARGET|"):
                _, measured, met = line.split("|")
                targets.append(Target("busy machine: >= 80% of the quiet speed", measured,
                                      met == "1"))  # fmt: skip
            else:
                console.print(line, markup=False, highlight=False)
    table = Table(title=f"targets (issue 10); {load_text()} at the end")
    for column in ("target", "measured", "met"):
        table.add_column(column)
    for t in targets:
        table.add_row(t.what, t.measured, "yes" if t.met else "NO")
    console.print(table)


if __name__ == "__main__":
    main()

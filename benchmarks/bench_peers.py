"""fuzzc against its peers: the same systems, points and centroid resolution, one run.

    python benchmarks/bench_peers.py [--sizes 10000 1000000] [--budget 8] [--loop-points 200]
                                     [--resolution 1000]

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

A measurement runs batches until all points are done or --budget seconds have passed, and
reports points / seconds; the `measured on` column says how many points that was (a peer's rate
on a subset stands for the full size: their cost is linear in the points). `max |diff|` is the
largest difference from pyfuzzylite on the points both evaluated; `ratio` is fuzzc exact
(float64)'s evals/s divided by the row's.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

# Idle OpenMP workers sleep instead of spinning (set before torch loads): exact mode runs many
# small cache-sized operations, and on a shared machine a spinning worker takes the core the
# main thread needs, which made fuzzc's figures swing by 10x from run to run.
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
    return found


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
          budget: float) -> Measurement:  # fmt: skip
    """Evaluate batches until done or out of time; the rate is points / seconds."""
    evaluate(x[: min(len(x), 64)])  # warm-up: first-call allocations and imports
    done, results = 0, []
    start = time.perf_counter()
    while done < len(x):
        results.append(evaluate(x[done : done + batch]))
        done += min(batch, len(x) - done)
        if time.perf_counter() - start > budget:
            break
    elapsed = time.perf_counter() - start
    return Measurement(done / elapsed, done, np.concatenate(results))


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 1_000_000])
    parser.add_argument("--budget", type=float, default=8.0, help="seconds per measurement")
    parser.add_argument("--batch", type=int, default=16_384, help="points per fuzzc call")
    parser.add_argument("--loop-points", type=int, default=200, help="per-point peers' subset")
    parser.add_argument("--resolution", type=int, default=1000, help="integration samples")
    args = parser.parse_args()

    console = Console(width=170)
    console.print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; budget {args.budget} s "
        f"per measurement; centroid resolution {args.resolution} everywhere"
    )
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
            reference = timed(pyfuzzylite, x, min(size, 20_000), args.budget)
            for label, mode, dtype in (
                ("fuzzc exact f64", "exact", torch.float64),
                ("fuzzc exact f32", "exact", torch.float32),
                ("fuzzc smooth f32", "smooth", torch.float32),
            ):
                rows.append(
                    (label, timed(fuzzc_evaluator(system, mode, dtype), x, args.batch, args.budget))
                )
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
                shared = min(len(m.outputs), len(reference.outputs))
                diff = np.abs(m.outputs[:shared] - reference.outputs[:shared])
                worst = float(np.nanmax(diff)) if shared and not np.isnan(diff).all() else math.nan
                table.add_row(
                    case.name,
                    f"{size:,}",
                    label,
                    fmt_rate(m.rate),
                    f"{m.measured:,}",
                    f"{base.rate / m.rate:.2f}x" if label != rows[0][0] else "1",
                    f"{worst:.1e}",
                )
            table.add_section()
    console.print(table)


if __name__ == "__main__":
    main()

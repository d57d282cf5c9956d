"""The Mackey-Glass example end to end: the series, `fuzzc init`, the default `fuzzc fit`, and
a learned file that stays readable (sets in order, inside and narrower than their universes,
`fuzzc diff` showing what moved). The full benchmark is benchmarks/bench_fit.py."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from types import ModuleType

import torch
from typer.testing import CliRunner

from fuzzc.api import load_system
from fuzzc.cli import app
from fuzzc.compiler.compile import compile_system
from fuzzc.learning import shapes

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "mackey_glass"


def _make_data() -> ModuleType:
    spec = importlib.util.spec_from_file_location("mackey_glass_data", EXAMPLE / "make_data.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_series_follows_the_delay_equation() -> None:
    x = _make_data().series(length=40)
    # Before the delay reaches the start, the history is zero: pure decay, x(t) = 1.2 e^(-t/10).
    for t in (1, 5, 16):
        assert math.isclose(x[t], 1.2 * math.exp(-0.1 * t), rel_tol=1e-9)
    # Afterwards the delayed production term lifts it off that curve.
    assert x[30] > 1.2 * math.exp(-3.0) + 0.1
    train, test = _make_data().rows()
    assert len(train) == len(test) == 500
    assert train[0][-1] == train[6][-2]  # x(t+6) of row t is x(t) of row t+6


def test_default_fit_learns_a_readable_file(tmp_path: Path) -> None:
    make_data = _make_data()
    make_data.main(str(tmp_path))
    start, learned = tmp_path / "start.fz", tmp_path / "learned.fz"
    runner = CliRunner()
    train = str(tmp_path / "train.csv")
    made = runner.invoke(app, ["init", train, "-t", "next", "--terms", "2", "-o", str(start)])
    assert made.exit_code == 0 and "init: 16 rules" in made.output, made.output
    args = ["fit", str(start), train, "-t", "next", "-o", str(learned), "--epochs", "150", "-q"]
    fitted = runner.invoke(app, args)
    assert fitted.exit_code == 0, fitted.output
    assert "fit (hybrid)" in fitted.output and "warning" not in fitted.output

    system = load_system(learned)
    _, test = make_data.rows()
    x = torch.tensor([row[:-1] for row in test], dtype=torch.float32)
    y = torch.tensor([row[-1] for row in test], dtype=torch.float64)
    with torch.no_grad():
        prediction = compile_system(system, mode="smooth")(x)[:, 0].double()
    ndei = float(((prediction - y) ** 2).mean().sqrt()) / float(y.std())
    assert ndei < NDEI_BAR, ndei

    for variable in system.inputs:
        span = variable.maximum - variable.minimum
        centres = [shapes.centre(t.kind, t.params) for t in variable.terms]
        widths = [shapes.width(t.kind, t.params) for t in variable.terms]
        assert centres == sorted(centres), (variable.name, centres)
        assert all(variable.minimum <= c <= variable.maximum for c in centres)
        assert all(0 < w < span for w in widths), (variable.name, widths, span)

    # Relative weights: the strongest rule keeps a weight near 1, so --min-weight pruning
    # removes only rules that faded against it (once, every weight shrank to about 0.02).
    weights = [rule.weight for block in system.rule_blocks for rule in block.rules]
    assert max(weights) > 0.9, weights

    moved = runner.invoke(app, ["diff", str(start), str(learned)])
    assert moved.exit_code == 0, moved.output
    for variable in system.inputs:  # every input's sets moved, and the table names them
        assert variable.name in moved.output
    assert moved.output.count("moved") + moved.output.count("reshaped") >= len(system.inputs)


# Measured: test NDEI 0.0084 after 150 epochs (0.0085 and 0.0082 with seeds 1 and 2); the bar
# leaves room for float rounding across platforms, and is below the 0.011 that every setting
# reached on the series of the earlier integrator (delayed values interpolated within a step).
NDEI_BAR = 0.0105

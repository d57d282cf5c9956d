"""Jang's hybrid rule: least-squares consequents, gradient premises; and the L-BFGS method."""

from __future__ import annotations

import math
import os
import signal
from pathlib import Path

import pytest
import torch

from fuzzc.api import load_system
from fuzzc.compiler.compile import compile_system
from fuzzc.errors import FuzzcError
from fuzzc.language.parser import parse
from fuzzc.learning.fit import FitConfig, FitInterrupted, _scheduled_lr, fit, make_dataset
from fuzzc.learning.lstsq import ConsequentSolver, ridge_solve

ROOT = Path(__file__).resolve().parents[3]

RAMP = """
system ramp "y = x^2 from three sets"
input x [0, 1] learn
    term low    triangle(0, 0, 0.5)
    term medium triangle(0, 0.5, 1)
    term high   triangle(0.5, 1, 1)
end
output y [0, 1] learn
    term small  constant(0.5)
    term middle constant(0.5) fixed
    term large  constant(0.5) learn within [0, 0.6]
    defuzzifier weighted_average takagi_sugeno
    default 0
end
rules shape
    if x is low then y is small
    if x is medium then y is middle
    if x is high then y is large
end
"""

MAMDANI = """
system m "a Mamdani output"
input x [0, 1] learn
    term low  triangle(0, 0, 1)
    term high triangle(0, 1, 1)
end
output y [0, 1] learn
    term small triangle(0, 0, 1)
    term big   triangle(0, 1, 1)
    defuzzifier centroid
    default 0
end
rules r
    if x is low then y is small
    if x is high then y is big
end
"""


def _rows(n: int = 40) -> list[list[float]]:
    return [[i / (n - 1), (i / (n - 1)) ** 2] for i in range(n)]


def _ramp_fit(text: str = RAMP, **settings):  # type: ignore[no-untyped-def]
    system = parse(text)
    data = make_dataset(system, ["x", "y"], _rows(), ["y"])
    config = FitConfig(**{"epochs": 30, "lr": 0.05, "patience": 1000, **settings})
    return fit(system, data, config, run_dir=settings.pop("run_dir", None))


def test_the_design_matrix_reproduces_the_module() -> None:
    system = load_system(ROOT / "examples" / "sinc" / "sinc.fz")
    module = compile_system(system, mode="smooth", dtype=torch.float64, layout="named")
    solver = ConsequentSolver.build(module, system, ("z",), 1e-8)
    with torch.no_grad():
        for parameter in solver.parameters():
            parameter.copy_(torch.randn((), generator=torch.Generator().manual_seed(7)))
    x = torch.rand(300, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    assert solver.check(module, x * 24 - 12) < 1e-12  # some rows outside the universe too
    assert len(solver.parameters()) == 16 * 3  # every consequent coefficient, none of the bells


def test_the_one_product_design_and_the_packed_write_match_the_rule_by_rule_ones() -> None:
    system = load_system(ROOT / "examples" / "sinc" / "sinc.fz")
    module = compile_system(system, mode="smooth", dtype=torch.float64)  # packed
    solver = ConsequentSolver.build(module, system, ("z",), 1e-8)
    plan = solver.plans[0]
    assert plan.one_block_per_rule == "linear" and plan.packed_rows is not None
    x = torch.rand(50, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(4)) * 20
    fast = solver.design(module, x - 10)[0][1]
    plan.one_block_per_rule, packed = None, plan.packed_rows
    slow = solver.design(module, x - 10)[0][1]
    assert fast.shape == slow.shape == (50, 48) and torch.equal(fast, slow)
    theta = torch.randn(48, dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    solver._write(plan, theta)  # term by term
    by_term = packed.detach().clone()
    plan.packed_rows = packed
    solver._write(plan, -theta)  # one copy
    assert torch.equal(packed.detach(), -by_term) and torch.equal(by_term.view(-1), theta)


def test_least_squares_recovers_consequents_exactly() -> None:
    """Data made by the rules themselves: one solve finds the consequents that made it."""
    system = load_system(ROOT / "examples" / "sinc" / "sinc.fz")
    truth = compile_system(system, mode="smooth", dtype=torch.float64, layout="named")
    generator = torch.Generator().manual_seed(1)
    solver = ConsequentSolver.build(truth, system, ("z",), 0.0)
    wanted = [torch.randn((), generator=generator, dtype=torch.float64) for _ in range(48)]
    with torch.no_grad():
        for parameter, value in zip(solver.parameters(), wanted, strict=True):
            parameter.copy_(value)
    x = torch.rand(400, 2, dtype=torch.float64, generator=generator) * 20 - 10
    with torch.no_grad():
        y = truth(x)
    student = compile_system(system, mode="smooth", dtype=torch.float64)
    ConsequentSolver.build(student, system, ("z",), 0.0).solve(student, x, y, [0])
    with torch.no_grad():
        assert float((student(x) - y).abs().max()) < 1e-9


def test_ridge_solve_matches_lstsq_and_shrinks() -> None:
    generator = torch.Generator().manual_seed(0)
    a = torch.randn(50, 6, generator=generator, dtype=torch.float64)
    b = torch.randn(50, generator=generator, dtype=torch.float64)
    expected = torch.linalg.lstsq(a, b[:, None]).solution[:, 0]
    assert torch.allclose(ridge_solve(a, b, 0.0), expected, atol=1e-12)
    assert ridge_solve(a, b, 10.0).norm() < 0.5 * expected.norm()


def test_hybrid_solves_only_learnable_consequents_inside_their_bounds() -> None:
    result = _ramp_fit(epochs=1)
    assert result.method == "hybrid"
    output = result.learned.output("y")
    assert output.term("middle").params == (0.5,)  # fixed: not solved for
    assert output.term("small").params != (0.5,)
    large = output.term("large").params[0]
    assert 0.59 < large < 0.6  # the data wants about 1 there; its bounds say at most 0.6


def test_one_hybrid_epoch_beats_sixty_adam_epochs() -> None:
    free = RAMP.replace(" fixed", "").replace(" learn within [0, 0.6]", "")
    hybrid = _ramp_fit(free, epochs=1)
    adam = _ramp_fit(free, epochs=60, method="adam")
    assert hybrid.train_rmse < adam.train_rmse
    more = _ramp_fit(free, epochs=60)
    assert more.train_rmse < hybrid.train_rmse  # the premise steps still help


def test_method_choice() -> None:
    assert _ramp_fit(text=MAMDANI, epochs=2).method == "adam"  # auto on Mamdani
    with pytest.raises(FuzzcError, match="--method hybrid"):
        _ramp_fit(text=MAMDANI, epochs=1, method="hybrid")
    with pytest.raises(FuzzcError, match="--method"):
        FitConfig(method="sgd")


def test_lbfgs_lowers_the_error_and_resumes_bit_identical(tmp_path: Path) -> None:
    system = parse(RAMP)
    data = make_dataset(system, ["x", "y"], _rows(), ["y"])
    config = FitConfig(epochs=6, method="lbfgs", patience=1000, checkpoint_every=2)
    start = _ramp_fit(epochs=1, method="adam")
    unbroken = fit(system, data, config, run_dir=tmp_path / "a")
    assert unbroken.method == "lbfgs" and unbroken.train_rmse < 0.5 * start.train_rmse

    def stop_at_3(epoch: int, total: int, stats: dict[str, float]) -> None:
        if epoch == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(FitInterrupted):
        fit(system, data, config, run_dir=tmp_path / "b", on_epoch=stop_at_3)
    resumed = fit(system, data, config, run_dir=tmp_path / "b", resume=True)
    assert resumed.learned == unbroken.learned and resumed.history == unbroken.history


def test_the_schedule_runs_from_lr_to_lr_final() -> None:
    config = FitConfig(epochs=101, lr=0.1, lr_final=0.01)
    assert _scheduled_lr(config, 0) == pytest.approx(0.1)
    assert _scheduled_lr(config, 50) == pytest.approx(0.1 * (0.01 + 0.99 * 0.5))
    assert _scheduled_lr(config, 100) == pytest.approx(0.001)
    assert math.isclose(_scheduled_lr(FitConfig(lr=0.2, lr_final=1.0), 700), 0.2)

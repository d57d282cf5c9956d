"""The stacked plan's shortcuts keep fuzzylite's values: linear consequents factored into one
matrix product where the error bound allows it (and not where it does not), multiply-adds for
triangles and trapezoids with power-of-two spans, gaussians with power-of-two divisors."""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from fuzzc import ir
from fuzzc.compiler import stacked
from fuzzc.compiler.compile import compile_system
from fuzzc.compiler.membership import membership
from fuzzc.interop import fll

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))
from bench_eval import grid_tsk  # noqa: E402

fl = pytest.importorskip("fuzzylite")


def fuzzylite(system: ir.FuzzySystem, x: np.ndarray) -> np.ndarray:
    engine = fl.FllImporter().from_string(fll.write(system))
    engine.input_values = x
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        engine.process()
    return np.asarray(engine.output_values, dtype=float).reshape(len(x), -1)


def calls(monkeypatch: pytest.MonkeyPatch) -> list[bool]:
    """Records what `_fits` answers during the calls that follow."""
    answers: list[bool] = []
    original = stacked._fits

    def spy(prepared, largest):  # type: ignore[no-untyped-def]
        answers.append(original(prepared, largest))
        return answers[-1]

    monkeypatch.setattr(stacked, "_fits", spy)
    return answers


@pytest.mark.parametrize(
    ("n_inputs", "n_sets", "fits"),
    [(2, 2, 2), (3, 3, 2), (2, 5, 2), (4, 3, 1)],  # 81 rules: the values' product, not factored
)
def test_linear_consequent_products_match_fuzzylite(
    monkeypatch: pytest.MonkeyPatch, n_inputs: int, n_sets: int, fits: int
) -> None:
    system = grid_tsk(n_inputs, n_sets)
    x = np.random.default_rng(n_sets).random((3000, n_inputs))
    module = compile_system(system, "exact", torch.float64)
    answers = calls(monkeypatch)
    with torch.no_grad():
        ours = module(torch.tensor(x)).numpy()
    assert answers == [fits]
    expected = fuzzylite(system, x)
    assert np.abs(ours - expected).max() <= 1e-14
    traced, _ = module(torch.tensor(x), trace=True)  # the term-by-term engine
    assert np.abs(ours - traced.detach().numpy()).max() <= 1e-14


def test_large_coefficients_keep_fuzzylites_order(monkeypatch: pytest.MonkeyPatch) -> None:
    # 1e6-sized coefficients that cancel: factored, the bound is ~1e-7, far above 1e-14
    system = grid_tsk(2, 3)
    out = system.outputs[0]
    terms = tuple(
        ir.Term(t.name, "linear", (1e6 * (k + 1), -1e6 * (k + 1), 0.5))
        for k, t in enumerate(out.terms)
    )
    system = replace(system, outputs=(replace(out, terms=terms),))
    x = np.random.default_rng(1).random((500, 2))
    x[:, 1] = x[:, 0]  # c . x cancels to the constant: fuzzylite's order matters here
    module = compile_system(system, "exact", torch.float64)
    answers = calls(monkeypatch)
    with torch.no_grad():
        ours = module(torch.tensor(x)).numpy()
    assert answers == [0]
    traced, _ = module(torch.tensor(x), trace=True)
    np.testing.assert_array_equal(ours, traced.detach().numpy())
    np.testing.assert_allclose(ours, fuzzylite(system, x), rtol=0, atol=1e-9)


def test_non_finite_inputs_take_the_careful_path() -> None:
    system = grid_tsk(2, 2)
    module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    x = np.random.default_rng(2).random((50, 2))
    x[:3, 0] = [math.nan, math.inf, -math.inf]
    with torch.no_grad():
        ours = module(torch.tensor(x)).numpy()
    traced, _ = module(torch.tensor(x), trace=True)
    np.testing.assert_allclose(ours, traced.detach().numpy(), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(ours, fuzzylite(system, x), rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize(
    ("kind", "params"),
    [
        ("triangle", [0.25, 1.25, 1.75]),  # spans 1 and 0.5
        ("triangle", [0.5, 0.5, 1.0]),  # a vertical left side
        ("triangle", [-1.0, 1.0, 1.0]),  # a vertical right side
        ("trapezoid", [0.0, 1.0, 3.0, 7.0]),  # linear_tip's terms: spans 1 and 4
        ("trapezoid", [3.0, 7.0, 10.0, 11.0]),
        ("trapezoid", [-0.375, -0.25, 0.5, 0.5]),
        ("gaussian", [0.3, 0.25]),  # 2 sigma^2 = 1/8
        ("gaussian", [-1.0, 2.0]),  # 2 sigma^2 = 8
    ],
)
def test_power_of_two_forms_are_fuzzylites_bit_for_bit(kind: str, params: list[float]) -> None:
    form = stacked._fusable(kind, params)
    assert form is not None
    form, columns = stacked._fused_parameters(kind, [(p,) for p in params], form)
    assert form.endswith("_reciprocal")
    generator = np.random.default_rng(7)
    x = torch.tensor(
        [*generator.uniform(-3, 12, 4000), *params, math.nan, math.inf, -math.inf, 0.0, -0.0],
        dtype=torch.float64,
    )[None]
    fused = stacked._fused(
        kind, form, x, [torch.tensor(c, dtype=torch.float64)[:, None] for c in columns], None
    )
    tensors = [torch.tensor(p, dtype=torch.float64) for p in params]
    expected = membership(kind, x, tensors, torch.tensor(1.0, dtype=torch.float64))
    assert torch.equal(torch.isnan(fused), torch.isnan(expected))
    same = (fused == expected) | torch.isnan(expected)
    assert bool(same.all()), (x[~same], fused[~same], expected[~same])

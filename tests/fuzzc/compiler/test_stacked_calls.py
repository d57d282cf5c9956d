"""A stacked call's own copies: the inputs a caller passes are never written, whatever the
layout the transposition takes, and a call with gradients enabled but nothing to
differentiate builds no graph (the stacked path runs without torch.no_grad())."""

from __future__ import annotations

import math
import warnings

import torch

from fuzzc import ir
from fuzzc.compiler.compile import compile_system
from fuzzc.compiler.stacked import _squared_difference


def _one_input(lock: bool) -> ir.FuzzySystem:
    x = ir.InputVariable(
        "x",
        0.0,
        1.0,
        (ir.Term("low", "gaussian", (0.0, 0.5)), ir.Term("high", "gaussian", (1.0, 0.5))),
        lock_range=lock,
    )
    y = ir.OutputVariable(
        "y",
        0.0,
        10.0,
        (ir.Term("a", "constant", (2.0,)), ir.Term("b", "constant", (8.0,))),
        aggregation=None,
        defuzzifier=ir.Defuzzifier("weighted_average", ts_type="takagi_sugeno"),
    )
    block = ir.RuleBlock(
        "rules",
        (
            ir.Rule(ir.Proposition("x", "low"), (ir.Proposition("y", "a"),)),
            ir.Rule(ir.Proposition("x", "high"), (ir.Proposition("y", "b"),)),
        ),
        conjunction="algebraic_product",
        implication="algebraic_product",
    )
    return ir.FuzzySystem("one", (x,), (y,), (block,))


def test_locked_inputs_are_clamped_on_a_copy_never_in_the_callers_tensor() -> None:
    module = compile_system(_one_input(lock=True), "exact", torch.float64)
    assert module.stacked is not None
    # (N, 1): its transpose is already contiguous, so the columns share the caller's memory
    x = torch.tensor([[-3.0], [0.25], [4.0]], dtype=torch.float64)
    before = x.clone()
    with torch.no_grad():
        y = module(x)
    assert torch.equal(x, before)
    at_bounds = module(torch.tensor([[0.0], [0.25], [1.0]], dtype=torch.float64))
    torch.testing.assert_close(y, at_bounds, rtol=0, atol=0)
    # gaussian degrees exp(-(x - c)^2 / (2 * 0.25)): at x = 0, 1 and exp(-2)
    expected = (2.0 + 8.0 * math.exp(-2.0)) / (1.0 + math.exp(-2.0))
    assert float(y[0, 0]) == expected


def test_a_call_with_gradients_enabled_but_nothing_to_learn_builds_no_graph() -> None:
    module = compile_system(_one_input(lock=False), "exact", torch.float64)
    for p in module.parameters():
        p.requires_grad_(False)
    assert torch.is_grad_enabled()
    y = module(torch.rand(64, 1, dtype=torch.float64))
    assert y.grad_fn is None and not y.requires_grad


def test_squared_difference_is_the_subtraction_then_the_square_bit_for_bit() -> None:
    x = torch.tensor([0.3, -0.0, 1e300, math.nan, math.inf, -math.inf, 7.1], dtype=torch.float64)
    x = x.reshape(1, 1, -1)
    mean = torch.tensor([0.1, -2.5, math.inf], dtype=torch.float64).reshape(1, 3, 1)
    d = x - mean
    expected = d * d
    got = _squared_difference(x, mean)
    assert got.shape == expected.shape
    assert torch.equal(got.isnan(), expected.isnan())
    assert torch.equal(got.nan_to_num(nan=-1.0), expected.nan_to_num(nan=-1.0))


def test_inputs_inside_their_locked_ranges_skip_the_clamp_and_agree_with_clamped_ones() -> None:
    module = compile_system(_one_input(lock=True), "exact", torch.float64)
    inside = torch.tensor([[0.0], [0.3], [1.0], [-0.0], [0.75]] * 1000, dtype=torch.float64)
    outside = torch.tensor([[-5.0], [0.3], [1.5], [-0.0], [0.75]] * 1000, dtype=torch.float64)
    with torch.no_grad():
        y_inside, y_outside = module(inside), module(outside)
    slow, _ = module(inside, trace=True)
    torch.testing.assert_close(y_inside, slow.detach(), rtol=1e-13, atol=1e-13)
    assert torch.equal(y_inside, y_outside)  # -5 and 1.5 clamped to the range's ends
    with_nan = torch.tensor([[0.5], [math.nan]] * 2000, dtype=torch.float64)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the NaN row's default, with its warning
        y = module(with_nan)
    assert math.isfinite(float(y[0, 0])) and math.isnan(float(y[1, 0]))  # default: NaN

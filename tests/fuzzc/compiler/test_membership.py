"""Membership functions against pyfuzzylite 8.0.6's own Term.membership, to the last bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fuzzc.compiler import membership as mf
from fuzzc.terms import TERM_KINDS

fl = pytest.importorskip("fuzzylite")

# Edge cases first: knots, just beside them, infinities, NaN; then a regular sweep.
X = np.concatenate(
    [
        [0.0, 0.25, 0.5, 0.75, 1.0, -1.0, 2.0, 1e-12, 1 - 1e-12, math.inf, -math.inf, math.nan],
        np.linspace(-0.5, 1.5, 401),
    ]
)

CASES = {
    "triangle": [(0.0, 0.5, 1.0), (0.0, 0.0, 1.0), (0.0, 1.0, 1.0), (-math.inf, 0.0, 1.0)],
    "trapezoid": [(0.0, 0.25, 0.75, 1.0), (0.0, 0.0, 0.5, 1.0), (0.0, 0.5, 1.0, math.inf)],
    "rectangle": [(0.25, 0.75), (0.75, 0.25)],
    "gaussian": [(0.5, 0.2), (0.0, 0.05)],
    "gaussian_product": [(0.3, 0.1, 0.7, 0.2), (0.7, 0.1, 0.3, 0.2)],
    "bell": [(0.5, 0.25, 3.0), (0.5, -0.25, 1.5)],
    "sigmoid": [(0.5, 10.0), (0.5, -30.0)],
    "sigmoid_difference": [(0.25, 20.0, 20.0, 0.75)],
    "sigmoid_product": [(0.25, 20.0, -20.0, 0.75)],
    "s_shape": [(0.0, 1.0), (0.25, 0.75)],
    "z_shape": [(0.0, 1.0), (0.25, 0.75)],
    "pi_shape": [(0.0, 0.25, 0.75, 1.0)],
    "ramp": [(0.0, 1.0), (1.0, 0.0), (0.5, 0.5)],
    "cosine": [(0.5, 1.0), (0.0, 0.5)],
    "concave": [(0.5, 1.0), (0.5, 0.0)],
    "spike": [(0.5, 1.0)],
    "binary": [(0.5, math.inf), (0.5, -math.inf)],
    "arc": [(0.0, 1.0), (1.0, 0.0)],
    "semi_ellipse": [(0.0, 1.0), (1.0, 0.25)],
    "discrete": [
        (0.0, 0.0, 0.25, 1.0, 0.5, 0.5, 1.0, 0.0),
        (0.0, 1.0, 0.5, 0.0, 0.5, 1.0, 1.0, 0.2),
    ],
}


def _fuzzylite_term(kind: str, params: tuple[float, ...], height: float):  # type: ignore[no-untyped-def]
    cls = getattr(fl, TERM_KINDS[kind].fll)
    term = cls("t")
    term.configure(" ".join(repr(p) for p in (*params, height)))
    return term


def _ours(kind: str, params: tuple[float, ...], height: float, x: np.ndarray) -> np.ndarray:
    tensors = [torch.tensor(p, dtype=torch.float64) for p in params]
    h = torch.tensor(height, dtype=torch.float64)
    return mf.membership(kind, torch.tensor(x), tensors, h).numpy()


@pytest.mark.parametrize(("kind", "params"), [(k, p) for k, cases in CASES.items() for p in cases])
@pytest.mark.parametrize("height", [1.0, 0.6])
def test_membership_matches_fuzzylite(kind: str, params: tuple[float, ...], height: float) -> None:
    expected = np.asarray(_fuzzylite_term(kind, params, height).membership(X), dtype=float)
    ours = _ours(kind, params, height, X)
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(expected))
    np.testing.assert_allclose(ours, expected, rtol=1e-15, atol=1e-15, equal_nan=True)


def test_every_shaped_kind_is_covered() -> None:
    shaped = set(TERM_KINDS) - {"constant", "linear", "function"}
    assert shaped == set(CASES)


@pytest.mark.parametrize(
    ("kind", "params"),
    [
        ("ramp", (0.2, 0.9)),
        ("ramp", (0.9, 0.2)),
        ("sigmoid", (0.5, 12.0)),
        ("s_shape", (0.1, 0.9)),
        ("z_shape", (0.1, 0.9)),
        ("concave", (0.5, 1.0)),
        ("concave", (0.5, 0.0)),
        ("arc", (0.0, 1.0)),
        ("arc", (1.0, 0.0)),
    ],
)
def test_tsukamoto_inverse_matches_fuzzylite(kind: str, params: tuple[float, ...]) -> None:
    y = np.linspace(0.01, 0.79, 40)
    expected = np.asarray(_fuzzylite_term(kind, params, 0.8).tsukamoto(y), dtype=float)
    tensors = [torch.tensor(p, dtype=torch.float64) for p in params]
    ours = mf.tsukamoto(kind, torch.tensor(y), tensors, torch.tensor(0.8, dtype=torch.float64))
    np.testing.assert_allclose(ours.numpy(), expected, rtol=1e-14, atol=1e-14)


def test_vector_parameters_evaluate_many_terms_at_once() -> None:
    x = torch.linspace(-1, 2, 50, dtype=torch.float64)[:, None]
    a = torch.tensor([0.0, 0.2], dtype=torch.float64)
    b = torch.tensor([0.5, 0.6], dtype=torch.float64)
    c = torch.tensor([1.0, 0.9], dtype=torch.float64)
    both = mf.triangle(x, a, b, c, torch.tensor(1.0, dtype=torch.float64))
    for j in range(2):
        one = mf.triangle(x[:, 0], a[j], b[j], c[j], torch.tensor(1.0, dtype=torch.float64))
        assert torch.equal(both[:, j], one)


def test_linear_and_function_read_the_context() -> None:
    inputs = torch.tensor([[1.0, 2.0], [3.0, 4.0]], dtype=torch.float64)
    context = mf.Context(inputs, {"a": inputs[:, 0], "b": inputs[:, 1]})
    coefficients = [torch.tensor(v, dtype=torch.float64) for v in (2.0, -1.0, 0.5)]
    linear = mf.membership("linear", inputs[:, 0], coefficients, torch.tensor(1.0), context=context)
    assert linear.tolist() == [0.5, 2.5]
    from fuzzc.language.formula import parse_formula

    formula = parse_formula("a * x + b")
    x = torch.tensor([10.0, 20.0], dtype=torch.float64)
    y = mf.membership("function", x, [], torch.tensor(1.0), formula, context)
    assert y.tolist() == [12.0, 64.0]


def test_constant_ignores_height_and_x() -> None:
    x = torch.tensor([0.0, 5.0, math.nan], dtype=torch.float64)
    y = mf.membership("constant", x, [torch.tensor(0.3, dtype=torch.float64)], torch.tensor(0.5))
    assert y.tolist() == [0.3, 0.3, 0.3]


def test_gradients_flow_to_parameters() -> None:
    mean = torch.tensor(0.5, requires_grad=True)
    sigma = torch.tensor(0.2, requires_grad=True)
    y = mf.gaussian(torch.tensor([0.1, 0.7]), mean, sigma, torch.tensor(1.0))
    y.sum().backward()
    # y = exp(-(x - m)^2 / (2 s^2)): dy/dm = y (x - m) / s^2, dy/ds = y (x - m)^2 / s^3.
    x = torch.tensor([0.1, 0.7])
    expected_y = torch.exp(-((x - 0.5) ** 2) / (2 * 0.2**2))
    assert mean.grad.item() == pytest.approx(float((expected_y * (x - 0.5) / 0.04).sum()))
    assert sigma.grad.item() == pytest.approx(float((expected_y * (x - 0.5) ** 2 / 0.008).sum()))
    assert mean.grad.item() == pytest.approx(1.67930, rel=1e-4)  # 0.7 is nearer: it wins

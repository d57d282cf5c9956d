"""The formula language of Function terms: fuzzylite's precedence, our errors, no eval."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fuzzc.compiler.expression import evaluate
from fuzzc.errors import FuzzcError
from fuzzc.ir import Span
from fuzzc.language.formula import ELEMENTS, parse_formula, to_text, variables

FORMULAS = [
    "2 + 3 * 4",
    "2 ^ 3 ^ 2",
    "2 ** 3 * 2",
    "10 - 4 - 3",
    "100 / 10 / 5",
    "7 % 3 + 1",
    "(2 + 3) * 4",
    "sin(x) / x",
    "fabs(a - b)",
    "pow(a, 2) + atan2(b, a)",
    "max(a, b) - min(a, b)",
    "gt(x, 0.5) * x + le(x, 0.5) * (1 - x)",
    "eq(a, a) + neq(a, b) + ge(a, b) + lt(a, b)",
    "a and b or 0",
    "0 or a and b",
    "! a",
    "~ a + 1",
    ".- a ^ 2",
    "exp(log(a)) + sqrt(b) + log10(a) + log1p(b)",
    "cos(pi) + tan(a) + cosh(b) + sinh(a) + tanh(b)",
    "floor(a * 3.7) + ceil(b * 2.2) + round(2.5) + round(3.5)",
    "fmod(a * 7, 3) + asin(0.5) + acos(0.5) + atan(1)",
    "acosh(1 + a) + asinh(b) + atanh(0.5)",
    "lt(x, 0.333) * (x - 0) / (0.333 - 0) + gt(x, 0.333) * (0.666 - x) / (0.666 - 0.333)",
]


@pytest.mark.parametrize("formula", FORMULAS)
def test_formula_evaluates_like_fuzzylite(formula: str) -> None:
    fl = pytest.importorskip("fuzzylite")
    a = np.array([0.3, 1.7, 2.0, 0.9])
    b = np.array([0.2, 0.4, 2.0, 0.0])
    x = np.array([0.1, 0.5, 0.7, 2.0])
    function = fl.Function("f", formula, load=True)
    # Point by point: fuzzylite's min/max are Python's builtins, which refuse arrays.
    expected = [float(function.evaluate({"a": a[i], "b": b[i], "x": x[i]})) for i in range(len(a))]
    values = {k: torch.tensor(v) for k, v in {"a": a, "b": b, "x": x}.items()}
    ours = evaluate(parse_formula(formula), values, values["a"])
    np.testing.assert_allclose(np.broadcast_to(ours.numpy(), (4,)), expected, rtol=1e-15)


def test_precedence_and_associativity() -> None:
    assert to_text(parse_formula("2 ^ 3 ^ 2")) == "(2.0 ^ (3.0 ^ 2.0))"
    assert to_text(parse_formula("10 - 4 - 3")) == "((10.0 - 4.0) - 3.0)"
    assert to_text(parse_formula("a or b and c")) == "(a or (b and c))"
    assert to_text(parse_formula("-x ^ 2")) == "(.-(x ^ 2.0))"  # unary minus: fuzzylite's .-


def test_all_47_elements_are_known() -> None:
    assert len(ELEMENTS) == 47


def test_extensions_beyond_fuzzylite() -> None:
    x = torch.tensor([2.0], dtype=torch.float64)
    assert evaluate(parse_formula("1e-3 * x"), {"x": x}, x).item() == pytest.approx(0.002)
    assert evaluate(parse_formula("2 * -x"), {"x": x}, x).item() == -4.0
    assert evaluate(parse_formula("pi"), {}, x).item() == pytest.approx(math.pi)


def test_variables_in_order_without_the_argument() -> None:
    # `x` is the term's own argument, not a system variable (the checker relies on this)
    assert list(variables(parse_formula("a * x + fabs(b - a)"))) == ["a", "b", "a"]


@pytest.mark.parametrize(
    ("formula", "column", "message"),
    [
        ("", 1, "empty formula"),
        ("1 +", 3, "needs 2 operands"),
        ("foo(x)", 1, "unknown function 'foo'"),
        ("(1 + x", 1, "unbalanced '('"),
        ("1 + x)", 6, "unbalanced ')'"),
        ("1 x", 3, "operator is missing"),
        ("x $ 2", 3, "unexpected character '$'"),
        ("__import__('os')", 12, "unexpected character"),
        ("__import__(os)", 1, "unknown function '__import__'"),
    ],
)
def test_errors_are_located(formula: str, column: int, message: str) -> None:
    with pytest.raises(FuzzcError) as info:
        parse_formula(formula, Span("f.fll", 7, 20))
    assert message in info.value.message
    assert info.value.span is not None
    assert (info.value.span.line, info.value.span.column) == (7, 19 + column)


def test_unknown_variable_at_evaluation() -> None:
    with pytest.raises(FuzzcError, match="unknown variable 'y'"):
        evaluate(parse_formula("x + y"), {"x": torch.tensor(1.0)}, torch.tensor(1.0))


def test_gradient_through_a_formula() -> None:
    x = torch.tensor([0.5, 1.5], requires_grad=True)
    evaluate(parse_formula("x ^ 2 + sin(x)"), {"x": x}, x).sum().backward()
    assert torch.allclose(x.grad, 2 * x.detach() + torch.cos(x.detach()))

"""Formulas that read a variable named like one of fuzzylite's formula functions (`ge`)."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from fuzzc.compiler.compile import compile_system
from fuzzc.errors import FuzzcError
from fuzzc.interop import fcl, fll
from fuzzc.language.check import check
from fuzzc.language.formula import (
    ELEMENTS,
    Call,
    Constant,
    Variable,
    parse_formula,
    shadowed_names,
)
from fuzzc.language.parser import parse

FUNCTIONS = sorted(name for name, e in ELEMENTS.items() if e.is_function and e.arity > 0)

SYSTEM = """\
system s
input ge [0, 10]
    term low  triangle(0, 0, 10)
end
output y [0, 10]
    term line  function("0.5 * ge + 1")
    defuzzifier weighted_average takagi_sugeno
    default 0
end
rules
    if ge is low then y is line
end
"""


def test_a_function_name_without_its_parenthesis_is_a_variable() -> None:
    # The hypothesis counterexample: an input named `ge` in a generated formula used to fail
    # with "function 'ge' needs 2 operands". fuzzylite (pyfuzzylite 8's Function.infix_to_postfix)
    # takes every function name for the function and fails there too; fuzzc reads the variable.
    assert parse_formula("0.5 * ge + 1") == Call(
        "+", (Call("*", (Constant(0.5), Variable("ge"))), Constant(1.0))
    )
    assert parse_formula("ge(a, b)") == Call("ge", (Variable("a"), Variable("b")))
    assert parse_formula("max(ge, 1)") == Call("max", (Variable("ge"), Constant(1.0)))
    assert parse_formula("pi") == Call("pi", ())  # the constant, as in fuzzylite
    assert shadowed_names(parse_formula("sin(x) + ge * max(le, 1)")) == ["ge", "le"]


@given(st.sampled_from(FUNCTIONS))
def test_any_function_name_reads_as_the_variable_it_names(name: str) -> None:
    node = parse_formula(f"0.5 * {name} + 1")
    assert node == Call("+", (Call("*", (Constant(0.5), Variable(name))), Constant(1.0)))


def test_a_system_with_an_input_named_ge_checks_and_evaluates() -> None:
    system = parse(SYSTEM)
    assert [d for d in check(system) if d.severity == "error"] == []
    module = compile_system(system, "exact", torch.float64)
    with torch.no_grad():
        y = module(torch.tensor([[4.0]], dtype=torch.float64))
    assert y.item() == pytest.approx(0.5 * 4.0 + 1)


def test_writers_for_fuzzylite_refuse_a_formula_it_would_misread() -> None:
    system = parse(SYSTEM)
    with pytest.raises(FuzzcError, match="reads the variable 'ge'") as caught:
        fll.write(system)
    assert caught.value.span is not None and caught.value.span.line == 6
    with pytest.raises(FuzzcError, match="reads the variable 'ge'"):
        fcl.write(system)


def test_a_variable_named_pi_is_not_what_the_formula_reads() -> None:
    text = SYSTEM.replace("input ge", "input pi").replace("ge is low", "pi is low")
    text = text.replace("0.5 * ge + 1", "0.5 * pi + 1")
    (warning,) = [d for d in check(parse(text)) if "pi" in d.message]
    assert warning.severity == "warning"
    assert "the constant 3.14159" in warning.message

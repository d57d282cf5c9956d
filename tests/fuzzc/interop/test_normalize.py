"""What FIS/FCL round trips canonicalise (fuzzc.interop.normalize) and the helpers they share."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.interop.common import flat_connective, fmt_number, parse_number, unique_names
from fuzzc.interop.normalize import canonical

A, B, C = (ir.Proposition(v, "lo") for v in ("a", "b", "c"))


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_numbers_read_back_exactly(value: float) -> None:
    again = parse_number(fmt_number(value))
    assert again == value or (math.isnan(again) and math.isnan(value))


def test_integers_print_without_a_fraction() -> None:
    assert [fmt_number(v) for v in (3.0, -0.0, 0.1, 1e-7)] == ["3", "0", "0.1", "1e-07"]


def test_repeated_names_keep_the_last() -> None:
    assert unique_names(["out", "out", "x", "out"]) == ["out_1", "out_2", "x", "out"]
    assert unique_names(["a", "a", "a_1"]) == ["a_2", "a", "a_1"]  # no clash with a real name


def test_flat_connective() -> None:
    assert flat_connective(ir.And(A, ir.And(B, C))) == ("and", [A, B, C])
    assert flat_connective(ir.Or(ir.Or(A, B), C)) == ("or", [A, B, C])
    assert flat_connective(ir.And(A, ir.Or(B, C)))[0] == "mixed"
    assert flat_connective(A) == (None, [A])


def variable(name: str) -> ir.InputVariable:
    return ir.InputVariable(name, 0, 1, (ir.Term("lo", "triangle", (0, 0, 1)),))


def system(antecedent: ir.Expression, **block: object) -> ir.FuzzySystem:
    out = ir.OutputVariable(
        "y", 0, 1, (ir.Term("lo", "triangle", (0, 0, 1)),), defuzzifier=ir.Defuzzifier("centroid")
    )
    rule = ir.Rule(antecedent, (ir.Proposition("y", "lo"),), name="r1")
    return ir.FuzzySystem(
        "s",
        tuple(variable(n) for n in "abc"),
        (out,),
        (ir.RuleBlock("main", (rule,), **block),),  # type: ignore[arg-type]
        description="metadata",
    )


def test_fis_form_orders_propositions_by_input_and_drops_names() -> None:
    shuffled = system(ir.And(C, ir.And(ir.Not(A), B)))
    fis_form = canonical(shuffled, "fis")
    (rule,) = fis_form.rule_blocks[0].rules
    assert rule.antecedent == ir.And(ir.And(ir.Proposition("a", "lo", ("not",)), B), C)
    assert rule.name is None and fis_form.rule_blocks[0].name == ""
    assert fis_form.description == ""
    # FCL keeps the rule's shape and names
    fcl_form = canonical(shuffled, "fcl")
    assert fcl_form.rule_blocks[0].rules[0] == shuffled.rule_blocks[0].rules[0]
    assert fcl_form.rule_blocks[0].name == "main"


def test_automatic_weighted_type_is_resolved_from_the_terms() -> None:
    ts = ir.OutputVariable(
        "z",
        0,
        1,
        (ir.Term("k", "constant", (0.5,)),),
        aggregation=None,
        defuzzifier=ir.Defuzzifier("weighted_average", ts_type="automatic"),
    )
    s = ir.FuzzySystem("s", (variable("a"),), (ts,))
    assert canonical(s, "fcl").outputs[0].defuzzifier.ts_type == "takagi_sugeno"

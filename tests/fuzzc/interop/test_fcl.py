"""IEC 61131-7 FCL reader and writer: standard, jFuzzyLogic and fuzzylite forms, located errors."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.errors import FuzzcError
from fuzzc.interop import fcl

STANDARD = """\
(* the classic tipper, IEC 61131-7 style *)
FUNCTION_BLOCK tipper
VAR_INPUT
    service : REAL;
    food : REAL;   // a comment
END_VAR
VAR_OUTPUT tip : REAL; END_VAR

FUZZIFY service
    TERM poor := (0, 1) (4, 0);
    TERM good := trian 1 4 6;
    TERM excellent := (6, 0) (9, 1);
    RANGE := (0 .. 10);
END_FUZZIFY

FUZZIFY food
    TERM rancid := trape 0 0 1 3;
    TERM delicious := gauss 9 1.5;
    RANGE := (0 .. 10);
END_FUZZIFY

DEFUZZIFY tip
    TERM cheap := (0,0) (5,1) (10,0);
    TERM average := (10,0) (15,1) (20,0);
    TERM generous := (20,0) (25,1) (30,0);
    METHOD : COG;
    DEFAULT := 0;
    RANGE := (0 .. 30);
END_DEFUZZIFY

RULEBLOCK No1
    AND : MIN;
    ACT : MIN;
    ACCU : MAX;
    /* rules */
    RULE 1 : IF service IS poor OR food IS rancid THEN tip IS cheap WITH 0.8;
    RULE 2 : IF service IS good THEN tip IS average;
    RULE generous_tip : IF service IS excellent AND food IS NOT rancid THEN tip IS generous;
END_RULEBLOCK
END_FUNCTION_BLOCK
"""


def test_reads_the_standard_form() -> None:
    system = fcl.read(STANDARD, "tipper.fcl")
    assert system.name == "tipper"
    service = system.input("service")
    assert (service.minimum, service.maximum) == (0, 10)
    assert service.term("poor") == ir.Term("poor", "discrete", (0, 1, 4, 0))
    assert service.term("good") == ir.Term("good", "triangle", (1, 4, 6))
    food = system.input("food")
    assert food.term("delicious") == ir.Term("delicious", "gaussian", (9, 1.5))
    tip = system.output("tip")
    # exactly triangle-shaped point lists are triangles
    assert tip.term("cheap") == ir.Term("cheap", "triangle", (0, 5, 10))
    assert tip.aggregation == "maximum"  # ACCU in the RULEBLOCK, the standard's place
    assert tip.defuzzifier == ir.Defuzzifier("centroid")
    assert tip.default == 0
    (block,) = system.rule_blocks
    # `AND : MIN;` alone: OR is its De Morgan dual, as jFuzzyLogic sets it
    assert (block.name, block.conjunction, block.disjunction, block.implication) == (
        "No1",
        "minimum",
        "maximum",
        "minimum",
    )
    first, _, third = block.rules
    assert first.weight == 0.8 and first.name is None
    assert first.antecedent == ir.Or(
        ir.Proposition("service", "poor"), ir.Proposition("food", "rancid")
    )
    assert third.name == "generous_tip"
    assert third.antecedent == ir.And(
        ir.Proposition("service", "excellent"), ir.Proposition("food", "rancid", ("not",))
    )


FUZZYLITE = """\
FUNCTION_BLOCK AllTerms
VAR_INPUT
  x: REAL;
END_VAR
VAR_OUTPUT
  y: REAL;
END_VAR
FUZZIFY x
  RANGE := (0.000 .. 6.500);
  TERM A := Sigmoid 0.500 -20.000;
  TERM K := GaussianProduct 3.500 0.100 3.300 0.300;
  TERM M := Bell 4.000 0.250 3.000;
  TERM H := (2.000, 0.000) (2.250, 1.000) (2.500, 0.500);
  TERM T := Triangle 1 2 3 0.5;
END_FUZZIFY
DEFUZZIFY y
  RANGE := (0.000 .. 1.000);
  TERM low := 0.333;
  TERM plane := Linear 1.000 2.000;
  TERM f := Function sin(x) / x;
  METHOD : COGS;
  DEFAULT := nan | NC;
  LOCK : RANGE;
END_DEFUZZIFY
RULEBLOCK
  AND : PROD;
  RULE 1 : if x is very A and (x is K or x is not M) then y is low
  RULE 2 : if x is any then y is plane
END_RULEBLOCK
END_FUNCTION_BLOCK
"""


def test_reads_the_fuzzylite_dialect() -> None:
    system = fcl.read(FUZZYLITE)
    x = system.input("x")
    assert x.term("A") == ir.Term("A", "sigmoid", (0.5, -20))
    assert x.term("K") == ir.Term("K", "gaussian_product", (3.5, 0.1, 3.3, 0.3))
    assert x.term("M") == ir.Term("M", "bell", (4, 0.25, 3))
    assert x.term("H").kind == "discrete"  # (0, 1, 0.5): not a triangle
    assert x.term("T") == ir.Term("T", "triangle", (1, 2, 3), 0.5)
    y = system.output("y")
    assert y.term("low") == ir.Term("low", "constant", (0.333,))
    assert y.term("plane") == ir.Term("plane", "linear", (1, 2))
    assert y.term("f").formula == "sin(x) / x"
    assert y.defuzzifier == ir.Defuzzifier("weighted_average", ts_type="automatic")
    assert y.aggregation is None
    assert math.isnan(y.default) and y.lock_previous and y.lock_range
    first, second = system.rule_blocks[0].rules
    assert first.antecedent == ir.And(
        ir.Proposition("x", "A", ("very",)),
        ir.Or(ir.Proposition("x", "K"), ir.Proposition("x", "M", ("not",))),
    )
    assert second.antecedent == ir.Proposition("x", None, ("any",))


@pytest.mark.parametrize(
    ("term", "kind", "params"),
    [
        ("gbell 2 4 1", "bell", (1, 2, 4)),  # a (width), b (slope), mean
        ("sigm 5 3", "sigmoid", (3, 5)),  # gain, centre
        ("dsigm 5 2 3 7", "sigmoid_difference", (2, 5, 3, 7)),
        ("gauss2 1 0.5 2 0.25", "gaussian_product", (1, 0.5, 2, 0.25)),
        ("cosine 4 5", "cosine", (5, 8)),  # net_max (half the width), offset (centre)
        ("Cosine 5 4", "cosine", (5, 4)),  # fuzzylite: centre, width
        ("TRIAN 1 4 6", "triangle", (1, 4, 6)),  # keywords and jFuzzyLogic names in any case
        ("(1, 0) (2, 1) (3, 1) (4, 0)", "trapezoid", (1, 2, 3, 4)),
        ("(1, 0) (2, 1) (2, 1) (4, 0)", "discrete", (1, 0, 2, 1, 2, 1, 4, 0)),
        ("-inf", "constant", (-math.inf,)),
    ],
)
def test_jfuzzylogic_terms(term: str, kind: str, params: tuple[float, ...]) -> None:
    text = STANDARD.replace("trian 1 4 6", term)
    read = fcl.read(text).input("service").term("good")
    assert (read.kind, read.params) == (kind, tuple(float(p) for p in params))


def test_default_no_change() -> None:
    tip = fcl.read(STANDARD.replace("DEFAULT := 0;", "DEFAULT := NC;")).output("tip")
    assert tip.lock_previous and math.isnan(tip.default)


def test_round_trips_keep_terms_and_rule_shapes() -> None:
    for text in (STANDARD, FUZZYLITE):
        system = fcl.read(text)
        assert fcl.read(fcl.write(system)) == system


def test_discrete_shaped_like_a_triangle_stays_discrete() -> None:
    system = fcl.read(STANDARD)
    service = system.input("service")
    odd = ir.Term("odd", "discrete", (0, 0, 5, 1, 10, 0))
    changed = ir.InputVariable(**{**service.__dict__, "terms": (*service.terms, odd)})
    system = ir.FuzzySystem(**{**system.__dict__, "inputs": (changed, system.inputs[1])})
    assert fcl.read(fcl.write(system)).input("service").term("odd") == odd


@pytest.mark.parametrize(
    ("old", "new", "message", "line", "column"),
    [
        ("METHOD : COG", "METHOD : CENTER", "unknown defuzzification method 'CENTER'", 26, 14),
        ("AND : MIN", "AND : MINI", "unknown AND method", 32, 11),
        ("trian 1 4 6", "tri 1 4 6", "unknown term type 'tri'", 11, 18),
        ("trian 1 4 6", "trian 1 4", "trian takes 3 parameters, found 2", 11, 18),
        ("FUZZIFY food", "FUZZIFY fod", "'fod' is not declared", 16, 9),
        ("IS good THEN", "IS good ELSE", "expected THEN", 37, 33),
        ("(0 .. 10);\nEND_FUZZIFY\n\nFUZZIFY food", "(0 . 10);\nEND_FUZZIFY\n\nFUZZIFY food",
         "unexpected character", 13, 17),
    ],
)  # fmt: skip
def test_errors_are_located(old: str, new: str, message: str, line: int, column: int) -> None:
    assert old in STANDARD
    with pytest.raises(FuzzcError) as caught:
        fcl.read(STANDARD.replace(old, new, 1), "bad.fcl")
    error = caught.value
    assert message in error.message
    assert (error.span.file, error.span.line, error.span.column) == ("bad.fcl", line, column)


SPAN = ir.Span("nav.fz", 3, 1)


def test_writer_refuses_what_fcl_cannot_express() -> None:
    system = fcl.read(STANDARD)
    tip = system.output("tip")
    spaced = ir.Term("two words", "triangle", (0, 1, 2), span=SPAN)
    changed = ir.OutputVariable(**{**tip.__dict__, "terms": (*tip.terms, spaced)})
    with pytest.raises(FuzzcError, match="term name 'two words'") as caught:
        fcl.write(ir.FuzzySystem(**{**system.__dict__, "outputs": (changed,)}))
    assert caught.value.span == SPAN
    block = system.rule_blocks[0]
    ranked = ir.RuleBlock("b", block.rules, activation=ir.Activation("highest", 2), span=SPAN)
    with pytest.raises(FuzzcError, match="activation 'highest'") as caught:
        fcl.write(ir.FuzzySystem(**{**system.__dict__, "rule_blocks": (ranked,)}))
    assert caught.value.span == SPAN
    limit = ir.SafetyConstraint("tip", "<=", (20, 20), span=SPAN)
    with pytest.raises(FuzzcError, match="safety constraints"):
        fcl.write(ir.FuzzySystem(**{**system.__dict__, "safety": (limit,)}))


_DAMAGE = st.sampled_from(
    list("(),:;=.-0123456789 \n|*/") + ["AND ", "NC", "..", "TERM ", "END_VAR", "(*", "1e999"]
)


@settings(max_examples=150)
@given(st.data(), st.sampled_from([STANDARD, FUZZYLITE]))
def test_damaged_files_raise_only_located_errors(data: st.DataObject, text: str) -> None:
    """Whatever the damage, the reader says where (a FuzzcError), never crashes."""
    for _ in range(data.draw(st.integers(1, 3))):
        at = data.draw(st.integers(0, len(text) - 1))
        if data.draw(st.booleans()):
            text = text[:at] + text[at + data.draw(st.integers(1, 8)) :]
        else:
            text = text[:at] + data.draw(_DAMAGE) + text[at:]
    try:
        fcl.read(text, "damaged.fcl")
    except FuzzcError as error:
        assert error.message

"""jFuzzyLogic's FCL dialect: its own example files import and compute its published outputs."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from fuzzc import ir
from fuzzc.compiler.compile import compile_system
from fuzzc.errors import FuzzcError
from fuzzc.interop import fcl, read_text

# jFuzzyLogic's fcl/tipper.fcl (github.com/pcingola/jFuzzyLogic), comments left out: no RANGE,
# `AND : MIN;` alone (jFuzzyLogic sets OR to MAX with it), two-point lists for open shoulders.
TIPPER = """\
FUNCTION_BLOCK tipper
VAR_INPUT
    service : REAL;
    food : REAL;
END_VAR
VAR_OUTPUT
    tip : REAL;
END_VAR
FUZZIFY service
    TERM poor := (0, 1) (4, 0) ;
    TERM good := (1, 0) (4,1) (6,1) (9,0);
    TERM excellent := (6, 0) (9, 1);
END_FUZZIFY
FUZZIFY food
    TERM rancid := (0, 1) (1, 1) (3,0) ;
    TERM delicious := (7,0) (9,1);
END_FUZZIFY
DEFUZZIFY tip
    TERM cheap := (0,0) (5,1) (10,0);
    TERM average := (10,0) (15,1) (20,0);
    TERM generous := (20,0) (25,1) (30,0);
    METHOD : COG;
    DEFAULT := 0;
END_DEFUZZIFY
RULEBLOCK No1
    AND : MIN;
    ACT : MIN;
    ACCU : MAX;
    RULE 1 : IF service IS poor OR food IS rancid THEN tip IS cheap;
    RULE 2 : IF service IS good THEN tip IS average;
    RULE 3 : IF service IS excellent AND food IS delicious THEN tip IS generous;
END_RULEBLOCK
END_FUNCTION_BLOCK
"""

# jFuzzyLogic's tests/tipper.fcl is the same system written with its TRIAN/TRAPE shapes; its
# JUnit test (src/net/sourceforge/jFuzzyLogic/testCases/TestCaseTipper.java) compares every row
# of tests/tipper.txt with EPSILON = 0.001. Some of those rows (service, food, tip):
TIPPER_TXT_ROWS = [
    (0.0, 0.0, 5.000020040080156),
    (1.0, 2.0, 5.000015999999998),
    (2.0, 0.0, 8.571469005294466),
    (2.0, 2.0, 9.255361683875009),
    (3.0, 0.0, 9.705900436448152),
    (3.0, 2.0, 10.423744636607275),
    (3.0, 7.0, 11.701603788948043),
]
JFUZZYLOGIC_EPSILON = 0.001  # TestCaseTipper.EPSILON


def _tip(system: ir.FuzzySystem, rows: list[tuple[float, float]]) -> list[float]:
    module = compile_system(system, "exact", torch.float64)
    with torch.no_grad():
        return module(torch.tensor(rows, dtype=torch.float64))[:, 0].tolist()


def _jfuzzylogic_sampling(system: ir.FuzzySystem) -> ir.FuzzySystem:
    """jFuzzyLogic's COG sums 1000 points min + i * step, i = 0..999; for the tipper, whose
    output terms are 0 at the top of the range, that is fuzzc's 1001 points with both ends."""
    (tip,) = system.outputs
    sampled = replace(tip, defuzzifier=ir.Defuzzifier("centroid", 1001, "linspace"))
    return replace(system, outputs=(sampled,))


def test_the_tipper_pairs_or_with_and_and_computes_the_published_tip() -> None:
    system = fcl.read(TIPPER, "tipper.fcl")
    (block,) = system.rule_blocks
    assert (block.conjunction, block.disjunction) == ("minimum", "maximum")
    assert (system.output("tip").minimum, system.output("tip").maximum) == (0, 30)
    # jFuzzyLogic's manual (html/manual.html, "Obtaining the system's output"): service 3,
    # food 7 on fcl/tipper.fcl prints "Output value:11.701603788948043".
    (tip,) = _tip(system, [(3.0, 7.0)])
    assert tip == pytest.approx(11.701603788948043, abs=JFUZZYLOGIC_EPSILON)
    assert abs(tip - 11.701603788948043) > 1e-6  # fuzzylite's 1000 midpoints, not jFuzzyLogic's
    (tip,) = _tip(_jfuzzylogic_sampling(system), [(3.0, 7.0)])
    assert tip == pytest.approx(11.701603788948043, abs=1e-9)


def test_the_trian_trape_tipper_matches_jfuzzylogics_junit_table() -> None:
    text = (
        TIPPER.replace("(0, 1) (4, 0) ", "TRIAN 0 0 4")
        .replace("(1, 0) (4,1) (6,1) (9,0)", "TRAPE 1 4 6 9")
        .replace("(6, 0) (9, 1)", "TRAPE 6 9 10 10")
        .replace("(0, 1) (1, 1) (3,0) ", "TRAPE 0 0 1 3")
        .replace("(0,0) (5,1) (10,0)", "TRIAN 0 5 10")
        .replace("(10,0) (15,1) (20,0)", "TRIAN 10 15 20")
        .replace("(20,0) (25,1) (30,0)", "TRIAN 20 25 30")
    )
    assert "(0, 1)" not in text and "(10,0)" not in text
    system = fcl.read(text, "tipper.fcl")
    assert system.input("service").term("excellent").kind == "trapezoid"
    rows = [(s, f) for s, f, _ in TIPPER_TXT_ROWS]
    expected = [t for _, _, t in TIPPER_TXT_ROWS]
    assert _tip(system, rows) == pytest.approx(expected, abs=JFUZZYLOGIC_EPSILON)
    assert _tip(_jfuzzylogic_sampling(system), rows) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize(
    ("settings", "conjunction", "disjunction"),
    [
        ("AND : MIN;", "minimum", "maximum"),
        ("AND : PROD;", "algebraic_product", "algebraic_sum"),
        ("AND : BDIF;", "bounded_difference", "bounded_sum"),
        ("OR : MAX;", "minimum", "maximum"),
        ("OR : ASUM;", "algebraic_product", "algebraic_sum"),
        ("OR : BSUM;", "bounded_difference", "bounded_sum"),
        ("AND : HAMACHER;", "hamacher_product", "einstein_sum"),  # jFuzzyLogic's own pair
        ("", "minimum", "maximum"),  # jFuzzyLogic's defaults
        ("AND : PROD; OR : MAX;", "algebraic_product", "maximum"),  # both given: as given
        ("AND : MIN; OR : NONE;", "minimum", None),  # fuzzylite's explicit none
    ],
)
def test_and_or_pair_as_de_morgan_duals(settings: str, conjunction: str, disjunction: str) -> None:
    text = TIPPER.replace("AND : MIN;", settings)
    (block,) = fcl.read(text).rule_blocks
    assert (block.conjunction, block.disjunction) == (conjunction, disjunction)


def test_a_missing_operator_round_trips_as_none() -> None:
    system = fcl.read(TIPPER.replace("AND : MIN;", "AND : MIN; OR : NONE;"))
    written = fcl.write(system)
    assert "OR : NONE;" in written
    assert fcl.read(written) == system


def test_comma_separated_conclusions_and_a_range_in_var_input() -> None:
    # jFuzzyLogic's fcl/qualify.fcl and fcl/z.fcl write these
    text = TIPPER.replace("tip : REAL;", "tip : REAL;\n    bonus : REAL; RANGE := (0 .. 1);")
    text = text.replace(
        "END_DEFUZZIFY\n",
        "END_DEFUZZIFY\nDEFUZZIFY bonus\n    TERM some := SIGM 10 0.5;\n"
        "    METHOD : COG;\n    DEFAULT := 0;\nEND_DEFUZZIFY\n",
    )
    text = text.replace("THEN tip IS generous;", "THEN tip IS generous , bonus IS some;")
    system = fcl.read(text)
    bonus = system.output("bonus")
    assert (bonus.minimum, bonus.maximum) == (0, 1)
    rule = system.rule_blocks[0].rules[2]
    assert rule.consequents == (
        ir.Proposition("tip", "generous"),
        ir.Proposition("bonus", "some"),
    )


def test_a_range_in_var_input_and_one_in_fuzzify_must_agree() -> None:
    text = TIPPER.replace("service : REAL;", "service : REAL; RANGE := (0 .. 10);")
    assert fcl.read(text).input("service").maximum == 10
    same = text.replace("FUZZIFY service\n", "FUZZIFY service\n    RANGE := (0 .. 10);\n")
    assert fcl.read(same).input("service").maximum == 10
    other = text.replace("FUZZIFY service\n", "FUZZIFY service\n    RANGE := (0 .. 12);\n")
    with pytest.raises(FuzzcError, match="second RANGE") as caught:
        fcl.read(other, "t.fcl")
    assert (caught.value.span.line, caught.value.span.column) == (10, 5)


def test_terms_without_knots_give_jfuzzylogics_universe() -> None:
    # jFuzzyLogic's fcl/z.fcl without its RANGE: two sigmoids, universe inflection -+ 9/|gain|
    text = """\
FUNCTION_BLOCK Zzz
VAR_INPUT temperature : REAL; END_VAR
VAR_OUTPUT out : REAL; END_VAR
FUZZIFY temperature
    TERM low := SIGM -4 125;
    TERM high := SIGM 4 125;
    TERM warm := GAUSS 130 1;
END_FUZZIFY
DEFUZZIFY out
    TERM low := (0,0) (5,1) (10,0);
    METHOD : COG;
    DEFAULT := 0;
END_DEFUZZIFY
RULEBLOCK No1
    RULE 1 : IF temperature IS low THEN out IS low;
END_RULEBLOCK
END_FUNCTION_BLOCK
"""
    temperature = fcl.read(text).input("temperature")
    assert (temperature.minimum, temperature.maximum) == (122.75, 134.0)
    function = text.replace("TERM warm := GAUSS 130 1;", "TERM warm := Function temperature;")
    with pytest.raises(FuzzcError) as caught:
        fcl.read(function, "z.fcl")
    assert "no RANGE, and its function term 'warm'" in caught.value.message
    assert caught.value.span.line == 7


def test_jfuzzylogic_cosine_is_twice_as_wide_as_its_first_parameter() -> None:
    # jFuzzyLogic's tests/junit_cosine.fcl: `COSINE 1 0` is (cos(pi x / 1) + 1) / 2 on [-1, 1];
    # its tests/junit_cosine.txt gives 98 (hundredths) at x = 0.1 and 50 at x = 0.5.
    text = TIPPER.replace("(6, 0) (9, 1)", "COSINE 1 0")
    term = fcl.read(text).input("service").term("excellent")
    assert (term.kind, term.params) == ("cosine", (0.0, 2.0))
    module = compile_system(
        ir.FuzzySystem(
            "c",
            (ir.InputVariable("x", -1, 1, (term,)),),
            (),
            (),
        ),
        "exact",
        torch.float64,
    )
    with torch.no_grad():
        _, trace = module(torch.tensor([[0.1], [0.5]], dtype=torch.float64), trace=True)
    memberships = [round(100 * m) for m in trace.memberships["x"][:, 0].tolist()]
    assert memberships == [98, 50]


SECOND = TIPPER.replace("FUNCTION_BLOCK tipper", "FUNCTION_BLOCK other")


def test_a_second_function_block_is_an_error_unless_one_is_chosen() -> None:
    text = TIPPER + "\n" + SECOND
    with pytest.raises(FuzzcError) as caught:
        fcl.read(text, "two.fcl")
    assert "2 function blocks ('tipper', 'other')" in caught.value.message
    assert "--block" in (caught.value.hint or "")
    assert caught.value.span.line == TIPPER.count("\n") + 2
    assert fcl.read(text, block="other").name == "other"
    assert read_text(text, "fcl", "two.fcl", block="tipper").name == "tipper"
    with pytest.raises(FuzzcError, match="no function block named 'tiper'") as caught:
        fcl.read(text, block="tiper")
    assert caught.value.hint == "did you mean 'tipper'?"


def test_text_after_the_function_block_is_an_error() -> None:
    with pytest.raises(FuzzcError, match="unexpected 'RULE' after END_FUNCTION_BLOCK") as caught:
        fcl.read(TIPPER + "RULE 4 : IF service IS poor THEN tip IS cheap;\n", "t.fcl")
    assert (caught.value.span.line, caught.value.span.column) == (TIPPER.count("\n") + 1, 1)


def test_block_applies_to_fcl_only() -> None:
    with pytest.raises(FuzzcError, match="block"):
        read_text("[System]\nName='x'\n", "fis", "x.fis", block="x")

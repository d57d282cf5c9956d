"""MATLAB FIS reader and writer: parameter orders, defaults, rule codes, located errors."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.errors import FuzzcError
from fuzzc.interop import fis

TIPPER = """\
% $Revision: 1.1 $
[System]
Name='tipper'
Type='mamdani'
NumInputs=2
NumOutputs=1
NumRules=3
AndMethod='min'
OrMethod='max'
ImpMethod='min'
AggMethod='max'
DefuzzMethod='centroid'

[Input1]
Name='service'
Range=[0 10]
NumMFs=3
MF1='poor':'gaussmf',[1.5 0]
MF2='good':'gaussmf',[1.5 5]
MF3='excellent':'gaussmf',[1.5 10]

[Input2]
Name='food'
Range=[0 10]
NumMFs=2
MF1='rancid':'trapmf',[0 0 1 3]
MF2='delicious':'trapmf',[7 9 10 10]

[Output1]
Name='tip'
Range=[0 30]
NumMFs=3
MF1='cheap':'trimf',[0 5 10]
MF2='average':'trimf',[10 15 20]
MF3='generous':'trimf',[20 25 30]

[Rules]
1 1, 1 (1) : 2
2 0, 2 (1) : 1
3 2, 3 (1) : 2 #Code automatically generated
"""


def one_input(mf: str, params: str, *, extra_system: str = "", rules: str = "1, 1 (1) : 1") -> str:
    return f"""[System]
Name='s'
Type='mamdani'
{extra_system}
[Input1]
Name='x'
Range=[0 10]
MF1='a':'{mf}',[{params}]

[Output1]
Name='y'
Range=[0 1]
MF1='b':'trimf',[0 0.5 1]

[Rules]
{rules}
"""


def test_reads_the_matlab_tipper() -> None:
    system = fis.read(TIPPER, "tipper.fis")
    assert system.name == "tipper"
    assert [v.name for v in system.inputs] == ["service", "food"]
    service = system.input("service")
    assert (service.minimum, service.maximum) == (0.0, 10.0)
    # gaussmf [sigma c] -> gaussian(mean=c, sigma=sigma)
    assert service.term("good") == ir.Term("good", "gaussian", (5.0, 1.5))
    assert not service.lock_range  # MATLAB and fuzzylite do not clamp inputs
    tip = system.output("tip")
    assert tip.aggregation == "maximum"
    assert tip.defuzzifier == ir.Defuzzifier("centroid", 1000, "midpoint")
    assert math.isnan(tip.default)
    (block,) = system.rule_blocks
    assert (block.conjunction, block.disjunction, block.implication) == (
        "minimum",
        "maximum",
        "minimum",
    )
    first, second, third = block.rules
    assert first.antecedent == ir.Or(
        ir.Proposition("service", "poor"), ir.Proposition("food", "rancid")
    )
    assert first.consequents == (ir.Proposition("tip", "cheap"),)
    assert second.antecedent == ir.Proposition("service", "good")  # code 0: food absent
    assert third.consequents == (ir.Proposition("tip", "generous"),)


@pytest.mark.parametrize(
    ("mf", "params", "kind", "expected"),
    [
        ("trimf", "1 2 3", "triangle", (1, 2, 3)),
        ("trapmf", "1 2 3 4", "trapezoid", (1, 2, 3, 4)),
        ("gaussmf", "0.5 3", "gaussian", (3, 0.5)),
        ("gauss2mf", "0.1 3.5 0.3 3.3", "gaussian_product", (3.5, 0.1, 3.3, 0.3)),
        ("gbellmf", "0.25 3 4", "bell", (4, 0.25, 3)),
        ("sigmf", "-20 0.5", "sigmoid", (0.5, -20)),
        ("dsigmf", "10 4.75 30 5.25", "sigmoid_difference", (4.75, 10, 30, 5.25)),
        ("psigmf", "20 5.25 -10 5.75", "sigmoid_product", (5.25, 20, -10, 5.75)),
        ("pimf", "4 4.5 4.5 5", "pi_shape", (4, 4.5, 4.5, 5)),
        ("smf", "5.5 6.5", "s_shape", (5.5, 6.5)),
        ("zmf", "0 1", "z_shape", (0, 1)),
        ("linsmf", "1 2", "ramp", (1, 2)),
        ("linzmf", "1 2", "ramp", (2, 1)),  # 1 below 1, 0 above 2: a falling ramp
        ("rampmf", "1 0", "ramp", (1, 0)),
        ("concavemf", "0.85 0.25", "concave", (0.85, 0.25)),
        ("cosinemf", "3.25 0.65", "cosine", (3.25, 0.65)),
        ("spikemf", "3.64 1.04", "spike", (3.64, 1.04)),
        ("rectmf", "1.75 2.25", "rectangle", (1.75, 2.25)),
        ("discretemf", "2 0 2.25 1 2.5 0", "discrete", (2, 0, 2.25, 1, 2.5, 0)),
    ],
)
def test_membership_functions_map_to_fuzzylite_order(
    mf: str, params: str, kind: str, expected: tuple[float, ...]
) -> None:
    term = fis.read(one_input(mf, params)).input("x").terms[0]
    assert (term.kind, term.params) == (kind, tuple(float(p) for p in expected))
    # and the writer puts them back in MATLAB's order
    assert fis.read(fis.write(fis.read(one_input(mf, params)))).input("x").terms[0] == term


def test_trailing_height_and_matlab_zero_padding() -> None:
    padded = fis.read(one_input("gaussmf", "0.2 0.5 0 0")).input("x").terms[0]
    assert (padded.params, padded.height) == ((0.5, 0.2), 1.0)
    tall = fis.read(one_input("trimf", "1 2 3 0.5")).input("x").terms[0]
    assert (tall.params, tall.height) == ((1, 2, 3), 0.5)
    assert "[1 2 3 0.5]" in fis.write(fis.read(one_input("trimf", "1 2 3 0.5")))


def test_sugeno_defaults_and_linear_terms() -> None:
    text = """[System]
Name='ts'
Type='sugeno'
[Input1]
Name='a'
Range=[0 1]
MF1='lo':'trimf',[0 0 1]
[Input2]
Name='b'
Range=[0 1]
MF1='lo':'trimf',[0 0 1]
[Output1]
Name='z'
Range=[0 10]
MF1='plane':'linear',[1 2 3]
MF2='level':'constant',[4]
[Rules]
1 1, 1 (0.5) : 1
1 0, 2 (1) : 1
"""
    system = fis.read(text)
    z = system.output("z")
    assert z.term("plane") == ir.Term("plane", "linear", (1, 2, 3))
    assert z.aggregation is None  # MATLAB averages every rule on its own
    assert z.defuzzifier == ir.Defuzzifier("weighted_average", ts_type="takagi_sugeno")
    block = system.rule_blocks[0]
    # Sugeno defaults: prod / probor, no implication
    assert (block.conjunction, block.disjunction, block.implication) == (
        "algebraic_product",
        "algebraic_sum",
        None,
    )
    assert block.rules[0].weight == 0.5
    written = fis.write(system)
    assert "Type='sugeno'" in written and "DefuzzMethod='wtaver'" in written
    assert fis.read(written) == system


def test_samples_option_gives_matlab_sampling() -> None:
    system = fis.read(TIPPER, samples=101)
    assert system.output("tip").defuzzifier == ir.Defuzzifier("centroid", 101, "linspace")


def test_negative_codes_hedges_and_blocks() -> None:
    rules = "# RuleBlock first\n-1.2, 1 (1) : 1\n# RuleBlock second\n0.99, -1 (1) : 1"
    system = fis.read(one_input("trimf", "0 5 10", rules=rules))
    first, second = system.rule_blocks
    assert (first.name, second.name) == ("first", "second")
    assert first.rules[0].antecedent == ir.Proposition("x", "a", ("not", "very"))
    assert second.rules[0].antecedent == ir.Proposition("x", None, ("any",))
    assert second.rules[0].consequents == (ir.Proposition("y", "b", ("not",)),)
    assert fis.read(fis.write(system)) == system


def test_repeated_term_names_get_suffixes() -> None:
    text = one_input("trimf", "0 1 2").replace(
        "MF1='a':'trimf',[0 1 2]", "MF1='a':'trimf',[0 1 2]\nMF2='a':'trimf',[1 2 3]"
    )
    system = fis.read(text)
    # the last keeps the name: that is the term a rule naming 'a' means in fuzzylite
    assert [t.name for t in system.input("x").terms] == ["a_1", "a"]
    # rule codes are indices: code 1 is the first term, whatever its name
    assert system.rule_blocks[0].rules[0].antecedent == ir.Proposition("x", "a_1")


@pytest.mark.parametrize(
    ("text", "message", "line", "column"),
    [
        (one_input("trimf", "0 1 2", extra_system="AndMethod='mean'"), "unknown AndMethod", 4, 11),
        (one_input("foomf", "0 1 2"), "unknown membership function type 'foomf'", 8, 5),
        (one_input("trimf", "0 1"), "trimf takes 3 parameters, found 2", 8, 5),
        (one_input("trimf", "0 1 2", rules="2, 1 (1) : 1"), "out of range", 16, 1),
        (one_input("trimf", "0 1 2", rules="1, 1 (1) : 3"), "unknown connective", 16, 1),
        (one_input("trimf", "0 1 2", rules="1 1, 1 (1) : 1"), "2 input codes for 1", 16, 1),
        (one_input("trimf", "0 1 2", rules="0, 1 (1) : 1"), "no antecedent", 16, 1),
        (one_input("trimf", "0 1 2", extra_system="DefuzzMethod='mine'"), "DefuzzMethod", 4, 14),
        (
            one_input("trimf", "0 1 2", extra_system="TypeReductionMethod='karnikmendel'"),
            "type-2",
            4,
            21,
        ),
    ],
)
def test_errors_are_located(text: str, message: str, line: int, column: int) -> None:
    with pytest.raises(FuzzcError) as caught:
        fis.read(text, "bad.fis")
    error = caught.value
    assert message in error.message
    assert (error.span.file, error.span.line, error.span.column) == ("bad.fis", line, column)
    assert "bad.fis" in error.render() and "^" in error.render()


# ----------------------------------------------------------------------------------- writer


def mamdani(**changes) -> ir.FuzzySystem:  # type: ignore[no-untyped-def]
    system = fis.read(TIPPER)
    return ir.FuzzySystem(**{**system.__dict__, **changes})


def test_writer_round_trips_the_tipper() -> None:
    system = fis.read(TIPPER)
    text = fis.write(system)
    assert "MF1='poor':'gaussmf',[1.5 0]" in text
    assert "1 1, 1 (1) : 2" in text
    assert fis.read(text) == system


SPAN = ir.Span("nav.fz", 7, 5)


def with_rule(rule: ir.Rule) -> ir.FuzzySystem:
    system = fis.read(TIPPER)
    block = system.rule_blocks[0]
    return mamdani(rule_blocks=(ir.RuleBlock(block.name, (rule,)),))


@pytest.mark.parametrize(
    ("system", "construct"),
    [
        (
            with_rule(
                ir.Rule(
                    ir.Or(
                        ir.And(ir.Proposition("service", "poor"), ir.Proposition("food", "rancid")),
                        ir.Proposition("service", "good"),
                    ),
                    (ir.Proposition("tip", "cheap"),),
                    span=SPAN,
                )
            ),
            "mixes 'and' with 'or'",
        ),
        (
            with_rule(
                ir.Rule(
                    ir.Not(
                        ir.And(ir.Proposition("service", "poor"), ir.Proposition("food", "rancid"))
                    ),
                    (ir.Proposition("tip", "cheap"),),
                    span=SPAN,
                )
            ),
            "NOT around a parenthesised antecedent",
        ),
        (
            with_rule(
                ir.Rule(
                    ir.Proposition("service", "poor", ("somewhat", "very"), span=SPAN),
                    (ir.Proposition("tip", "cheap"),),
                )
            ),
            "the hedges 'somewhat very'",
        ),
        (
            with_rule(
                ir.Rule(
                    ir.And(ir.Proposition("service", "poor"), ir.Proposition("service", "good")),
                    (ir.Proposition("tip", "cheap"),),
                    span=SPAN,
                )
            ),
            "names 'service' twice",
        ),
        (
            with_rule(
                ir.Rule(
                    ir.Proposition("tip", "cheap", span=SPAN), (ir.Proposition("tip", "cheap"),)
                )
            ),
            "an output used as an input",
        ),
    ],
)
def test_writer_refuses_rules_fis_cannot_express(system: ir.FuzzySystem, construct: str) -> None:
    with pytest.raises(FuzzcError) as caught:
        fis.write(system)
    assert construct in caught.value.message
    assert caught.value.span == SPAN


def test_writer_refuses_functions_per_block_operators_and_activation() -> None:
    system = fis.read(TIPPER)
    tip = system.output("tip")
    function = ir.Term("f", "function", formula="service * 2", span=SPAN)
    with pytest.raises(FuzzcError, match="Function term 'f'") as caught:
        fis.write(mamdani(outputs=(ir.OutputVariable(**{**tip.__dict__, "terms": (function,)}),)))
    assert caught.value.span == SPAN
    block = system.rule_blocks[0]
    other = ir.RuleBlock("b2", block.rules, conjunction="algebraic_product", span=SPAN)
    with pytest.raises(FuzzcError, match="different conjunctions") as caught:
        fis.write(mamdani(rule_blocks=(block, other)))
    assert caught.value.span == SPAN
    at_least = ir.Activation("threshold", None, ">=", 0.1)
    threshold = ir.RuleBlock("b", block.rules, activation=at_least, span=SPAN)
    with pytest.raises(FuzzcError, match="activation 'threshold'"):
        fis.write(mamdani(rule_blocks=(threshold,)))
    fine = ir.Defuzzifier("centroid", 200)
    with pytest.raises(FuzzcError, match="resolution 200"):
        fis.write(mamdani(outputs=(ir.OutputVariable(**{**tip.__dict__, "defuzzifier": fine}),)))


_DAMAGE = st.sampled_from(list("[](),:;=.'-0123456789 \n#%") + ["nan", "-inf", "1e999", "[Rules]"])


@settings(max_examples=150)
@given(st.data())
def test_damaged_files_raise_only_located_errors(data: st.DataObject) -> None:
    """Whatever the damage, the reader says where (a FuzzcError), never crashes."""
    text = TIPPER
    for _ in range(data.draw(st.integers(1, 3))):
        at = data.draw(st.integers(0, len(text) - 1))
        if data.draw(st.booleans()):
            text = text[:at] + text[at + data.draw(st.integers(1, 8)) :]
        else:
            text = text[:at] + data.draw(_DAMAGE) + text[at:]
    try:
        fis.read(text, "damaged.fis")
    except FuzzcError as error:
        assert error.message


def test_matlab_dialect_refuses_fuzzylite_extensions() -> None:
    system = fis.read(TIPPER)
    assert fis.write(system, "matlab") == fis.write(system)  # plain MATLAB: the same file
    service = system.input("service")
    for term, construct in (
        (ir.Term("c", "concave", (1, 2), span=SPAN), "concave term 'c' (concavemf)"),
        (ir.Term("h", "triangle", (0, 1, 2), 0.5, span=SPAN), "height of term 'h'"),
    ):
        changed = ir.InputVariable(**{**service.__dict__, "terms": (*service.terms, term)})
        odd = mamdani(inputs=(changed, system.inputs[1]))
        assert fis.read(fis.write(odd)).input("service").terms[-1] == term  # fuzzylite's dialect
        with pytest.raises(FuzzcError, match="MATLAB's FIS cannot express") as caught:
            fis.write(odd, "matlab")
        assert construct in caught.value.message and caught.value.span == SPAN
    hedged = with_rule(
        ir.Rule(
            ir.Proposition("service", "poor", ("very",), span=SPAN),
            (ir.Proposition("tip", "cheap"),),
        )
    )
    with pytest.raises(FuzzcError, match="hedges 'very'"):
        fis.write(hedged, "matlab")
    # a rectangle is MATLAB's trapmf [a a b b]: the same membership everywhere
    box = ir.Term("box", "rectangle", (2, 4))
    changed = ir.InputVariable(**{**service.__dict__, "terms": (box,)})
    text = fis.write(mamdani(inputs=(changed, system.inputs[1]), rule_blocks=()), "matlab")
    assert "MF1='box':'trapmf',[2 2 4 4]" in text

"""The parser: the sketch parses to the obvious IR, spans, aliases, numbers, and the fast path."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from fuzzc import ir
from fuzzc.errors import FuzzcError
from fuzzc.language.parser import _parser, parse
from fuzzc.language.printer import to_text
from tests.fuzzc.strategies import systems

REPO = Path(__file__).resolve().parents[3]
SKETCH = REPO / "docs" / "syntax-sketch.fz"

OUTPUT = "output o [0, 1] term t triangle(0, 0, 1) defuzzifier centroid default 0 end\n"


def system_with(body: str) -> ir.FuzzySystem:
    return parse("system s\ninput a [0, 1] term x triangle(0, 0, 1) end\n" + OUTPUT + body)


def test_the_sketch_parses_to_the_obvious_ir() -> None:
    s = parse(SKETCH.read_text(), "sketch.fz")
    assert (s.name, s.description) == ("nav_example", "Navigation advice: slow down near obstacles")
    assert s.environment == "fuzzc/DynamicNav-v0" and s.learn == ir.Learn(True)
    distance, heading = s.inputs
    assert (distance.minimum, distance.maximum, distance.unit) == (0, 10, "m")
    assert distance.feature == "goal_distance" and distance.learn == ir.Learn(True)
    assert distance.description == "distance to the goal" and distance.lock_range
    close, moderate, far = distance.terms
    assert (close.kind, close.params) == ("triangle", (0, 0, 4))
    assert (moderate.kind, moderate.params) == ("gaussian", (5, 1.5))
    assert far.height == 0.9 and far.learn == ir.Learn(False)
    assert heading.term("ahead").learn == ir.Learn(True, (-1, 1))
    assert heading.term("ahead").params == (0, 0.6, 2)
    assert heading.term("wiggly").params == (-1, 0, 0, 1, 1, 0)
    speed, turn = s.outputs
    assert speed.action == 0 and speed.default == 0.2 and speed.lock_previous
    assert not speed.lock_range and speed.aggregation == "maximum"
    assert speed.defuzzifier == ir.Defuzzifier("centroid", 1000, "midpoint")
    assert turn.term("right").params == (0.1, -0.4, 0)  # linear: inputs in order, then constant
    assert turn.term("odd").formula == "0.1 * distance + sin(heading)"
    assert turn.defuzzifier == ir.Defuzzifier("weighted_average", ts_type="takagi_sugeno")
    (block,) = s.rule_blocks
    assert (block.role, block.fusion) == ("advisory", "additive")
    first, second, third, fourth = block.rules
    assert first.name == "far_fast"
    assert first.antecedent == ir.And(
        ir.Proposition("distance", "far"), ir.Proposition("heading", "ahead")
    )
    assert second.antecedent == ir.Or(
        ir.Proposition("distance", "close", ("very",)), ir.Proposition("heading", "ahead", ("not",))
    )
    assert second.consequents[1] == ir.Proposition("turn", "none")
    assert third.antecedent == ir.Not(
        ir.Or(ir.Proposition("distance", "close"), ir.Proposition("heading", None, ("any",)))
    )
    assert third.weight == 0.5 and third.learn_weight == ir.Learn(True)
    assert fourth.weight == 0.8 and fourth.antecedent.left.hedges == ("somewhat",)
    assert [c.op for c in s.safety] == ["in", "<=", ">="]
    assert s.safety[1].name == "near_goal" and s.safety[1].bounds == (0.3, 0.3)
    assert s.safety[2].bounds == (-1, -1)


def test_spans_locate_every_construct() -> None:
    s = parse(SKETCH.read_text(), "sketch.fz")
    distance = s.inputs[0]
    assert (distance.span.file, distance.span.line, distance.span.column) == ("sketch.fz", 9, 1)
    assert (distance.terms[0].span.line, distance.terms[0].span.column) == (12, 5)
    rule = s.rule_blocks[0].rules[1]
    assert (rule.span.line, rule.span.column) == (52, 5)
    p = rule.antecedent.right
    assert (p.span.line, p.span.column, p.span.end_column) == (52, 34, 54)


def test_and_binds_tighter_than_or_and_both_associate_left() -> None:
    rule = (
        system_with(
            "input b [0,1] term y triangle(0,0,1) end\n"
            "rules r if a is x or a is x and b is y or b is y then o is t end"
        )
        .rule_blocks[0]
        .rules[0]
    )
    a, b = ir.Proposition("a", "x"), ir.Proposition("b", "y")
    assert rule.antecedent == ir.Or(ir.Or(a, ir.And(a, b)), b)


@pytest.mark.parametrize(
    ("written", "canonical"),
    [("min", "minimum"), ("prod", "algebraic_product"), ("AlgebraicProduct", "algebraic_product"),
     ("bounded_difference", "bounded_difference"), ("einstein", "einstein_product")],
)  # fmt: skip
def test_t_norm_aliases(written: str, canonical: str) -> None:
    block = system_with(f"rules r conjunction {written} implication {written} end").rule_blocks[0]
    assert block.conjunction == block.implication == canonical


@pytest.mark.parametrize(
    ("written", "canonical"),
    [("max", "maximum"), ("probor", "algebraic_sum"), ("sum", "unbounded_sum"),
     ("bounded_sum", "bounded_sum"), ("einstein", "einstein_sum"), ("none", None)],
)  # fmt: skip
def test_s_norm_aliases(written: str, canonical: str | None) -> None:
    block = system_with(f"rules r disjunction {written} end").rule_blocks[0]
    assert block.disjunction == canonical


@pytest.mark.parametrize(
    ("written", "kind"),
    [("cog", "centroid"), ("mom", "mean_of_maximum"), ("som", "smallest_of_maximum"),
     ("lom", "largest_of_maximum"), ("wtaver", "weighted_average"), ("bisector", "bisector")],
)  # fmt: skip
def test_defuzzifier_aliases(written: str, kind: str) -> None:
    text = OUTPUT.replace("centroid", written).replace("output o", "output p")
    assert system_with(text).outputs[1].defuzzifier.kind == kind


def test_samples_mean_matlab_linspace_sampling() -> None:
    text = OUTPUT.replace("centroid", "centroid samples 101").replace("output o", "output p")
    assert system_with(text).outputs[1].defuzzifier == ir.Defuzzifier("centroid", 101, "linspace")


@pytest.mark.parametrize(
    ("written", "activation"),
    [("general", ir.Activation()),
     ("threshold >= 0.1", ir.Activation("threshold", None, ">=", 0.1)),
     ("first 2", ir.Activation("first", 2)), ("highest 3", ir.Activation("highest", 3)),
     ("last 2 threshold 0.5", ir.Activation("last", 2, None, 0.5))],
)  # fmt: skip
def test_activations(written: str, activation: ir.Activation) -> None:
    assert system_with(f"rules r activation {written} end").rule_blocks[0].activation == activation


@pytest.mark.parametrize(
    ("text", "value"),
    [("1", 1.0), ("-2.5", -2.5), ("1e-3", 1e-3), ("+.5", 0.5), ("inf", math.inf),
     ("-inf", -math.inf), ("1e999", math.inf)],
)  # fmt: skip
def test_numbers(text: str, value: float) -> None:
    assert system_with(f"safety o <= {text} end").safety[0].bounds[0] == value


def test_nan_default_only_when_written() -> None:
    s = parse(
        "system s input a [0, 1] term x triangle(0, 0, 1) end\n"
        "output o [0, 1] term t triangle(0, 0, 1) defuzzifier centroid default nan end"
    )
    assert math.isnan(s.outputs[0].default)
    with pytest.raises(FuzzcError, match="output 'o' has no default value"):
        parse("system s output o [0, 1] term t triangle(0, 0, 1) defuzzifier centroid end")


def test_keywords_are_case_insensitive_and_keyword_names_work_in_context() -> None:
    s = parse(
        "SYSTEM s INPUT a [0, 1] TERM none TRIANGLE(0, 0, 1) END\n"
        "Output o [0, 1] Term none Constant(0) Defuzzifier WtAver Default 0 End\n"
        "RULES r IF a IS none THEN o IS none WITH 0.5 END"
    )
    rule = s.rule_blocks[0].rules[0]
    assert rule.antecedent == ir.Proposition("a", "none") and rule.weight == 0.5
    assert s.outputs[0].defuzzifier.kind == "weighted_average"


def test_backquoted_names_take_any_text() -> None:
    s = parse(
        "system `my system` input `then` [0, 1] term `a b\\`c` triangle(0, 0, 1) end\n" + OUTPUT
        + "rules r if `then` is `a b\\`c` then o is t end"
    )  # fmt: skip
    assert s.name == "my system" and s.inputs[0].terms[0].name == "a b`c"
    assert s.rule_blocks[0].rules[0].antecedent == ir.Proposition("then", "a b`c")


def test_keyword_arguments_map_to_parameter_order() -> None:
    s = system_with("input b [0, 10] term g bell(slope=2, center=5, width=1) end")
    assert s.inputs[1].terms[0].params == (5, 1, 2)
    with pytest.raises(FuzzcError, match="has no parameter 'centre'") as raised:
        system_with("input b [0, 10] term g bell(centre=5, width=1, slope=2) end")
    assert raised.value.hint == "did you mean 'center'?"


# ------------------------------------------------------------------- the fast rule path


@contextmanager
def grammar_only() -> Iterator[None]:
    lexer = _parser()[0].parser.lexer
    lexer.fast_rules = False
    try:
        yield
    finally:
        lexer.fast_rules = True


def spans(obj: object) -> Iterator[object]:
    """Every span in an IR tree, in a fixed order (spans do not take part in equality)."""
    if isinstance(obj, tuple):
        for item in obj:
            yield from spans(item)
    elif hasattr(obj, "__dataclass_fields__"):
        for name in obj.__dataclass_fields__:  # type: ignore[attr-defined]
            value = getattr(obj, name)
            yield from ([value] if name == "span" else spans(value))


@given(systems(exotic_names=True, max_rules=8))
@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_the_fast_rule_path_means_exactly_what_the_grammar_means(system: ir.FuzzySystem) -> None:
    text = to_text(system)
    fast = parse(text, "f.fz")
    with grammar_only():
        slow = parse(text, "f.fz")
    assert fast == slow == system
    assert list(spans(fast)) == list(spans(slow))


def test_the_fast_path_takes_plain_rules_and_leaves_the_rest_to_the_grammar() -> None:
    body = (
        "input b [0,1] term y triangle(0,0,1) end\n"
        "rules r\n"
        "    rule one: IF a IS very x AND b is y OR a is any THEN o is t with 0.25 fixed\n"
        "    if not a is x then o is t\n"
        "    if (a is x) then o is t  # parentheses\n"
        "    if a is x then\n        o is t\n"
        "end\n"
    )
    text = "system s\ninput a [0, 1] term x triangle(0, 0, 1) end\n" + OUTPUT + body
    fast = parse(text, "f.fz")
    with grammar_only():
        slow = parse(text, "f.fz")
    assert fast == slow
    assert list(spans(fast)) == list(spans(slow))


def test_the_language_tour_uses_every_term_kind_and_hedge_and_is_clean() -> None:
    from fuzzc.language.check import check
    from fuzzc.terms import TERM_KINDS

    path = REPO / "examples" / "language_tour.fz"
    s = parse(path.read_text(), str(path))
    kinds = {t.kind for v in (*s.inputs, *s.outputs) for t in v.terms}
    assert kinds == set(TERM_KINDS)
    hedges = {h for _, r in s.rules() for n in _nodes(r.antecedent) for h in n.hedges}
    assert hedges == set(ir.HEDGES)
    assert check(s) == []
    assert parse(to_text(s)) == s


def _nodes(expression: ir.Expression) -> list[ir.Proposition]:
    if isinstance(expression, ir.Proposition):
        return [expression]
    if isinstance(expression, ir.Not):
        return _nodes(expression.operand)
    return _nodes(expression.left) + _nodes(expression.right)


def test_a_rule_block_may_have_no_name() -> None:
    s = system_with(
        "rules\n    if a is x then o is t\nend\n"
        "rules role advisory if a is x then o is t end\n"
        "rules `role` if a is x then o is t end\n"
    )
    blocks = [(b.name, b.role) for b in s.rule_blocks]
    assert blocks == [("", None), ("", "advisory"), ("role", None)]
    assert len(s.rule_blocks[0].rules) == 1 and s.rule_blocks[0].span.line == 4
    with pytest.raises(FuzzcError, match="unterminated block 'rules' opened at 4:1"):
        system_with("rules\n    if a is x then o is t\n")


def test_a_keyword_spelt_name_is_a_name_where_only_a_name_can_come() -> None:
    # After `learn >= 0` LALR's merged table would also reduce on the keyword `learn` (a rule's
    # `with 0.5 learn`); the lexer must read the name the grammar really takes here.
    s = parse(
        "system s\ninput a [0, 1] term x triangle(0, 0, 1) end\n"
        "output learn [0, 1] term t triangle(0, 0, 1) defuzzifier centroid default 0 end\n"
        "rules r if a is x then learn is t with 0.5 learn end\n"
        "safety\n    learn >= 0\n    learn <= 1\nend\n"
    )
    assert [(c.output, c.op) for c in s.safety] == [("learn", ">="), ("learn", "<=")]
    assert s.rule_blocks[0].rules[0].learn_weight is not None

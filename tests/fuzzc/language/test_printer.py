"""The printer: canonical layout, and parse(to_text(s)) == s for any IR."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.language.parser import parse, parse_with_comments
from fuzzc.language.printer import format_expression, format_name, format_number, to_text
from tests.fuzzc.strategies import systems

REPO = Path(__file__).resolve().parents[3]
SKETCH = REPO / "docs" / "syntax-sketch.fz"


def P(variable: str, term: str) -> ir.Proposition:  # noqa: N802 - reads like the notation
    return ir.Proposition(variable, term)


@given(systems(exotic_names=True))
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_round_trip_of_generated_systems(system: ir.FuzzySystem) -> None:
    text = to_text(system)
    assert parse(text) == system
    # Canonical: printing the parsed system gives the same text again.
    assert to_text(parse(text)) == text


def test_round_trip_of_the_sketch() -> None:
    system = parse(SKETCH.read_text(), str(SKETCH))
    assert parse(to_text(system)) == system


@pytest.mark.parametrize(
    ("tree", "text"),
    [
        (ir.And(ir.Or(P("a", "x"), P("b", "y")), P("c", "z")), "(a is x or b is y) and c is z"),
        (ir.And(P("a", "x"), ir.And(P("b", "y"), P("c", "z"))), "a is x and (b is y and c is z)"),
        (ir.And(ir.And(P("a", "x"), P("b", "y")), P("c", "z")), "a is x and b is y and c is z"),
        (ir.Or(P("a", "x"), ir.And(P("b", "y"), P("c", "z"))), "a is x or b is y and c is z"),
        (ir.Or(P("a", "x"), ir.Or(P("b", "y"), P("c", "z"))), "a is x or (b is y or c is z)"),
        (ir.Not(ir.And(P("a", "x"), P("b", "y"))), "not (a is x and b is y)"),
        (ir.Not(ir.Not(P("a", "x"))), "not not a is x"),
        (ir.And(ir.Not(P("a", "x")), P("b", "y")), "not a is x and b is y"),
        (ir.Proposition("a", None, ("very", "any")), "a is very any"),
    ],
)
def test_expressions_get_only_the_parentheses_they_need(tree: ir.Expression, text: str) -> None:
    assert format_expression(tree) == text
    rule = (
        parse(
            "system s input a [0,1] term x triangle(0,0,1) end "
            "input b [0,1] term y triangle(0,0,1) end input c [0,1] term z triangle(0,0,1) end "
            "output o [0,1] term t triangle(0,0,1) default 0 end "
            f"rules r if {text} then o is t end"
        )
        .rule_blocks[0]
        .rules[0]
    )
    assert rule.antecedent == tree


@pytest.mark.parametrize(
    ("name", "printed"),
    [
        ("distance", "distance"),
        ("none", "none"),
        ("then", "`then`"),
        ("two words", "`two words`"),
        ("back`tick", "`back\\`tick`"),
        ("温度", "温度"),
        ("9lives", "`9lives`"),
        ("inf", "`inf`"),
    ],
)
def test_names_are_quoted_only_when_needed(name: str, printed: str) -> None:
    assert format_name(name) == printed


@pytest.mark.parametrize(
    ("value", "printed"),
    [(4.0, "4"), (-0.5, "-0.5"), (0.1, "0.1"), (1e-300, "1e-300"), (1e20, "1e+20"),
     (float("inf"), "inf"), (float("-inf"), "-inf"), (ir.NAN, "nan"),
     (1 / 3, "0.3333333333333333")],
)  # fmt: skip
def test_numbers_keep_full_precision(value: float, printed: str) -> None:
    assert format_number(value) == printed
    assert float(printed) == value or (value != value and printed == "nan")


def test_term_columns_are_aligned() -> None:
    text = to_text(parse(SKETCH.read_text()))
    lines = [line for line in text.splitlines() if line.strip().startswith("term ")]
    block = lines[:3]  # the terms of `distance`
    columns = {line.index(line.split()[2]) for line in block}
    assert len(columns) == 1


def test_fmt_keeps_comments_next_to_their_construct() -> None:
    source = (
        "# the header\n"
        "system s\n"
        "# about the input\n"
        "input a [0, 1]\n"
        "    term x triangle(0, 0, 1)  # the only term\n"
        "end\n"
        "output o [0, 1] term t triangle(0, 0, 1) default 0 end\n"
        "rules r\n"
        "    # the first rule\n"
        "    if a is x then o is t\n"
        "end\n"
        "# trailing words\n"
    )
    system, comments = parse_with_comments(source)
    text = to_text(system, comments)
    lines = text.splitlines()
    assert lines[0] == "# the header"
    assert lines[lines.index("input a [0, 1]") - 1] == "# about the input"
    assert "    term x  triangle(0, 0, 1)  # the only term" in lines
    assert lines[lines.index("    if a is x then o is t") - 1] == "    # the first rule"
    assert lines[-1] == "# trailing words"
    assert parse_with_comments(text)[0] == system
    assert to_text(*parse_with_comments(text)) == text


def test_fmt_command_rewrites_in_place_and_check_reports(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from fuzzc.cli import app

    path = tmp_path / "s.fz"
    path.write_text(SKETCH.read_text())
    runner = CliRunner()
    result = runner.invoke(app, ["fmt", "--check", str(path)])
    assert result.exit_code == 1 and f"would reformat {path}" in result.output
    assert path.read_text() == SKETCH.read_text()  # --check changes nothing
    assert runner.invoke(app, ["fmt", str(path)]).exit_code == 0
    assert parse(path.read_text()) == parse(SKETCH.read_text())
    assert "# fuzzylite Function term" in path.read_text()  # comments survive
    assert runner.invoke(app, ["fmt", "--check", str(path)]).exit_code == 0


def test_show_command_prints_tables() -> None:
    from typer.testing import CliRunner

    from fuzzc.cli import app

    result = CliRunner().invoke(app, ["show", str(SKETCH)])
    assert result.exit_code == 0, result.output
    for words in ("variables", "goal_distance", "trapezoid", "rule blocks", "far_fast", "safety"):
        assert words in result.output


UNNAMED = """system s

input a [0, 1]
    term x  triangle(0, 0, 1)
end

output o [0, 1]
    term t  triangle(0, 0, 1)
    aggregation maximum
    defuzzifier centroid resolution 1000
    default 0
end

rules
    conjunction minimum
    disjunction maximum
    implication minimum
    activation general
    if a is x then o is t
end

rules role advisory
    conjunction minimum
    disjunction maximum
    implication minimum
    activation general
    if a is x then o is t
end
"""


def test_unnamed_rule_blocks_print_as_plain_rules_and_round_trip() -> None:
    system = parse(UNNAMED)
    assert [(b.name, b.role) for b in system.rule_blocks] == [("", None), ("", "advisory")]
    assert to_text(system) == UNNAMED
    named = ir.RuleBlock(name="", rules=system.rule_blocks[0].rules)
    assert "\nrules\n" in to_text(ir.FuzzySystem(name="s", rule_blocks=(named,)))


FLL_DIMMER = REPO.parent / "shared" / "reference" / "fuzzylite" / "mamdani" / "simple_dimmer.fll"


@pytest.mark.skipif(not FLL_DIMMER.is_file(), reason=f"reference file not found: {FLL_DIMMER}")
def test_an_imported_unnamed_block_prints_as_rules_and_parses_back() -> None:
    from typer.testing import CliRunner

    from fuzzc.cli import app
    from fuzzc.interop import load

    result = CliRunner().invoke(app, ["import", str(FLL_DIMMER)])
    assert result.exit_code == 0, result.output
    text = result.output
    assert "\nrules\n" in text and "``" not in text
    system = parse(text)
    assert system == load(FLL_DIMMER) and system.rule_blocks[0].name == ""
    assert to_text(system) == text


_EVERY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)


def _same_float(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or (
        a == b and math.copysign(1, a) == math.copysign(1, b)
    )


@given(_EVERY_FLOAT)
@example(5e-324)  # the smallest subnormal: the learned weight hypothesis found
@example(2.2250738585e-313)
@example(-0.0)
@example(1e15)
@example(123456789012345678.0)
@example(-1.7976931348623157e308)
def test_every_float_prints_as_text_that_reads_back_to_it(value: float) -> None:
    text = format_number(value)
    system = parse(
        f"system s\ninput x [0, 1]\n    term a constant({text})\nend\n"
        f"rules\n    if x is a then x is a with {text}\nend\n"
    )
    (term,) = system.input("x").terms
    assert _same_float(term.params[0], value), text
    ((_, rule),) = list(system.rules())
    assert _same_float(rule.weight, value), text

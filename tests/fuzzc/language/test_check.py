"""The checker: each error and warning, located, with its hint."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from fuzzc import ir
from fuzzc.language.check import check, errors
from fuzzc.language.parser import parse
from tests.fuzzc.strategies import systems

HEADER = """system s
input distance [0, 10]
    term close triangle(0, 0, 5)
    term far   triangle(5, 10, 10)
end
input heading [-1, 1]
    term left  ramp(0, -1)
    term right ramp(0, 1)
end
output speed [0, 1]
    term slow triangle(0, 0, 1)
    term fast triangle(0, 1, 1)
    defuzzifier centroid
    default 0
end
"""
RULES = """rules r
    if distance is close then speed is slow
    if distance is far and heading is left then speed is fast
    if heading is right then speed is fast
end
"""


def diagnose(text: str) -> list[tuple[str, str, int, int, str | None]]:
    return [
        (
            d.severity,
            d.message,
            d.span.line if d.span else 0,
            d.span.column if d.span else 0,
            d.hint,
        )
        for d in check(parse(text, "t.fz"))
    ]


def only(text: str, severity: str = "error") -> tuple[str, int, int, str | None]:
    found = [d for d in diagnose(text) if d[0] == severity]
    assert len(found) == 1, found
    return found[0][1:]


def test_a_clean_system_has_no_diagnostics() -> None:
    assert diagnose(HEADER + RULES) == []


@given(systems(exotic_names=True))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_generated_systems_have_no_errors(system: ir.FuzzySystem) -> None:
    assert errors(check(system)) == []


def test_unknown_term_suggests_the_closest() -> None:
    text = HEADER + RULES.replace("distance is close then", "distance is clse then")
    message, line, column, hint = only(text)
    assert message == "unknown term 'clse' of variable 'distance'"
    assert (line, column) == (17, 8)
    assert hint == "did you mean 'close'?"


def test_unknown_variable_suggests_the_closest() -> None:
    text = HEADER + RULES.replace("if heading is right", "if headin is right")
    message, line, column, hint = only(text)
    assert message == "unknown variable 'headin'" and (line, column) == (19, 8)
    assert hint == "did you mean 'heading'?"


@pytest.mark.parametrize(
    ("replace", "message"),
    [
        ("term far   triangle(5, 10, 10)", "duplicate term of 'distance' 'close' (first at 3:5)"),
        ("input heading [-1, 1]", "duplicate variable 'distance' (first at 2:1)"),
    ],
)
def test_duplicates(replace: str, message: str) -> None:
    new = replace.replace("far  ", "close").replace("heading", "distance")
    text = HEADER.replace(replace, new) + "rules r if distance is close then speed is slow end"
    assert message in [d[1] for d in diagnose(text) if d[0] == "error"]


def test_duplicate_rule_names_and_blocks() -> None:
    text = HEADER + (
        "rules r rule a: if distance is close then speed is slow end\n"
        "rules r rule a: if distance is far then speed is fast end\n"
    )
    found = [d[1] for d in diagnose(text) if d[0] == "error"]
    assert "duplicate rule block 'r' (first at 16:1)" in found
    assert "duplicate rule name 'a' (first at 16:9)" in found


@pytest.mark.parametrize(
    ("term", "message"),
    [
        ("triangle(5, 0, 10)", "the points of a triangle must increase (a, b, c), got (5, 0, 10)"),
        ("trapezoid(0, 6, 5, 10)", "the points of a trapezoid must increase"),
        ("gaussian(5, 0)", "sigma must be > 0, not 0"),
        ("bell(5, -1, 2)", "width must be > 0, not -1"),
        ("triangle(0, 5)", "a triangle term takes 3 parameters (a, b, c), not 2"),
        ("triangle(11, 12, 13)", "lies entirely outside the universe [0, 10]"),
        ("gaussian(5, inf)", "sigma must be a finite number"),
        ("discrete((0, 0), (5, 1.5), (4, 0))", "the x values of a discrete term must increase"),
        ("constant(1)", "is a constant term, which only outputs can have"),
    ],
)
def test_invalid_parameters(term: str, message: str) -> None:
    text = HEADER.replace("triangle(5, 10, 10)", term) + RULES
    found = [d for d in diagnose(text) if d[0] == "error"]
    assert len(found) >= 1 and message in found[0][1], found
    assert found[0][2:4] == (4, 5)


@pytest.mark.parametrize(("universe", "word"), [("[5, 5]", "empty"), ("[10, 0]", "inverted")])
def test_empty_or_inverted_universe(universe: str, word: str) -> None:
    message, line, _, _ = only(HEADER.replace("[0, 10]", universe) + RULES)
    assert message == f"the universe of 'distance' is {word}: {universe}" and line == 2


def test_an_output_in_a_condition_is_an_error_with_the_fuzzylite_hint() -> None:
    text = HEADER + RULES.replace("if heading is right", "if speed is slow")
    message, line, column, hint = only(text)
    assert message == "'speed' is an output: conditions can only read inputs"
    assert (line, column) == (19, 8) and hint is not None and "fuzzylite allows" in hint


def test_a_conclusion_on_an_input_is_an_error() -> None:
    text = HEADER + RULES.replace("then speed is slow", "then heading is left")
    message, _, _, _ = only(text)
    assert message == "'heading' is an input: a conclusion must be about an output"


def test_bindings_to_nothing() -> None:
    text = (
        HEADER.replace("system s", 'system s\nenvironment "fuzzc/DynamicNav-v0"')
        .replace("input distance [0, 10]", "input distance [0, 10] from goal_distanse")
        .replace("output speed [0, 1]", "output speed [0, 1] to action 5")
        + RULES
    )
    found = {d[1]: d[4] for d in diagnose(text) if d[0] == "error"}
    key = "input 'distance' reads feature 'goal_distanse', which fuzzc/DynamicNav-v0 does not have"
    assert found[key] == "did you mean 'goal_distance'?"
    assert any("acts on action 5, but fuzzc/DynamicNav-v0 has 2" in m for m in found)


def test_unknown_environment() -> None:
    text = HEADER.replace("system s", 'system s environment "fuzzc/DynamicNav-v1"') + RULES
    message, _, _, hint = only(text)
    assert message == "unknown environment 'fuzzc/DynamicNav-v1'"
    assert hint == "did you mean 'fuzzc/DynamicNav-v0'?"


def test_duplicate_action_indices() -> None:
    text = (
        HEADER.replace("output speed [0, 1]", "output speed [0, 1] to action 0")
        + "output turn [0, 1] to action 0 term t triangle(0, 0, 1)\n"
        + "    defuzzifier centroid default 0 end\n"
        + RULES.replace("then speed is slow", "then speed is slow and turn is t")
    )
    message, _, _, _ = only(text)
    assert message == "outputs 'speed' and 'turn' both act on action 0"


def test_safety_on_unknown_output_and_on_an_input() -> None:
    text = HEADER + RULES + "safety\n    sped <= 0.5\n    heading >= 0\nend\n"
    found = [(d[1], d[2], d[4]) for d in diagnose(text) if d[0] == "error"]
    assert found == [
        ("safety limit on unknown output 'sped'", 22, "did you mean 'speed'?"),
        (
            "safety limit on unknown output 'heading'",
            23,
            "'heading' is an input; safety limits bound outputs (actions)",
        ),
    ]


def test_linear_terms_need_one_coefficient_per_input() -> None:
    text = HEADER.replace(
        "    term fast triangle(0, 1, 1)\n    defuzzifier centroid",
        "    term fast linear(1, 2)\n    defuzzifier weighted_average",
    ).replace("term slow triangle(0, 0, 1)", "term slow constant(0)")
    message, line, _, _ = only(text + RULES)
    assert message.startswith("term 'fast' of 'speed' has 2 coefficients; it needs 3")
    assert line == 12


def test_function_formulas_are_validated() -> None:
    pytest.importorskip("fuzzc.language.formula")
    text = HEADER.replace(
        "    term fast triangle(0, 1, 1)\n    defuzzifier centroid",
        '    term fast function("1 + * distance")\n    defuzzifier weighted_average',
    ).replace("term slow triangle(0, 0, 1)", "term slow constant(0)")
    message, line, _, _ = only(text + RULES)
    assert message.startswith("term 'fast' of 'speed': the formula does not parse")
    assert line == 12


def test_integral_defuzzifier_on_takagi_sugeno_terms() -> None:
    text = HEADER.replace("term slow triangle(0, 0, 1)", "term slow constant(0)")
    message, _, _, hint = only(text + RULES)
    assert "centroid integrates membership functions" in message
    assert hint == "use `defuzzifier weighted_average` for Takagi-Sugeno outputs"


def test_unused_terms_are_warned() -> None:
    text = HEADER + RULES.replace("if heading is right then speed is fast\n", "")
    message, line, column, _ = only(text, "warning")
    assert (message, line, column) == ("term 'right' of 'heading' is used by no rule", 8, 5)


def test_gaps_in_an_input_universe_are_warned_with_the_interval() -> None:
    text = HEADER.replace("triangle(0, 0, 5)", "triangle(0, 0, 7.5)").replace(
        "triangle(5, 10, 10)", "trapezoid(8, 9, 10, 10)"
    )
    message, line, _, _ = only(text + RULES, "warning")
    assert message == "[7.5, 8] of 'distance' is covered by no term" and line == 2


def test_rules_that_can_never_fire() -> None:
    text = HEADER + RULES.replace(
        "if heading is right then",
        "if distance is close and distance is far and heading is right then",
    )
    message, line, _, hint = only(text, "warning")
    assert message == "this rule can never fire: 'close' and 'far' of 'distance' never overlap"
    assert line == 19 and hint is not None and "'or'" in hint


def test_a_term_with_no_membership_makes_its_rules_dead() -> None:
    text = HEADER.replace(
        "term far   triangle(5, 10, 10)", "term far   triangle(5, 10, 10) height 0"
    )
    found = [d[1] for d in diagnose(text + RULES) if d[0] == "warning"]
    assert (
        "this rule can never fire: term 'far' of 'distance' is zero everywhere on its universe"
        in found
    )


def test_same_condition_different_conclusion() -> None:
    text = HEADER + RULES.replace(
        "if heading is right then speed is fast", "if distance is close then speed is fast"
    )
    # `right` is unused now too; the conflict is the warning on line 19.
    found = [d for d in diagnose(text) if d[0] == "warning" and d[2] == 19]
    assert found and found[0][1] == (
        "this rule has the same condition as the rule at 17:5 but concludes differently"
    )


def test_and_without_a_conjunction_operator() -> None:
    text = HEADER + RULES.replace("rules r\n", "rules r\n    conjunction none\n")
    message, _, _, _ = only(text)
    assert message == "this rule uses 'and' but block 'r' has `conjunction none`"


def test_a_safety_condition_needs_the_operator_of_the_first_block() -> None:
    """Conditions are evaluated with the first block's operators: none there is an error."""
    safety = "safety\n    if distance is close or heading is left then speed <= 0.5\nend\n"
    text = HEADER + RULES.replace("rules r\n", "rules r\n    disjunction none\n") + safety
    message, line, column, hint = only(text)
    assert message == (
        "this safety condition uses 'or' but rule block 'r', whose operators the conditions "
        "use, has `disjunction none`"
    )
    assert text.splitlines()[line - 1][column - 1 :].startswith("distance is close or")
    assert hint == "declare a disjunction in rule block 'r', e.g. `disjunction maximum`"
    assert diagnose(HEADER + RULES + safety) == []


def test_diagnostics_come_in_source_order() -> None:
    text = HEADER.replace("gaussian", "") + RULES.replace("clse", "").replace(
        "if distance is close then speed is slow", "if distance is clse then speed is slw"
    )
    lines = [d[2] for d in diagnose(text)]
    assert lines == sorted(lines)


def test_check_command_exit_codes_and_summary(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from fuzzc.cli import app

    clean, warned = tmp_path / "clean.fz", tmp_path / "warned.fz"
    clean.write_text(HEADER + RULES)
    warned.write_text(HEADER + RULES.replace("if heading is right then speed is fast\n", ""))
    runner = CliRunner()
    result = runner.invoke(app, ["check", str(clean), str(warned)])
    assert result.exit_code == 0
    assert "2 files checked: 0 errors, 1 warning" in result.output
    assert f"{warned}:8:5: warning: term 'right' of 'heading' is used by no rule" in result.output
    assert runner.invoke(app, ["check", "--strict", str(warned)]).exit_code == 1
    broken = tmp_path / "broken.fz"
    broken.write_text(HEADER + RULES.replace("is close then", "is clse then"))
    result = runner.invoke(app, ["check", str(broken)])
    assert result.exit_code == 1 and "did you mean 'close'?" in result.output


def test_shipped_rule_files_are_clean() -> None:
    repo = Path(__file__).resolve().parents[3]
    for path in sorted((repo / "rules").glob("*.fz")):
        diagnostics = check(parse(path.read_text(), str(path)))
        assert diagnostics == [], (path, [d.message for d in diagnostics])


TAKAGI_SUGENO = """system s
input distance [0, 10]
    term close triangle(0, 0, 5)
    term far   triangle(5, 10, 10)
end
input rate [-1, 1]
end
input bare [-1, 1]
end
output speed [0, 1]
    term slow linear(distance=0, rate=0.5, bare=0, constant=0)
    term fast function("0.1 * bare")
    defuzzifier weighted_average
    default 0
end
rules r
    if distance is close then speed is slow
    if distance is far then speed is fast
end
"""


def test_inputs_read_by_linear_and_function_conclusions_are_used() -> None:
    # `rate` is read by the linear term, `bare` by the formula: neither needs terms or a
    # condition of its own (no workaround term covering the whole universe).
    assert diagnose(TAKAGI_SUGENO) == []


def test_an_input_read_only_by_an_unconcluded_or_zero_coefficient_term_is_unused() -> None:
    text = TAKAGI_SUGENO.replace("rate=0.5", "rate=0").replace('"0.1 * bare"', '"0.1"')
    text = text.replace("input rate [-1, 1]", "input rate [-1, 1] term r triangle(-1, 0, 1)")
    warnings = [(d[1], d[2]) for d in diagnose(text) if d[0] == "warning"]
    assert warnings == [("input 'rate' is used by no rule", 6), ("input 'bare' has no terms", 8)]


def test_unused_terms_of_an_input_read_by_a_linear_conclusion_are_still_warned() -> None:
    text = TAKAGI_SUGENO.replace("input rate [-1, 1]", "input rate [-1, 1] term r ramp(0, 1)")
    message, line, _, _ = only(text, "warning")
    assert (message, line) == ("term 'r' of 'rate' is used by no rule", 6)


def test_an_empty_takagi_sugeno_universe_is_a_warning() -> None:
    # MATLAB's juggler.fis has a Sugeno output with Range=[0 0]: weighted defuzzifiers never
    # sample the universe, so inference is unaffected.
    text = TAKAGI_SUGENO.replace("output speed [0, 1]", "output speed [0, 0]")
    text = text.replace('function("0.1 * bare")', "constant(0.7)")
    message, line, _, hint = only(text.replace("bare=0", "bare=1"), "warning")
    assert message == (
        "the universe of 'speed' is empty; Takagi-Sugeno outputs do not use it, "
        "but learning and plotting do"
    )
    assert line == 10 and hint is not None
    assert errors(check(parse(text.replace("weighted_average", "weighted_sum")))) == []


def test_an_empty_universe_is_still_an_error_for_integral_outputs() -> None:
    text = HEADER.replace("output speed [0, 1]", "output speed [0, 0]") + RULES
    message, line, _, _ = only(text)
    assert (message, line) == ("the universe of 'speed' is empty: [0, 0]", 10)


def test_unnamed_rule_blocks_are_not_duplicates() -> None:
    text = HEADER + RULES.replace("rules r", "rules") + RULES.replace("rules r", "rules")
    assert not [d for d in diagnose(text) if "duplicate" in d[1]]

"""Hostile sizes: thousands of diagnostics, deep parentheses, Python-only numbers."""

from __future__ import annotations

import math
import time

import pytest

from fuzzc.errors import Diagnostic, FuzzcError, _line_starts, source_line
from fuzzc.interop import fis, fll
from fuzzc.ir import Span
from fuzzc.language.numbers import parse_number
from fuzzc.language.parser import parse

HEAD = """\
system s
input x [0, 1]
    term a triangle(0, 0.5, 1)
end
output y [0, 1]
    term b triangle(0, 0.5, 1)
    defuzzifier centroid
    default 0
end
rules
    if """
TAIL = " then y is b\nend\n"


def test_rendering_many_diagnostics_scans_the_source_once() -> None:
    # `fuzzc check` on a 5 MB file with 7,800 warnings rendered each by splitting the whole
    # source again: 54 s of CPU there, against 0.03 s now (/tmp bench in the report).
    source = "".join(f"line {i} " + "x" * 60 + "\n" for i in range(40_000))  # 2.7 MB
    diagnostics = [
        Diagnostic("warning", "w", Span("f.fz", 1 + (i * 7) % 40_000, 3, None, None))
        for i in range(2_000)
    ]
    _line_starts.cache_clear()
    started = time.process_time()
    rendered = [d.render(source) for d in diagnostics]
    elapsed = time.process_time() - started
    assert _line_starts.cache_info().misses == 1  # one scan for all 2,000
    assert rendered[1] == ("f.fz:8:3: warning: w\n  8 | line 7 " + "x" * 60 + "\n    |   ^")
    assert elapsed < 2.0  # about 0.01 s; splitting per diagnostic took about 20 s here


def test_source_lines_are_the_lexers_lines() -> None:
    text = "a\r\nb\x0cc\nd"  # a form feed is whitespace to the lexer, not a line break
    assert [source_line(text, n) for n in range(0, 5)] == [None, "a", "b\x0cc", "d", None]
    assert source_line("", 1) is None and source_line("x\n", 2) is None


def test_a_long_line_shows_a_window_around_the_column() -> None:
    line = "a" * 1000 + "B" + "c" * 1000
    (shown, caret) = Diagnostic("error", "e", Span("f", 1, 1001)).render(line).splitlines()[1:]
    assert shown.startswith("  1 | ...a") and shown.endswith("c...")
    assert shown[caret.index("^")] == "B"


def _right_nested(levels: int) -> str:
    return "(x is a and " * levels + "x is a" + ")" * levels


def _negated(levels: int) -> str:
    return "not (" * levels + "x is a" + ")" * levels


@pytest.mark.parametrize(
    ("condition", "parentheses"),
    [(_right_nested(20_000), 201), (_negated(20_000), 200)],
    ids=["right-nested-and", "not-parenthesis"],
)
def test_deep_conditions_stop_at_the_first_level_too_deep(condition: str, parentheses: int) -> None:
    started = time.process_time()
    with pytest.raises(FuzzcError) as caught:
        parse(HEAD + condition + TAIL, "deep.fz")
    assert time.process_time() - started < 5.0  # about 0.1 s; 24 s of CPU before
    error = caught.value
    assert error.message == "this condition nests more than 200 levels deep"
    assert error.span.line == 11
    assert (HEAD.splitlines()[-1] + condition)[: error.span.column].count("(") == parentheses


@pytest.mark.parametrize("levels", [198, 199, 200, 201])
def test_the_lexer_refuses_only_what_the_parser_refuses(levels: int) -> None:
    # And(x, And(x, ...)) over `levels` parentheses is levels + 1 deep; Not^levels(x) is
    # levels + 1 deep too: more than 200 is an error, whoever finds it
    for condition in (_right_nested(levels), _negated(levels)):
        if levels + 1 > 200:
            with pytest.raises(FuzzcError, match="nests more than 200 levels deep"):
                parse(HEAD + condition + TAIL)
        else:
            assert parse(HEAD + condition + TAIL).rule_blocks[0].rules[0].antecedent


def test_parentheses_around_one_proposition_cost_nothing() -> None:
    started = time.process_time()
    system = parse(HEAD + "(" * 20_000 + "x is a" + ")" * 20_000 + TAIL)
    assert time.process_time() - started < 5.0
    assert system.rule_blocks[0].rules[0].antecedent.variable == "x"


@pytest.mark.parametrize("text", ["1_0", "1__0", "١٢", " 3", "3 ", "0x10", "1e", "infinit", ""])
def test_python_only_numbers_are_not_numbers(text: str) -> None:
    with pytest.raises(ValueError):
        parse_number(text)


@pytest.mark.parametrize(
    ("text", "value"),
    [("1", 1.0), ("-2.5", -2.5), (".5", 0.5), ("1e-3", 1e-3), ("5.", 5.0), ("-Inf", -math.inf)],
)
def test_documented_numbers_read(text: str, value: float) -> None:
    assert parse_number(text) == value
    assert math.isnan(parse_number("NaN"))


def test_1_0_is_an_error_in_every_format() -> None:
    with pytest.raises(FuzzcError):
        parse(HEAD.replace("[0, 1]", "[0, 1_0]", 1) + "x is a" + TAIL)
    with pytest.raises(FuzzcError):  # other scripts' digits are not read as numbers either
        parse(HEAD.replace("[0, 1]", "[0, ١]", 1) + "x is a" + TAIL)
    text = "Engine: e\nInputVariable: x\n  range: 0 1_0\n"
    with pytest.raises(FuzzcError, match="expected a number, found '1_0'") as caught:
        fll.read(text, "e.fll")
    assert (caught.value.span.line, caught.value.span.column) == (3, 12)
    with pytest.raises(FuzzcError, match="1_0"):
        fis.read("[System]\nName='s'\n[Input1]\nName='x'\nRange=[0 1_0]\n", "s.fis")

"""Bad input never crashes or hangs: a located FuzzcError, or a correct result.

The corpus in tests/fuzzc/language/corpus/ holds broken files, each with the location and words
of the one error it must give. A hypothesis fuzz test feeds random text and random edits of a valid
file through parse() + check() and accepts nothing but located FuzzcErrors.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from fuzzc.api import read_source
from fuzzc.cli import app
from fuzzc.errors import FuzzcError
from fuzzc.language.check import check
from fuzzc.language.parser import MAX_EXPRESSION_DEPTH, parse

CORPUS = Path(__file__).parent / "corpus"
REPO = Path(__file__).resolve().parents[3]

# file -> (line, column, words the message must contain)
EXPECTED = {
    "empty.fz": (1, 1, "empty file: expected 'system NAME'"),
    "only_comment.fz": (2, 1, "empty file"),
    "no_header.fz": (1, 1, "unexpected 'input'; expected 'system'"),
    "unterminated_block.fz": (
        5, 1, "unterminated block 'input distance' opened at 2:1: expected 'end'"
    ),
    "unterminated_at_eof.fz": (4, 1, "unterminated block 'input distance' opened at 2:1"),
    "unterminated_string.fz": (1, 10, "unterminated string"),
    "missing_term.fz": (5, 13, "expected a term name after 'is', found 'then'"),
    "missing_conclusion.fz": (5, 1, "expected a conclusion after 'then', found 'end'"),
    "misspelled_keyword.fz": (5, 15, "expected 'then' after the condition, found name 'thn'"),
    "stray_character.fz": (2, 17, "unexpected character '@'"),
    "unknown_term_kind.fz": (3, 16, "unknown kind of term 'triangel'"),
    "missing_default.fz": (2, 8, "output 'o' has no default value"),
    "duplicate_setting.fz": (3, 10, "'unit' is given twice for input 'd' (first at 2:22)"),
    "bad_keyword_argument.fz": (3, 29, "a gaussian term has no parameter 'sigm'"),
    "fractional_action.fz": (2, 27, "an action index must be a whole number, not 1.5"),
    "strict_comparison_in_safety.fz": (3, 7, "a safety limit is `<=` or `>=`, not `<`"),
    # Typical typos: each message names only what can really come next, in words.
    "missing_comma_in_arguments.fz": (
        3, 29, "expected ',' or ')' after an argument of triangle(...), found number 1"
    ),
    "missing_closing_parenthesis.fz": (
        4, 5, "expected ',' or ')' after an argument of triangle(...), found 'term'"
    ),
    "missing_opening_parenthesis.fz": (3, 22, "expected '(' after 'term lo triangle'"),
    "missing_kind_of_term.fz": (3, 13, "expected the kind of term after 'term lo', found '('"),
    "missing_equals_in_keyword_argument.fz": (
        3, 37, "expected '=' after the parameter name 'sigma' in gaussian(...)"
    ),
    "missing_then.fz": (5, 15, "expected 'then' after the condition, found name 'o'"),
    "missing_is.fz": (5, 10, "expected 'is' after 'd', found name 'x'"),
    "equals_for_is.fz": (5, 10, "expected 'is' after 'd', found '='"),
    "number_for_variable_name.fz": (2, 7, "expected a name after 'input', found number 5"),
    "number_for_term_name.fz": (5, 13, "expected a term name after 'is', found number 1"),
    "missing_universe.fz": (3, 5, "expected the universe [lowest, highest] after 'input d'"),
    "missing_comma_in_universe.fz": (
        2, 12, "expected ',' between the bounds of the universe of 'd', found number 10"
    ),
    "missing_default_value.fz": (4, 1, "expected a number after 'default', found 'end'"),
    "unclosed_parenthesis_in_condition.fz": (
        5, 16, "expected ')' to close the '(' at 5:8, found 'then'"
    ),
    "misspelled_setting.fz": (
        3, 5, "expected a term, a setting or 'end' in 'input d', found name 'unti'"
    ),
    "rule_without_if.fz": (
        5, 5, "expected a rule (if ...), a setting or 'end' in 'rules r', found name 'd'"
    ),
    "two_conclusions_without_and.fz": (
        5, 27, "expected 'and' (another conclusion), 'with' (a weight), the next rule or 'end'"
    ),
}  # fmt: skip

# Hints that go with some of the corpus messages.
HINTS = {
    "misspelled_keyword.fz": "did you mean 'then'?",
    "misspelled_setting.fz": "did you mean 'unit'?",
    "equals_for_is.fz": "write `d is ...`, not `=`",
    "missing_comma_in_arguments.fz": "separate the arguments with commas",
    "missing_universe.fz": "e.g. `input d [0, 10]`",
}


def test_every_corpus_file_has_an_expectation() -> None:
    assert sorted(p.name for p in CORPUS.glob("*.fz")) == sorted(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_corpus_file_gives_one_located_error(name: str) -> None:
    line, column, words = EXPECTED[name]
    path = CORPUS / name
    with pytest.raises(FuzzcError) as raised:
        parse(read_source(path), str(path))
    err = raised.value
    assert err.span is not None and (err.span.line, err.span.column) == (line, column), err
    assert words in err.message
    assert err.span.file == str(path) and err.source is not None


@pytest.mark.parametrize("name", sorted(HINTS))
def test_corpus_hints(name: str) -> None:
    path = CORPUS / name
    with pytest.raises(FuzzcError) as raised:
        parse(read_source(path), str(path))
    assert raised.value.hint is not None and HINTS[name] in raised.value.hint


def test_syntax_errors_name_only_what_can_come_next() -> None:
    # LALR's table after `0.5` lists whatever may follow a number anywhere (Takagi-Sugeno
    # types, comparisons, `activation`, ...); the message must not.
    text = "system x\ninput a [0, 1]\n  term lo triangle(0, 0.5 1)\nend\n"
    with pytest.raises(FuzzcError) as raised:
        parse(text)
    assert raised.value.message == (
        "expected ',' or ')' after an argument of triangle(...), found number 1"
    )
    with pytest.raises(FuzzcError) as raised:
        parse("system x\ninput a [0, 1]\n  term lo triangle(0; 0.5, 1)\nend\n")
    assert raised.value.message == "unexpected character ';'"
    assert raised.value.hint == "expected ')' or ','"
    for name in EXPECTED:
        path = CORPUS / name
        with pytest.raises(FuzzcError) as raised:
            parse(read_source(path), str(path))
        shown = raised.value.message + (raised.value.hint or "")
        assert "Takagi-Sugeno" not in shown and " or ..." not in shown, name


def test_the_cli_prints_one_located_error_and_exits_1() -> None:
    path = CORPUS / "missing_term.fz"
    result = CliRunner().invoke(app, ["check", str(path)])
    assert result.exit_code == 1
    assert f"{path}:5:13: error: expected a term name after 'is'" in result.output
    assert "Traceback" not in result.output
    assert "^^^^" in result.output


def test_binary_garbage_is_not_a_text_file(tmp_path: Path) -> None:
    path = tmp_path / "garbage.fz"
    path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(FuzzcError, match="not a text file"):
        read_source(path)


def test_control_characters_are_reported_with_a_hint() -> None:
    with pytest.raises(FuzzcError) as raised:
        parse("system s\n\x00\x01")
    assert raised.value.span.line == 2 and "U+0000" in raised.value.message
    assert raised.value.hint == "is this a text file? .fz files are UTF-8 text"


def test_huge_and_non_finite_numbers() -> None:
    s = parse(
        "system s input a [0, 1e999] term x triangle(-inf, nan, 1e-999) end\n"
        "output o [0, 1] term t triangle(0, 0, 1) defuzzifier centroid default 0 end\n"
        "rules r if a is x then o is t end"
    )
    messages = [d.message for d in check(s) if d.severity == "error"]
    assert "the universe of 'a' must be finite, not [0, inf]" in messages
    with pytest.raises(FuzzcError, match="must be a whole number"):
        parse("system s output o [0, 1] to action " + "9" * 5000 + " default 0 end")
    with pytest.raises(FuzzcError, match="resolution must be a whole number"):
        parse("system s output o [0, 1] defuzzifier centroid resolution 1e400 default 0 end")


def test_unicode_names_parse() -> None:
    s = parse(
        "system Système input température [0, 40] term chaud triangle(20, 40, 40) end\n"
        "output 速度 [0, 1] term 快 triangle(0, 1, 1) defuzzifier centroid default 0 end\n"
        "rules r if température is chaud then 速度 is 快 end"
    )
    assert s.inputs[0].name == "température" and s.outputs[0].terms[0].name == "快"


HEADER = (
    "system s input a [0, 1] term x triangle(0, 0, 1) end\n"
    "output o [0, 1] term t triangle(0, 0, 1) defuzzifier centroid default 0 end\n"
)


def test_deep_parentheses_are_fine() -> None:
    depth = 5000
    s = parse(HEADER + f"rules r if {'(' * depth}a is x{')' * depth} then o is t end")
    assert check(s) == []


@pytest.mark.parametrize(
    "condition",
    [
        "not " * 5000 + "a is x",
        "(" * 2500 + "a is x" + " and a is x)" * 2500,
        " and ".join(["a is x"] * 5000),
    ],
    ids=["not", "nested-and", "long-chain"],
)
def test_deep_expressions_give_a_clear_error(condition: str) -> None:
    with pytest.raises(FuzzcError, match=f"nests more than {MAX_EXPRESSION_DEPTH} levels") as r:
        parse(HEADER + f"rules r if {condition} then o is t end")
    assert r.value.span is not None and r.value.span.line == 3


def test_ten_megabytes_of_comments_parse_quickly() -> None:
    text = HEADER + ("# " + "x" * 78 + "\n") * (10 * 2**20 // 81)
    start = time.perf_counter()
    assert parse(text).inputs[0].name == "a"
    assert time.perf_counter() - start < 20


def test_ten_megabyte_lines_fail_fast_or_parse() -> None:
    start = time.perf_counter()
    with pytest.raises(FuzzcError):
        parse(HEADER + "rules r if " + "@" * (10 * 2**20) + " end")
    # One 10 MB name is a valid (if silly) system with nothing in it.
    assert len(parse("system " + "a" * (10 * 2**20)).name) == 10 * 2**20
    assert time.perf_counter() - start < 20


VALID = (REPO / "docs" / "syntax-sketch.fz").read_text()


@st.composite
def edits(draw: st.DrawFn) -> str:
    """The sketch with a few random deletions, insertions and swaps of characters."""
    text = VALID
    for _ in range(draw(st.integers(1, 4))):
        at = draw(st.integers(0, len(text)))
        action = draw(st.sampled_from(["delete", "insert", "cut"]))
        if action == "delete":
            text = text[:at] + text[at + draw(st.integers(1, 5)) :]
        elif action == "insert":
            piece = draw(
                st.sampled_from(
                    [
                        "(",
                        ")",
                        " and",
                        " or",
                        "end",
                        "\n",
                        '"',
                        "`",
                        "is",
                        "not",
                        "1e999",
                        "nan",
                        ",",
                        "[",
                        "]",
                        "\x00",
                        "é",
                        "#",
                    ]
                )
            )
            text = text[:at] + piece + text[at:]
        else:
            text = text[:at]
    return text


@given(st.one_of(edits(), st.text(max_size=300)))
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_only_located_fuzzc_errors_escape(text: str) -> None:
    try:
        system = parse(text, "fuzz.fz")
        check(system)
    except FuzzcError as err:
        assert err.span is not None and err.span.file == "fuzz.fz"
        assert err.render()  # rendering the excerpt must not fail either


def test_an_endless_file_is_refused_after_a_bounded_read(tmp_path: Path) -> None:
    # `fuzzc check /dev/zero` used to read without end; the limit applies while reading
    from fuzzc.language import source

    with pytest.raises(FuzzcError, match="too large to be a rule file"):
        source.read_bytes("/dev/zero", limit=1 << 20)
    big = tmp_path / "big.fz"
    big.write_bytes(b"#" * (2 << 20))
    with pytest.raises(FuzzcError, match=r"big.fz: too large to be a rule file \(more than 1 MiB"):
        source.read_bytes(big, limit=1 << 20)
    assert source.read_bytes(big, limit=2 << 20) == b"#" * (2 << 20)


def test_check_of_dev_zero_stops_with_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    from fuzzc.language import source

    monkeypatch.setattr(source, "MAX_SOURCE_BYTES", 1 << 20)
    monkeypatch.setattr(source.read_bytes, "__defaults__", (1 << 20,))
    result = CliRunner().invoke(app, ["check", "/dev/zero"])
    assert result.exit_code != 0
    assert "too large to be a rule file" in result.output
    assert "Traceback" not in result.output

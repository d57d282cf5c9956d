"""Runs of plain rule lines reach the parser as one token (the lexer scans line after line):
the IR, every span, the comments `fuzzc fmt` keeps and every error are the grammar's own."""

from __future__ import annotations

import pytest

from fuzzc.errors import FuzzcError
from fuzzc.language.lexer import FzLexer
from fuzzc.language.parser import _parser, parse, parse_with_comments
from tests.fuzzc.language.test_parser import grammar_only, spans

HEAD = (
    "system s\n"
    "input a [0, 1] term x triangle(0, 0, 1) term w triangle(0, 1, 1) end\n"
    "input b [0, 1] term y triangle(0, 0, 1) end\n"
    "output o [0, 1] term t triangle(0, 0, 1) term u triangle(0, 1, 1) default 0 end\n"
)
RULES = (
    "rules r\n"
    "    if a is x then o is t\n"
    "    if a is w and b is y then o is u with 0.5\n"
    "\n"
    "\t\tIF b is not y THEN o is t learn\n"
    "    # a comment on its own line ends a run\n"
    "    rule named: if a is x or b is y then o is u\n"
    "    if a is w then o is t  # a comment after a rule ends it too\n"
    "    if a is x then o is u\n"
    "    disabled if a is w then o is u\n"
    "    if (a is x) then o is t\n"
    "    if a is very w then o is t\n"
    "    if a is x then\n"
    "        o is u\n"
    "    if a is any and b is y then o is t\n"
    "end\n"
)


def _both(text: str) -> None:
    fast, fast_comments = parse_with_comments(text, "r.fz")
    with grammar_only():
        slow, slow_comments = parse_with_comments(text, "r.fz")
    assert fast == slow
    assert list(spans(fast)) == list(spans(slow))
    assert fast_comments == slow_comments


def test_runs_of_rules_mean_what_the_grammar_means() -> None:
    _both(HEAD + RULES)
    _both((HEAD + RULES).replace("\n", "\r\n"))  # Windows line ends
    _both(HEAD + RULES.replace("\n", "\n\n\n"))  # blank lines inside runs


def test_one_token_carries_a_run(monkeypatch: pytest.MonkeyPatch) -> None:
    lengths: list[int] = []
    original = FzLexer.lex

    def lex(self, lexer_state, parser_state):  # type: ignore[no-untyped-def]
        for token in original(self, lexer_state, parser_state):
            if token.type == "FAST_RULE":
                lengths.append(len(token.value))
            yield token

    monkeypatch.setattr(FzLexer, "lex", lex)
    _parser.cache_clear()  # a parser built with the counting lexer
    try:
        system = parse(HEAD + RULES, "r.fz")
    finally:
        monkeypatch.undo()
        _parser.cache_clear()
    assert len(system.rule_blocks[0].rules) == 11
    # runs: 3 rules up to the comment line; `rule named` and the next, up to the comment after
    # it; then single rules between the lines the grammar takes
    assert lengths == [3, 2, 1, 1, 1]


# What these gave before runs were one token (single rules were already tokens of their own).
@pytest.mark.parametrize(
    ("line", "message"),
    [
        (
            "    if a is x then o is\n",  # `end` is read as the term, so the block never ends
            "r.fz:10:1: error: unterminated block 'rules r' opened at 5:1: expected 'end'",
        ),
        (
            "    if a is q then o is t\n    iff a is x then o is t\n",
            "r.fz:9:5: error: expected a rule (if ...), a setting or 'end' in 'rules r', "
            "found name 'iff'",
        ),
        (
            "    if a is x then o is t with\n",
            "r.fz:9:1: error: expected a number after 'with', found 'end'",
        ),
        (
            "    if a is x then o is t\n    if a is x then o is t\nend\nend\n",
            "r.fz:11:1: error: unexpected 'end'; expected a block (input, output, rules, safety) "
            "or the end of the file",
        ),
        (
            "    if a is x then o is t\n    if a is\n",
            "r.fz:10:1: error: expected a term name after 'is', found 'end'",
        ),
    ],
)
def test_an_error_after_a_run_is_where_it_was(line: str, message: str) -> None:
    text = HEAD + "rules r\n    if a is x then o is t\n    if a is w then o is u\n" + line + "end\n"
    with pytest.raises(FuzzcError) as raised:
        parse(text, "r.fz")
    assert raised.value.render().splitlines()[0] == message

"""A fast contextual lexer for the .fz grammar, plugged into Lark's LALR parser.

Lark's own contextual lexer tries each terminal of the parser state in turn and matches the
whitespace between tokens separately; on 10,000-rule files that was half the parse time. This
lexer scans with one master regular expression and then asks the parser which terminal the word
can be *here*: a word that spells a keyword is that keyword where the grammar accepts it and a
name elsewhere (`term none constant(0)`, `then turn is none`), exactly as Lark's contextual
lexer decides. The grammar file stays the single definition of the terminals: which terminals
a word can be is found by matching it against their patterns.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

from lark.exceptions import UnexpectedCharacters
from lark.lexer import Lexer, LexerState, Token

from fuzzc.rule_scanner import scan_rule

# What the master expression recognises; the grammar's terminals then classify WORD and SYMBOL.
_MASTER = re.compile(
    r"""
    (?P<SPACE>[ \t\f\r\n\ufeff]+)
  | (?P<COMMENT>\#[^\n]*)
  | (?P<QUOTED_NAME>`(?:[^`\\\n]|\\.)*`)
  | (?P<STRING>"(?:[^"\\\n]|\\.)*")
  | (?P<SIGNED_SPECIAL>[+-](?i:inf(?:inity)?|nan)(?!\w))
  | (?P<NUMBER>[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<WORD>(?!\d)\w+(?:\.\w+)*)
  | (?P<SYMBOL><=|>=|==|!=|[<>\[\](),:=])
    """,
    re.VERBOSE,
)
_FIXED_TYPES = {"QUOTED_NAME": "QUOTED_NAME", "STRING": "STRING", "NUMBER": "NUMBER"}


class FzLexer(Lexer):
    """Lark custom lexer (interface 2: it sees the parser state)."""

    __future_interface__ = 2

    def __init__(self, lexer_conf: Any) -> None:
        ignored = set(lexer_conf.ignore)
        self._terminals = [
            (
                t.name,
                re.compile(t.pattern.to_regexp(), re.IGNORECASE if "i" in t.pattern.flags else 0),
            )
            for t in lexer_conf.terminals
            if t.name not in ignored and t.name not in ("COMMENT",)
        ]
        self._kinds: dict[str, tuple[str, ...]] = {}
        # Set by the parser to collect comments (for `fuzzc fmt`); None ignores them.
        self.comments: list[Token] | None = None
        # Set by the parser: the file name for spans of fast-path rules, and the depth limit.
        self.file = "<string>"
        self.max_depth = 200
        self.fast_rules = True

    def _candidates(self, text: str) -> tuple[str, ...]:
        """The terminals `text` could be, keywords before NAME."""
        kinds = self._kinds.get(text)
        if kinds is None:
            matching = [name for name, regex in self._terminals if regex.fullmatch(text)]
            matching.sort(key=lambda name: name in ("NAME", "QUOTED_NAME"))
            kinds = self._kinds[text] = tuple(matching)
        return kinds

    def lex(self, lexer_state: LexerState, parser_state: Any) -> Iterator[Token]:
        text_slice = lexer_state.text
        text: str = text_slice.text
        position, end = text_slice.start, text_slice.end
        states = parser_state.parse_conf.parse_table.states
        line, line_start = 1, 0
        match_at = _MASTER.match
        comments = self.comments
        while position < end:
            match = match_at(text, position)
            if match is None:
                accepted = set(states[parser_state.position])
                raise UnexpectedCharacters(
                    text,
                    position,
                    line,
                    position - line_start + 1,
                    allowed=accepted,
                    state=parser_state.position,
                )
            group = match.lastgroup
            value = match.group()
            start, position = position, match.end()
            if group == "SPACE":
                newlines = value.count("\n")
                if newlines:
                    line += newlines
                    line_start = start + value.rindex("\n") + 1
                continue
            column = start - line_start + 1
            if group == "COMMENT":
                if comments is not None:
                    comments.append(
                        Token(
                            "COMMENT",
                            value,
                            start,
                            line,
                            column,
                            line,
                            column + len(value),
                            position,
                        )
                    )
                continue
            kind = _FIXED_TYPES.get(group)  # type: ignore[arg-type]
            if (
                group == "WORD"
                and self.fast_rules
                and value.lower() in ("if", "rule")
                and "FAST_RULE" in states[parser_state.position]
            ):
                scanned = scan_rule(text, start, self.file, line, line_start, self.max_depth)
                if scanned is not None:
                    rule, position = scanned
                    token = Token("FAST_RULE", value, start, line, column, line, column, position)
                    token.value = rule  # the parser hands it to the `fast_rule` callback
                    yield token
                    continue
            if kind is None:
                candidates = self._candidates(value)
                if not candidates:  # a symbol the grammar never uses (cannot happen today)
                    raise UnexpectedCharacters(
                        text,
                        start,
                        line,
                        column,
                        allowed=set(states[parser_state.position]),
                        state=parser_state.position,
                    )
                accepted = states[parser_state.position]
                kind = next((c for c in candidates if c in accepted), candidates[0])
            yield Token(kind, value, start, line, column, line, column + len(value), position)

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
from copy import copy
from typing import Any

from lark.exceptions import UnexpectedCharacters, UnexpectedToken
from lark.lexer import Lexer, LexerState, Token
from lark.parsers.lalr_analysis import Shift

from fuzzc.errors import FuzzcError
from fuzzc.ir import Span
from fuzzc.language.rule_scanner import scan_rule

# Words that structure rules and blocks are never names unless backquoted: `if x is then`
# would otherwise read `then` as a term and report a confusing error further on.
RESERVED = frozenset({"if", "then", "and", "or", "with", "is", "end"})

# What the master expression recognises; the grammar's terminals then classify WORD and SYMBOL.
_MASTER = re.compile(
    r"""
    (?P<SPACE>[ \t\f\r\n\ufeff]+)
  | (?P<COMMENT>\#[^\n]*)
  | (?P<QUOTED_NAME>`(?:[^`\\\n]|\\.)*`)
  | (?P<STRING>"(?:[^"\\\n]|\\.)*")
  | (?P<SIGNED_SPECIAL>[+-](?i:inf(?:inity)?|nan)(?!\w))
  | (?P<NUMBER>[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)
  | (?P<WORD>(?!\d)\w+(?:\.\w+)*)
  | (?P<SYMBOL><=|>=|==|!=|[<>\[\](),:=])
    """,
    re.VERBOSE,
)
# Between two rule lines: the end of one line, then blank lines and indentation (SPACE's
# characters, with at least one line break).
_LINE_GAP = re.compile(r"[ \t\f\r\ufeff]*\n[ \t\f\r\n\ufeff]*")
_FIXED_TYPES = {"QUOTED_NAME": "QUOTED_NAME", "STRING": "STRING", "NUMBER": "NUMBER"}


def next_terminals(parser_state: Any) -> set[str]:
    """The terminals that can really come next in `parser_state` (a Lark LALR ParserState).

    The keys of the state's action table are not that set: LALR merges the states of every
    place a construct occurs, so after a number in `triangle(0, 0.5` the table also lists what
    may follow a number in a universe, an activation or a defuzzifier, and a wrong token may
    even be reduced on before the error shows. Feeding each candidate to a copy of the parser
    (without the transformer's callbacks) keeps those that get shifted, as Lark's
    `InteractiveParser.accepts()` does; this works on the bare state the lexer has too. Only
    error paths call it, so its cost (one trial parse step per candidate) does not matter.
    """
    conf = copy(parser_state.parse_conf)
    conf.callbacks = {}  # no IR building (and no errors from it) on fake, empty tokens
    return {
        terminal
        for terminal in conf.states[parser_state.position]
        # Upper case: a terminal; the table also holds the nonterminals' goto entries.
        if terminal.isupper() and _takes(parser_state, conf, terminal)
    }


def _takes(parser_state: Any, conf: Any, terminal: str) -> bool:
    """Whether the parser in `parser_state` shifts `terminal` (after any reductions)."""
    trial = parser_state.copy(deepcopy_values=False)
    trial.parse_conf = conf
    try:
        trial.feed_token(Token(terminal, ""), terminal == "$END")
    except UnexpectedToken:
        return False
    return True


def _really_accepted(parser_state: Any, choices: list[str]) -> list[str]:
    """Those of `choices` (terminals the state's table lists) that can really come next."""
    conf = copy(parser_state.parse_conf)
    conf.callbacks = {}
    return [c for c in choices if _takes(parser_state, conf, c)]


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
        # LALR shifts a right-nested condition, `(a and (b and (c ...)))`, whole before it
        # reduces (and the parser checks the depth of) anything, and each ambiguous word on the
        # way copies the parser's stack for a trial parse: 20,000 levels took 30 s to reach the
        # error at level 201. So the lexer counts, for each open parenthesis, the levels that
        # provably nest the expression: a group opened after an `and`, `or` or `not` at its own
        # level is an operand of that operator, one level down. That count is a lower bound of
        # the depth the parser will find, so stopping at it is never wrong, and parentheses
        # around one proposition (`((a is x))`) still cost nothing.
        nesting: list[int] = []  # per open parenthesis: the proven depth of its contents
        operator_seen = [False]  # per level (0: outside parentheses): and/or/not met there
        while position < end:
            match = match_at(text, position)
            if match is None:
                raise UnexpectedCharacters(
                    text,
                    position,
                    line,
                    position - line_start + 1,
                    allowed=next_terminals(parser_state),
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
            if group == "SYMBOL" and value in "()":
                if value == "(":
                    proven = (nesting[-1] if nesting else 0) + operator_seen[-1]
                    if proven >= self.max_depth:  # its contents add one more level at least
                        raise FuzzcError(
                            f"this condition nests more than {self.max_depth} levels deep",
                            Span(self.file, line, column, line, column + 1),
                            hint="split it into several rules",
                        )
                    nesting.append(proven)
                    operator_seen.append(False)
                elif nesting:
                    nesting.pop()
                    operator_seen.pop()
            elif group == "WORD":
                word = value.lower()
                if word in ("and", "or", "not"):
                    operator_seen[-1] = True
                elif word in ("if", "then") and not nesting:
                    operator_seen[0] = False  # a new condition (or the conclusions) begins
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
                    # The plain rule lines that follow join the token: one parser step for a
                    # run of rules, not one each (a quarter of the parse at 10,000 rules).
                    rules = [rule]
                    while True:
                        gap = _LINE_GAP.match(text, position)
                        if gap is None:  # a comment or more text after the rule: not plain
                            break
                        after = gap.end()
                        breaks = gap.group().count("\n")
                        after_start = gap.start() + gap.group().rindex("\n") + 1
                        scanned = scan_rule(
                            text, after, self.file, line + breaks, after_start, self.max_depth
                        )
                        if scanned is None:
                            break
                        rules.append(scanned[0])
                        position = scanned[1]
                        line, line_start = line + breaks, after_start
                    token.end_pos = position
                    token.value = rules  # the parser hands them to the `fast_rule` callback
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
                        allowed=next_terminals(parser_state),
                        state=parser_state.position,
                    )
                accepted = states[parser_state.position]
                choices = [c for c in candidates if c in accepted]
                if len(choices) > 1 and accepted[choices[0]][0] is not Shift:
                    # A word that is a keyword or a name, and the table would reduce on the
                    # keyword: LALR merges lookaheads across contexts, so that reduction may
                    # lead nowhere (`learn >= 0  learn <= 1` in a safety block, with an output
                    # named learn). Shifts are exact; only this rare case needs a trial.
                    choices = _really_accepted(parser_state, choices) or choices
                kind = choices[0] if choices else candidates[0]
            yield Token(kind, value, start, line, column, line, column + len(value), position)

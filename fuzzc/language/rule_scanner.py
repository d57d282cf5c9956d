"""A fast path for the common rule line: `[rule NAME:] if P (and|or) P ... then C and C [with W]`.

Files with thousands of rules spend nearly all their parse time feeding LALR one token at a
time (about 26 tokens per rule). The lexer offers each line that starts a rule to `scan_rule`
first; when the whole line is such a plain rule (plain names, hedges, `any`, `and`/`or`, a
weight, `learn`/`fixed`), it comes back as one ready-made `ir.Rule` with the same spans Lark's
path gives, and the parser takes it, with the plain rule lines right after it, as a single
`FAST_RULE` token (one parser step for the run). Anything else (parentheses,
`not`, keywords used as names, a rule over several lines, an error) returns None and goes through
the grammar as usual, so errors and unusual rules are always handled by the one grammar.
`tests/fuzzc/language/test_parser.py` checks that both paths give identical rules and spans.
"""

from __future__ import annotations

import re

from fuzzc import ir
from fuzzc.language.printer import QUOTED_WORDS

# Every word with a meaning in the grammar (the printer quotes the same words): the fast path
# never takes one of them for a name; the grammar sometimes does, by context, on its own path.
KEYWORDS = QUOTED_WORDS
HEDGE_WORDS = ("very", "somewhat", "extremely", "seldom", "not")

_NAME = r"(?!\d)\w+(?:\.\w+)*"
_NUMBER = r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
# One line: [rule NAME:] if CONDITIONS then CONCLUSIONS [with NUMBER] [learn|fixed] [# ...]
_RULE_LINE = re.compile(
    rf"""
    (?:(?i:rule)[ \t]+(?P<name>{_NAME})[ \t]*:[ \t]*)?
    (?i:if)[ \t]+(?P<conditions>[^\n#`"()]*?)
    [ \t]+(?i:then)[ \t]+(?P<conclusions>[^\n#`"()]*?)
    (?:[ \t]+(?i:with)[ \t]+(?P<weight>{_NUMBER}))?
    (?:[ \t]+(?P<learn>(?i:learn|fixed)))?
    [ \t]*(?=\#|\r?\n|$)
    """,
    re.VERBOSE,
)
_CONNECTIVES = re.compile(r"([ \t]+(?i:and|or)[ \t]+)")
_AND = re.compile(r"([ \t]+(?i:and)[ \t]+)")
# variable, hedges, term (or `any`)
_PROPOSITION = re.compile(
    rf"({_NAME})[ \t]+(?i:is)[ \t]+((?:(?i:very|somewhat|extremely|seldom|not)[ \t]+)*)({_NAME})"
)
# Proposition text -> (variable, term, hedges), or None when the grammar must judge it; a big
# rule set repeats the same few propositions many times.
_PIECES: dict[str, tuple[str, str | None, tuple[str, ...]] | None] = {}


def _piece(text: str) -> tuple[str, str | None, tuple[str, ...]] | None:
    if text in _PIECES:
        return _PIECES[text]
    result = None
    match = _PROPOSITION.fullmatch(text)
    if match is not None:
        variable, hedge_text, term = match.groups()
        hedges = tuple(h.lower() for h in hedge_text.split())
        if variable.lower() not in KEYWORDS:
            if term.lower() == "any":
                result = (variable, None, (*hedges, "any"))
            elif term.lower() not in KEYWORDS:
                result = (variable, term, hedges)
    if len(_PIECES) < 100_000:
        _PIECES[text] = result
    return result


def _propositions(
    text: str, splitter: re.Pattern[str], file: str, line: int, column: int
) -> tuple[list[ir.Proposition], list[str]] | None:
    """The propositions of `text` (starting at `column`) and the connectives between them."""
    parts = splitter.split(text)
    propositions: list[ir.Proposition] = []
    pieces = _PIECES
    for index in range(0, len(parts), 2):
        piece = parts[index]
        parsed = pieces[piece] if piece in pieces else _piece(piece)
        if parsed is None:
            return None
        end = column + len(piece)
        # Frozen records are built without their __init__ (which sets each field through
        # object.__setattr__), inline: this loop runs 60,000 times for 10,000 rules, and a
        # call per record was a third of the parse. Only for classes without __post_init__.
        span = _NEW(_SPAN)
        fields = span.__dict__
        fields["file"] = file
        fields["line"] = line
        fields["column"] = column
        fields["end_line"] = line
        fields["end_column"] = end
        proposition = _NEW(_PROPOSITION_CLASS)
        fields = proposition.__dict__
        fields["variable"] = parsed[0]
        fields["term"] = parsed[1]
        fields["hedges"] = parsed[2]
        fields["span"] = span
        propositions.append(proposition)
        column = end
        if index + 1 < len(parts):
            column += len(parts[index + 1])
    connectives = [parts[i].strip().lower() for i in range(1, len(parts), 2)]
    return propositions, connectives


_NEW = object.__new__
_SPAN = ir.Span
_PROPOSITION_CLASS = ir.Proposition


def _span(file: str, line: int, column: int, end_line: int | None, end_column: int | None):
    span = _NEW(_SPAN)
    fields = span.__dict__
    fields["file"] = file
    fields["line"] = line
    fields["column"] = column
    fields["end_line"] = end_line
    fields["end_column"] = end_column
    return span


def scan_rule(
    text: str, position: int, file: str, line: int, line_start: int, max_depth: int
) -> tuple[ir.Rule, int] | None:
    """(the rule starting at `position`, where it ends) if the line is a plain rule, else None."""
    match = _RULE_LINE.match(text, position)
    if match is None:
        return None
    name, condition_text, conclusion_text, weight_text, learn_word = match.groups()
    if name is not None and name.lower() in KEYWORDS:
        return None
    offset = 1 - line_start  # a position in `text` plus this is its column
    conditions = _propositions(
        condition_text, _CONNECTIVES, file, line, match.start("conditions") + offset
    )
    if conditions is None:
        return None
    conclusions = _propositions(
        conclusion_text, _AND, file, line, match.start("conclusions") + offset
    )
    if conclusions is None:
        return None
    antecedent, depth = _expression(*conditions)
    if depth > max_depth:
        return None
    consequents = conclusions[0]

    last = consequents[-1].span
    weight = 1.0
    if weight_text is not None:
        weight = float(weight_text)
        start = match.start("weight") + offset
        last = _span(file, line, start, line, start + len(weight_text))
    learn = None
    if learn_word is not None:
        learn = ir.Learn(enabled=learn_word.lower() == "learn")
        start = match.start("learn") + offset
        last = _span(file, line, start, line, start + len(learn_word))
    rule = _NEW(_RULE)
    fields = rule.__dict__
    fields["antecedent"] = antecedent
    fields["consequents"] = tuple(consequents)
    fields["weight"] = weight
    fields["name"] = name
    fields["enabled"] = True
    fields["learn_weight"] = learn
    fields["span"] = _span(file, line, position - line_start + 1, last.end_line, last.end_column)
    return rule, match.end()


_RULE = ir.Rule


def _pair(cls: type, left: ir.Expression, right: ir.Expression) -> ir.Expression:
    """`cls(left, right)` (And or Or) with the span from the start of left to the end of right."""
    first, last = left.span, right.span
    node = _NEW(cls)
    fields = node.__dict__
    fields["left"] = left
    fields["right"] = right
    fields["span"] = _span(first.file, first.line, first.column, last.end_line, last.end_column)
    return node


def _expression(
    propositions: list[ir.Proposition], connectives: list[str]
) -> tuple[ir.Expression, int]:
    """The tree the grammar builds: AND before OR, both left-associative; and its depth."""
    terms: list[tuple[ir.Expression, int]] = []
    node: ir.Expression = propositions[0]
    depth = 1
    for word, right in zip(connectives, propositions[1:], strict=True):
        if word == "and":
            node = _pair(ir.And, node, right)
            depth += 1
        else:
            terms.append((node, depth))
            node, depth = right, 1
    terms.append((node, depth))
    node, depth = terms[0]
    for right, right_depth in terms[1:]:
        node = _pair(ir.Or, node, right)
        depth = max(depth, right_depth) + 1
    return node, depth

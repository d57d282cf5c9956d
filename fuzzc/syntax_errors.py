"""Lark's syntax errors, told in words a rule author understands.

Lark reports terminal names (`NAME`, `RPAR`, `$END`); a rule author wants "expected a term name
after 'is'" or "unterminated block 'input distance' opened at 3:1: expected 'end'". The parser
state at the failure tells which block is still open: its opening keyword is still on the
LALR value stack (a closed block has been reduced to an IR object).
"""

from __future__ import annotations

from functools import cache

from lark import Token
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken

from fuzzc import ir
from fuzzc.errors import FuzzcError, suggest

# Regex terminals described in words; string terminals are shown as the keyword itself.
_WORDS = {
    "NAME": "a name",
    "QUOTED_NAME": "a name",
    "STRING": 'a quoted string ("...")',
    "NUMBER": "a number",
    "SPECIAL_NUMBER": "a number",
    "COMPARISON": "a comparison (>=, >, <=, <, ==, !=)",
    "ON": "on",
    "OFF": "off",
    "TS_TYPE": "a Takagi-Sugeno type (automatic, takagi_sugeno, tsukamoto, inverse_tsukamoto)",
    "ROLE": "a role (advisory, gating, supervisory)",
    "FUSION": "a fusion (additive, multiplicative, mixture)",
    "$END": "the end of the file",
}
_OPENERS = {"INPUT": "input", "OUTPUT": "output", "RULES": "rules", "SAFETY": "safety"}


@cache
def _keywords() -> dict[str, str]:
    """Terminal name -> the keyword text, for the grammar's literal terminals."""
    from fuzzc.parser import _parser

    lark, _ = _parser()
    words: dict[str, str] = {}
    for terminal in lark.terminals:
        pattern = terminal.pattern
        if pattern.type == "str":
            words[terminal.name] = pattern.value.lower()
        elif terminal.name in _OPENERS or terminal.name.isalpha():
            # Case-insensitive keywords are regexes like (?i:input); recover the word.
            text = pattern.value
            if text.startswith("(?i:") and text.endswith(")") and text[4:-1].isalpha():
                words[terminal.name] = text[4:-1].lower()
    return words


def _describe_expected(expected: set[str]) -> str:
    keywords = _keywords()
    words: set[str] = set()
    for name in expected:
        if name in _WORDS:
            words.add(_WORDS[name])
        elif name in keywords:
            words.add(f"'{keywords[name]}'")
        else:
            words.add(name.lower())
    ordered = sorted(words, key=lambda w: (not w.startswith("a "), w))
    if len(ordered) > 8:
        ordered = [*ordered[:8], "..."]
    if len(ordered) == 1:
        return ordered[0]
    return ", ".join(ordered[:-1]) + " or " + ordered[-1]


def _describe_token(token: Token) -> str:
    if token.type == "$END":
        return "the end of the file"
    text = str(token)
    if len(text) > 40:
        text = text[:40] + "..."
    if token.type in ("NAME", "QUOTED_NAME"):
        return f"name {text!r}"
    if token.type in ("NUMBER", "SPECIAL_NUMBER"):
        return f"number {text}"
    if token.type == "STRING":
        return f"string {text}"
    return repr(text)


def _end_position(text: str) -> tuple[int, int]:
    line = text.count("\n") + 1
    column = len(text) - (text.rfind("\n") + 1) + 1
    return line, column


def _open_block(stack: list[object]) -> tuple[str, Token, str] | None:
    """(keyword, opening token, block name) of the innermost block still open, if any."""
    for index in range(len(stack) - 1, -1, -1):
        value = stack[index]
        if isinstance(value, Token) and value.type in _OPENERS:
            name = ""
            following = stack[index + 1] if index + 1 < len(stack) else None
            # A `rules` block may have no name: then a keyword or rule follows the opener.
            if isinstance(following, Token) and following.type in ("NAME", "QUOTED_NAME"):
                name = " " + str(following)
            return _OPENERS[value.type], value, name
    return None


def translate(err: UnexpectedInput, text: str, file: str) -> FuzzcError:
    """A located FuzzcError for one of Lark's UnexpectedInput exceptions."""
    if isinstance(err, UnexpectedToken):
        return _unexpected_token(err, text, file)
    if isinstance(err, UnexpectedCharacters):
        return _unexpected_character(err, text, file)
    line, column = getattr(err, "line", 1), getattr(err, "column", 1)
    if not isinstance(line, int) or not isinstance(column, int):
        line, column = _end_position(text)
    return FuzzcError("syntax error", ir.Span(file, line, column), source=text)


def _unexpected_character(err: UnexpectedCharacters, text: str, file: str) -> FuzzcError:
    char = err.char
    span = ir.Span(file, err.line, err.column, err.line, err.column + 1)
    if char == '"':
        return FuzzcError(
            "unterminated string", span, hint='close it with " on the same line', source=text
        )
    if char == "`":
        return FuzzcError(
            "unterminated quoted name", span, hint="close it with ` on the same line", source=text
        )
    shown = repr(char) if char.isprintable() else f"U+{ord(char):04X}"
    hint = None
    if err.allowed:
        hint = f"expected {_describe_expected(set(err.allowed))}"
    if not char.isprintable() and char not in "\t\n\r":
        hint = "is this a text file? .fz files are UTF-8 text"
    return FuzzcError(f"unexpected character {shown}", span, hint=hint, source=text)


def _unexpected_token(err: UnexpectedToken, text: str, file: str) -> FuzzcError:
    token = err.token
    expected = set(err.expected)
    if token.type == "$END" or not isinstance(token.line, int):
        line, column = _end_position(text)
        span = ir.Span(file, line, column)
    else:
        span = ir.Span(file, token.line, token.column, token.end_line, token.end_column)

    stack: list[object] = []
    if err.interactive_parser is not None:
        stack = list(err.interactive_parser.parser_state.value_stack)
    previous = stack[-1] if stack and isinstance(stack[-1], Token) else None

    # A block that never got its `end`: the next block (or the end of file) arrives instead.
    block = _open_block(stack)
    if block and "END" in expected and (token.type == "$END" or token.type in _OPENERS):
        keyword, opener, name = block
        message = (
            f"unterminated block '{keyword}{name}' opened at {opener.line}:{opener.column}: "
            "expected 'end'"
        )
        hint = f"add `end` after the last line of '{keyword}{name}'"
        return FuzzcError(message, span, hint=hint, source=text)

    from fuzzc.parser import RESERVED

    if previous is not None and previous.type == "NAME" and previous.lower() in RESERVED:
        # The contextual lexer read a keyword where only a name could stand (`if x is then`).
        where = ir.Span(
            file, previous.line, previous.column, previous.end_line, previous.end_column
        )
        before = stack[-2] if len(stack) > 1 else None
        hedges = {"VERY", "SOMEWHAT", "EXTREMELY", "SELDOM", "NOT", "IS"}
        after_is = before.type in hedges if isinstance(before, Token) else before is not None
        if isinstance(before, Token) and before.type == "THEN":
            message = f"expected a conclusion after 'then', found '{previous}'"
        elif isinstance(before, Token) and before.type == "IF":
            message = f"expected a condition after 'if', found '{previous}'"
        elif after_is:
            message = f"expected a term name after 'is', found '{previous}'"
        else:
            message = f"expected a name, found the keyword '{previous}'"
        hint = f"to use '{previous}' as a name, write it in backquotes: `{previous}`"
        return FuzzcError(message, where, hint=hint, source=text)

    found = _describe_token(token)
    if previous is not None and previous.type == "IS" and expected & {"NAME", "QUOTED_NAME"}:
        message = f"expected a term name after 'is', found {found}"
        hint = "hedges (very, somewhat, extremely, seldom, not) go before the term; `any` alone"
        return FuzzcError(message, span, hint=hint, source=text)
    if previous is not None and previous.type == "IF":
        message = f"expected a condition after 'if', found {found}"
        return FuzzcError(message, span, hint="e.g. `if distance is close then ...`", source=text)
    if token.type == "$END" and not stack:
        return FuzzcError(
            "empty file: expected 'system NAME'",
            span,
            hint='a .fz file starts with `system NAME "description"`',
            source=text,
        )

    message = f"unexpected {found}; expected {_describe_expected(expected)}"
    hint = None
    if token.type == "NAME":
        keywords = _keywords()
        candidates = [keywords[n] for n in expected if n in keywords and keywords[n].isalpha()]
        hint = suggest(str(token).lower(), candidates)
    if hint is None and not stack and token.type != "$END":
        hint = 'a .fz file starts with `system NAME "description"`'
    return FuzzcError(message, span, hint=hint, source=text)

"""Lark's syntax errors, told in words a rule author understands.

Lark reports terminal names (`NAME`, `RPAR`, `$END`); a rule author wants "expected a term name
after 'is'" or "unterminated block 'input distance' opened at 3:1: expected 'end'". The parser
state at the failure tells which block is still open: its opening keyword is still on the
LALR value stack (a closed block has been reduced to an IR object), and which construct the
mistake is in (a term's arguments, a universe, a condition), for words fitted to it.

What "expected" lists comes from `fuzzc.language.lexer.next_terminals`, not from Lark's
`UnexpectedToken.expected`: the latter is the LALR state's lookahead set, which LALR merges
over every place a construct occurs (after `triangle(0, 0.5` it listed Takagi-Sugeno types
and comparisons, because a number is followed by those in a defuzzifier or an activation).
"""

from __future__ import annotations

from collections.abc import Iterable

from lark import Token
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken
from lark.lexer import TerminalDef

from fuzzc import ir
from fuzzc.errors import FuzzcError, suggest
from fuzzc.language.lexer import RESERVED, next_terminals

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


# Terminal name -> the keyword text, for the grammar's literal terminals; learnt from the
# parser's own terminals on the first translation (the parser hands them over, so this module
# never imports the parser).
_KEYWORDS: dict[str, str] = {}


def _keywords() -> dict[str, str]:
    return _KEYWORDS


def _learn_keywords(terminals: Iterable[TerminalDef]) -> None:
    if _KEYWORDS:
        return
    words: dict[str, str] = {}
    for terminal in terminals:
        pattern = terminal.pattern
        if pattern.type == "str":
            words[terminal.name] = pattern.value.lower()
        elif terminal.name in _OPENERS or terminal.name.isalpha():
            # Case-insensitive keywords are regexes like (?i:input); recover the word.
            text = pattern.value
            if text.startswith("(?i:") and text.endswith(")") and text[4:-1].isalpha():
                words[terminal.name] = text[4:-1].lower()
    _KEYWORDS.update(words)


# Terminals that open a setting line in a variable or rule block; a list of all of them says
# less than "a setting".
_VARIABLE_SETTINGS = {
    "DESCRIPTION", "UNIT", "FROM", "TO", "LEARN", "FIXED", "CLAMP", "ENABLED", "AGGREGATION",
    "DEFUZZIFIER", "DEFAULT", "KEEP",
}  # fmt: skip
_BLOCK_SETTINGS = {
    "DESCRIPTION", "__ANON_0", "__ANON_1", "CONJUNCTION", "DISJUNCTION", "IMPLICATION",
    "ACTIVATION", "ENABLED",
}  # fmt: skip
_RULE_STARTS = {"IF", "RULE", "DISABLED", "FAST_RULE"}
_STATEMENTS = {
    "INPUT", "OUTPUT", "RULES", "SAFETY", "ENVIRONMENT", "DESCRIPTION", "LEARN", "FIXED",
}  # fmt: skip
_HEDGES = {"VERY", "SOMEWHAT", "EXTREMELY", "SELDOM", "NOT"}


def _describe_expected(expected: set[str]) -> str:
    """What the terminal names in `expected` are, in words, shortest first."""
    keywords = _keywords()
    words: set[str] = set()
    names = set(expected)
    # Whole families of alternatives read better as one phrase.
    if "TERM" in names and names & _VARIABLE_SETTINGS:
        names -= _VARIABLE_SETTINGS | {"TERM"}
        words.update(("a term", "a setting (unit, default, ...)"))
    if names & _RULE_STARTS and names & _BLOCK_SETTINGS:
        names -= _BLOCK_SETTINGS | _RULE_STARTS
        words.update(("a rule (if ...)", "a setting (conjunction, activation, ...)"))
    if {"INPUT", "OUTPUT", "RULES", "SAFETY"} <= names:
        names -= _STATEMENTS
        words.add("a block (input, output, rules, safety)")
    if "FAST_RULE" in names:  # the lexer's whole-rule token starts with `if` or `rule`
        names = (names - {"FAST_RULE"}) | {"IF"}
    for name in names:
        if name in _WORDS:
            words.add(_WORDS[name])
        elif name in keywords:
            words.add(f"'{keywords[name]}'")
        else:
            words.add(name.lower())
    # Phrases first, then the keywords and symbols, "the end" last.
    ordered = sorted(words, key=lambda w: (w.startswith("the end"), not w.startswith("a "), w))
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


def translate(
    err: UnexpectedInput, text: str, file: str, terminals: Iterable[TerminalDef]
) -> FuzzcError:
    """A located FuzzcError for one of Lark's UnexpectedInput exceptions.

    `terminals` are the parser's (`Lark.terminals`), for the keywords the messages name.
    """
    _learn_keywords(terminals)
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
        state = err.interactive_parser.parser_state
        stack = list(state.value_stack)
        # `err.expected` is the LALR state's lookahead set, polluted by every other place the
        # same construct occurs; name only what can really come next here.
        expected = next_terminals(state) or expected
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
        elif isinstance(before, Token) and before.type in ("IF", "AND", "OR"):
            message = f"expected a condition after '{before}', found '{previous}'"
        elif after_is:
            message = f"expected a term name after 'is', found '{previous}'"
        else:
            message = f"expected a name, found the keyword '{previous}'"
        hint = f"to use '{previous}' as a name, write it in backquotes: `{previous}`"
        return FuzzcError(message, where, hint=hint, source=text)

    if token.type == "$END" and not stack:
        return FuzzcError(
            "empty file: expected 'system NAME'",
            span,
            hint='a .fz file starts with `system NAME "description"`',
            source=text,
        )

    found = _describe_token(token)
    specific = (
        _in_term(stack, expected, token, found)
        or _in_variable(stack, expected, token, found)
        or _in_rule(stack, expected, token, found)
        or _in_block(stack, expected, token, found)
        or _after_keyword(previous, expected, found)
    )
    if specific is not None:
        message, hint = specific
        return FuzzcError(message, span, hint=hint, source=text)

    message = f"unexpected {found}; expected {_describe_expected(expected)}"
    hint = _did_you_mean(token, expected)
    if hint is None and not stack and token.type != "$END":
        hint = 'a .fz file starts with `system NAME "description"`'
    return FuzzcError(message, span, hint=hint, source=text)


# A message and its hint, for one kind of mistake; None where the mistake is another kind.
_Words = tuple[str, str | None] | None

_NAME_TYPES = ("NAME", "QUOTED_NAME")
_NAME_HINT = "a name starts with a letter or '_'; write any other name in backquotes: `...`"


def _did_you_mean(token: Token, expected: set[str], *also: str) -> str | None:
    """'did you mean ...?' for a misspelt keyword among those that can come next."""
    if token.type != "NAME" or len(token) < 3:  # `o` is not a misspelt `or`
        return None
    keywords = _keywords()
    candidates = [keywords[n] for n in expected if n in keywords and keywords[n].isalpha()]
    return suggest(str(token).lower(), [*candidates, *also])


def _last(stack: list[object], types: tuple[str, ...]) -> int | None:
    """Index of the last token on the stack with one of `types`."""
    for index in range(len(stack) - 1, -1, -1):
        value = stack[index]
        if isinstance(value, Token) and value.type in types:
            return index
    return None


def _unclosed(stack: list[object], opener: str, closer: str, since: int = 0) -> Token | None:
    """The innermost `opener` token after `since` that no `closer` on the stack matches."""
    open_tokens: list[Token] = []
    for value in stack[since:]:
        if isinstance(value, Token) and value.type == opener:
            open_tokens.append(value)
        elif isinstance(value, Token) and value.type == closer and open_tokens:
            open_tokens.pop()
    return open_tokens[-1] if open_tokens else None


def _in_term(stack: list[object], expected: set[str], token: Token, found: str) -> _Words:
    """Mistakes in `term NAME KIND(ARGUMENTS)`; the TERM token stays on the stack until then."""
    at = _last(stack, ("TERM",))
    if at is None:
        return None
    after = stack[at + 1 :]
    if not after:
        hint = _NAME_HINT if token.type in ("NUMBER", "SPECIAL_NUMBER") else None
        return f"expected a name for the term after 'term', found {found}", hint
    name = str(after[0])
    if len(after) == 1:
        return (
            f"expected the kind of term after 'term {name}', found {found}",
            f"e.g. `term {name} triangle(0, 0.5, 1)`",
        )
    kind = str(after[1])
    if len(after) == 2:
        return (
            f"expected '(' after 'term {name} {kind}', found {found}",
            f"the arguments go in parentheses: `term {name} {kind}(...)`",
        )
    if _unclosed(stack, "LPAR", "RPAR", at) is None:
        return None  # the arguments are closed: an option (height, learn) or the next line
    where = f"{kind}(...)"
    if expected <= {"COMMA", "RPAR"} and len(expected) == 2:
        return (
            f"expected ',' or ')' after an argument of {where}, found {found}",
            "separate the arguments with commas and close them with ')', e.g. triangle(0, 0.5, 1)",
        )
    if expected == {"COMMA"}:
        return f"expected ',' inside the point (x, y) of {where}, found {found}", None
    if expected == {"RPAR"}:
        return f"expected ')' to close the point (x, y) of {where}, found {found}", None
    if expected == {"EQUAL"} and isinstance(stack[-1], Token):
        return (
            f"expected '=' after the parameter name '{stack[-1]}' in {where}, found {found}",
            "keyword arguments read NAME=VALUE, e.g. gaussian(mean=0.5, sigma=0.1)",
        )
    return (
        f"expected {_describe_expected(expected)} in the arguments of {where}, found {found}",
        None,
    )


def _in_variable(stack: list[object], expected: set[str], token: Token, found: str) -> _Words:
    """Mistakes in the header `input NAME [LOW, HIGH]` of a variable block."""
    at = _last(stack, ("INPUT", "OUTPUT"))
    if at is None:
        return None
    keyword, after = str(stack[at]).lower(), stack[at + 1 :]
    if not after:
        hint = _NAME_HINT if token.type in ("NUMBER", "SPECIAL_NUMBER") else None
        return f"expected a name after '{keyword}', found {found}", hint
    name = str(after[0])
    if len(after) == 1 and expected == {"LSQB"}:
        return (
            f"expected the universe [lowest, highest] after '{keyword} {name}', found {found}",
            f"e.g. `{keyword} {name} [0, 10]`",
        )
    bracket = _unclosed(stack, "LSQB", "RSQB", at)
    if bracket is not None and any(
        not isinstance(v, Token) for v in stack[at : stack.index(bracket)]
    ):  # after the (reduced) universe: the indices of `from obs[...]`
        return (
            f"expected {_describe_expected(expected)} in the index obs[...] of '{name}', "
            f"found {found}",
            "an observation element is `from obs[2]`, or `from obs[1, 3]` for a matrix",
        )
    if bracket is not None:  # inside the universe
        if expected == {"COMMA"}:
            message = f"expected ',' between the bounds of the universe of '{name}', found {found}"
        elif expected == {"RSQB"}:
            message = f"expected ']' to close the universe of '{name}', found {found}"
        else:
            message = f"expected a number in the universe of '{name}', found {found}"
        return message, f"e.g. `{keyword} {name} [0, 10]`"
    return None


def _in_rule(stack: list[object], expected: set[str], token: Token, found: str) -> _Words:
    """Mistakes in `if CONDITION then CONCLUSION [with WEIGHT]`; IF stays on the stack."""
    at = _last(stack, ("IF",))
    if at is None:
        return None
    then = _last(stack, ("THEN",))
    in_condition = then is None or then < at
    previous = stack[-1] if isinstance(stack[-1], Token) else None
    if expected == {"IS"} and previous is not None and previous.type in _NAME_TYPES:
        hint = "a proposition reads `VARIABLE is [HEDGE ...] TERM`, e.g. `distance is close`"
        if token.type == "EQUAL":
            hint = f"write `{previous} is ...`, not `=`"
        return f"expected 'is' after '{previous}', found {found}", hint
    if _after_is(stack) and expected & {"NAME", "QUOTED_NAME"}:
        hint = "hedges (very, somewhat, extremely, seldom, not) go before the term; `any` alone"
        return f"expected a term name after 'is', found {found}", hint
    if previous is not None and previous.type in ("AND", "OR", "NOT") and in_condition:
        return f"expected a condition after '{previous}', found {found}", None
    if previous is not None and previous.type == "IF":
        return f"expected a condition after 'if', found {found}", (
            "e.g. `if distance is close then ...`"
        )
    if in_condition:
        parenthesis = _unclosed(stack, "LPAR", "RPAR", at)
        if "THEN" in expected:
            return f"expected 'then' after the condition, found {found}", (
                _did_you_mean(token, expected)
                or "a rule reads `if CONDITION then CONCLUSION`; join conditions with `and` or `or`"
            )
        if parenthesis is not None and "RPAR" in expected:
            return (
                f"expected ')' to close the '(' at {parenthesis.line}:{parenthesis.column}, "
                f"found {found}",
                None,
            )
        return None
    if "AND" in expected and "WITH" in expected:  # a whole conclusion came before
        return (
            f"expected 'and' (another conclusion), 'with' (a weight), the next rule or 'end' "
            f"after the conclusion, found {found}",
            _did_you_mean(token, expected)
            or "write one rule per line: `if CONDITION then CONCLUSION [with WEIGHT]`",
        )
    return None


def _after_is(stack: list[object]) -> bool:
    """Whether a term name must come next: `is` and hedges (reduced to strings) end the stack."""
    for value in reversed(stack):
        if isinstance(value, Token) and value.type in _HEDGES:  # not reduced yet
            continue
        if isinstance(value, Token):
            return value.type == "IS"
        if not isinstance(value, str):
            return False
    return False


def _in_block(stack: list[object], expected: set[str], token: Token, found: str) -> _Words:
    """A line that does not start a term, a setting or a rule in an open block."""
    block = _open_block(stack)
    if block is None or "END" not in expected:
        return None
    keyword, _, name = block
    if keyword in ("input", "output") and "TERM" in expected:
        what = "a term, a setting or 'end'"
    elif keyword == "rules" and expected & _RULE_STARTS:
        what = "a rule (if ...), a setting or 'end'"
    else:
        return None
    hint = _did_you_mean(token, expected)
    if hint is None and keyword == "rules" and token.type in _NAME_TYPES:
        hint = "a rule starts with `if`: `if CONDITION then CONCLUSION`"
    return f"expected {what} in '{keyword}{name}', found {found}", hint


def _after_keyword(previous: Token | None, expected: set[str], found: str) -> _Words:
    """What must follow a keyword (`default` NUMBER, `with` NUMBER, `rule NAME` ':')."""
    if previous is None or previous.type in (*_NAME_TYPES, "NUMBER", "SPECIAL_NUMBER"):
        if previous is not None and expected == {"COLON"}:
            return f"expected ':' after the rule name '{previous}', found {found}", None
        return None
    if len(expected) > 4 or previous.type in ("RPAR", "RSQB"):  # "after ']'" says nothing
        return None
    return f"expected {_describe_expected(expected)} after '{previous}', found {found}", None

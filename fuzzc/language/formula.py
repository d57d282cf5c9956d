"""Formulas of fuzzylite `Function` terms: the safe parser (the compiler evaluates them).

The language is fuzzylite's (pyfuzzylite 8 `Function`): numbers, variables by name, the operators
`! ~ ^ ** .- .+ * / % + - and or` and the functions `gt ge eq neq le lt min max acos asin atan
ceil cos cosh exp abs fabs floor log log10 round sin sinh sqrt tan tanh log1p acosh asinh atanh
pow atan2 fmod pi` (47 elements). Precedence and associativity are fuzzylite's, applied with the
same shunting-yard algorithm, so every formula fuzzylite accepts means the same here. Two small
extensions where fuzzylite only fails: numbers in scientific notation (`1e-3`), a `-`/`+` in
operand position (`-x`, `2 * -x`) read as unary minus/plus, and a function name that no `(`
follows read as a variable (`0.5 * ge + 1` reads an input named `ge`; `ge(a, b)` is the
function). `pi` stays the constant with or without `()`, as in fuzzylite.

Nothing is ever handed to Python's `eval`: formulas become a tree of `Constant`, `Variable` and
`Call` nodes; `fuzzc.compiler.expression` evaluates them with torch operations so gradients
flow through them.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from fuzzc.errors import FuzzcError
from fuzzc.ir import Span

# ------------------------------------------------------------------------------- the elements


@dataclass(frozen=True)
class Element:
    """An operator or function of the formula language, with fuzzylite's precedence."""

    name: str
    arity: int
    precedence: int
    right_associative: bool
    is_function: bool


def _p(importance: int) -> int:
    return 100 - 10 * importance  # fuzzylite's FunctionFactory._precedence


def _operator(name: str, arity: int, importance: int, right: bool = False) -> Element:
    return Element(name, arity, _p(importance), right, False)


def _function(name: str, arity: int) -> Element:
    return Element(name, arity, _p(0), False, True)


# What each element computes is the compiler's (`fuzzc.compiler.expression`); the language
# only needs names, arities and precedence to parse and check.
ELEMENTS: dict[str, Element] = {
    e.name: e
    for e in (
        _operator("!", 1, 0, right=True),
        _operator("~", 1, 0, right=True),
        _operator("^", 2, 1, right=True),
        _operator("**", 2, 1, right=True),
        _operator(".-", 1, 1, right=True),
        _operator(".+", 1, 1, right=True),
        _operator("*", 2, 2),
        _operator("/", 2, 2),
        _operator("%", 2, 2),
        _operator("+", 2, 3),
        _operator("-", 2, 3),
        _operator("and", 2, 4),
        _operator("or", 2, 5),
        _function("gt", 2),
        _function("ge", 2),
        _function("eq", 2),
        _function("neq", 2),
        _function("le", 2),
        _function("lt", 2),
        _function("min", 2),
        _function("max", 2),
        _function("acos", 1),
        _function("asin", 1),
        _function("atan", 1),
        _function("ceil", 1),
        _function("cos", 1),
        _function("cosh", 1),
        _function("exp", 1),
        _function("abs", 1),
        _function("fabs", 1),
        _function("floor", 1),
        _function("log", 1),
        _function("log10", 1),
        _function("round", 1),
        _function("sin", 1),
        _function("sinh", 1),
        _function("sqrt", 1),
        _function("tan", 1),
        _function("tanh", 1),
        _function("log1p", 1),
        _function("acosh", 1),
        _function("asinh", 1),
        _function("atanh", 1),
        _function("pow", 2),
        _function("atan2", 2),
        _function("fmod", 2),
        _function("pi", 0),
    )
}

# ------------------------------------------------------------------------------------ the tree


@dataclass(frozen=True)
class Constant:
    value: float


@dataclass(frozen=True)
class Variable:
    name: str


@dataclass(frozen=True)
class Call:
    """An operator or function applied to its operands (left to right)."""

    name: str
    args: tuple[Node, ...]


Node = Constant | Variable | Call


# The term's own argument: the membership's x, or a Takagi-Sugeno rule's activation degree.
# fuzzylite binds it on every evaluation (and refuses a system variable of that name).
ARGUMENT = "x"


def shadowed_names(node: Node) -> list[str]:
    """Variables the formula reads whose names are also functions (`ge`): fuzzylite would read
    them as the function, so writers for fuzzylite refuse them."""
    return [n for n in variables(node) if n in ELEMENTS]


def calls(node: Node, name: str) -> bool:
    """Whether the formula calls the function (or operator) `name` anywhere."""
    if isinstance(node, Call):
        return node.name == name or any(calls(arg, name) for arg in node.args)
    return False


def variables(node: Node) -> Iterator[str]:
    """The system variables a formula reads, left to right (with repeats); never `x`."""
    if isinstance(node, Variable):
        if node.name != ARGUMENT:
            yield node.name
    elif isinstance(node, Call):
        for arg in node.args:
            yield from variables(arg)


def to_text(node: Node) -> str:
    """Fully parenthesised infix text (for messages and tests)."""
    if isinstance(node, Constant):
        return repr(node.value)
    if isinstance(node, Variable):
        return node.name
    element = ELEMENTS[node.name]
    if element.is_function:
        return f"{node.name}({', '.join(to_text(a) for a in node.args)})"
    if element.arity == 1:
        return f"({node.name}{to_text(node.args[0])})"
    return f"({to_text(node.args[0])} {node.name} {to_text(node.args[1])})"


# ---------------------------------------------------------------------------------- the parser

_TOKEN = re.compile(
    r"""
    (?P<space>\s+)
  | (?P<number>(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>\*\*|\.-|\.\+|[!~^*/%+\-(),])
    """,
    re.VERBOSE,
)


@dataclass(frozen=True)
class _Token:
    text: str
    kind: str  # "number" | "name" | "op"
    column: int  # 0-based offset in the formula


def _tokenize(text: str, where: Callable[[int, int], Span | None]) -> list[_Token]:
    tokens: list[_Token] = []
    position = 0
    while position < len(text):
        match = _TOKEN.match(text, position)
        if match is None:
            raise FuzzcError(
                f"unexpected character {text[position]!r} in formula", where(position, 1)
            )
        kind = match.lastgroup or ""
        if kind != "space":
            tokens.append(_Token(match.group(), kind, position))
        position = match.end()
    return tokens


def parse_formula(text: str, span: Span | None = None) -> Node:
    """Parse a fuzzylite formula into a tree; raise FuzzcError located at the offending token.

    `span` is where the formula text starts in its file (errors point inside the formula).
    """

    def where(offset: int, width: int) -> Span | None:
        if span is None:
            return Span("<formula>", 1, offset + 1, 1, offset + 1 + width)
        return Span(
            span.file, span.line, span.column + offset, span.line, span.column + offset + width
        )

    tokens = _tokenize(text, where)
    if not tokens:
        raise FuzzcError("empty formula", where(0, 1), hint="write an expression such as 2 * x")

    output: list[tuple[Node, _Token]] = []
    stack: list[_Token] = []  # operators, functions and "(" waiting for their operands

    def reduce(token: _Token) -> None:
        element = ELEMENTS[token.text]
        if len(output) < element.arity:
            raise FuzzcError(
                f"{'function' if element.is_function else 'operator'} {token.text!r} needs "
                f"{element.arity} operand{'s' if element.arity != 1 else ''}",
                where(token.column, len(token.text)),
            )
        args = tuple(node for node, _ in output[len(output) - element.arity :])
        del output[len(output) - element.arity :]
        output.append((Call(token.text, args), token))

    expect_operand = True
    for index, token in enumerate(tokens):
        text_ = token.text
        if token.kind == "number":
            output.append((Constant(float(text_)), token))
            expect_operand = False
        elif token.kind == "name" and text_ not in ("and", "or"):
            element = ELEMENTS.get(text_)
            following = tokens[index + 1].text if index + 1 < len(tokens) else ""
            if (
                element is not None
                and element.is_function
                and (following == "(" or element.arity == 0)
            ):
                if element.arity == 0 and following != "(":
                    output.append((Call(text_, ()), token))
                    expect_operand = False
                    continue
                stack.append(token)
                expect_operand = True
                continue
            # A function name without its '(' is a variable of that name (an input called
            # `ge`): fuzzylite can only fail there, taking it for the function.
            if index + 1 < len(tokens) and tokens[index + 1].text == "(":
                raise FuzzcError(
                    f"unknown function {text_!r}",
                    where(token.column, len(text_)),
                    hint="functions: " + ", ".join(n for n, e in ELEMENTS.items() if e.is_function),
                )
            if text_.lower() in ("nan", "inf"):
                output.append((Constant(float(text_)), token))
            else:
                output.append((Variable(text_), token))
            expect_operand = False
        elif text_ == "(":
            stack.append(token)
            expect_operand = True
        elif text_ == ",":
            while stack and stack[-1].text != "(":
                reduce(stack.pop())
            if not stack:
                raise FuzzcError("',' outside a function call", where(token.column, 1))
            expect_operand = True
        elif text_ == ")":
            while stack and stack[-1].text != "(":
                reduce(stack.pop())
            if not stack:
                raise FuzzcError("unbalanced ')'", where(token.column, 1))
            stack.pop()
            if stack and stack[-1].text in ELEMENTS and ELEMENTS[stack[-1].text].is_function:
                reduce(stack.pop())
            expect_operand = False
        else:  # an operator
            if expect_operand and text_ in ("-", "+"):
                token = _Token("." + text_, "op", token.column)  # unary minus / plus
            element = ELEMENTS[token.text]
            while stack and stack[-1].text in ELEMENTS:
                top = ELEMENTS[stack[-1].text]
                pops = (
                    element.precedence < top.precedence
                    if element.right_associative
                    else element.precedence <= top.precedence
                )
                if not pops:
                    break
                reduce(stack.pop())
            stack.append(token)
            expect_operand = True
    while stack:
        token = stack.pop()
        if token.text == "(":
            raise FuzzcError("unbalanced '('", where(token.column, 1), hint="add the closing ')'")
        reduce(token)
    if len(output) != 1:
        _, extra = output[1] if len(output) > 1 else output[0]
        raise FuzzcError(
            "invalid formula: an operator is missing between operands",
            where(extra.column, len(extra.text)),
        )
    return output[0][0]

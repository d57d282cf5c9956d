"""Formulas of fuzzylite `Function` terms: a safe parser and a torch evaluator.

The language is fuzzylite's (pyfuzzylite 8 `Function`): numbers, variables by name, the operators
`! ~ ^ ** .- .+ * / % + - and or` and the functions `gt ge eq neq le lt min max acos asin atan
ceil cos cosh exp abs fabs floor log log10 round sin sinh sqrt tan tanh log1p acosh asinh atanh
pow atan2 fmod pi` (47 elements). Precedence and associativity are fuzzylite's, applied with the
same shunting-yard algorithm, so every formula fuzzylite accepts means the same here. Two small
extensions where fuzzylite only fails: numbers in scientific notation (`1e-3`) and a `-`/`+` in
operand position (`-x`, `2 * -x`) read as unary minus/plus.

Nothing is ever handed to Python's `eval`: formulas become a tree of `Constant`, `Variable` and
`Call` nodes, evaluated with torch operations so gradients flow through them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass

import torch
from torch import Tensor

from fuzzc.errors import FuzzcError
from fuzzc.ir import Span

# ------------------------------------------------------------------------------- the elements


def _truth(value: Tensor, like: Tensor) -> Tensor:
    # fuzzylite's comparisons and logical operators give numpy booleans; keep them boolean so
    # arithmetic on two of them follows numpy (see `_BOOLEAN`).
    return value


def _isclose_exact(a: Tensor, b: Tensor) -> Tensor:
    # np.isclose(a, b, rtol=0, atol=0, equal_nan=True): equal, or both NaN.
    return (a == b) | (torch.isnan(a) & torch.isnan(b))


@dataclass(frozen=True)
class Element:
    """An operator or function of the formula language, with fuzzylite's precedence."""

    name: str
    arity: int
    precedence: int
    right_associative: bool
    is_function: bool
    method: Callable[..., Tensor]


def _p(importance: int) -> int:
    return 100 - 10 * importance  # fuzzylite's FunctionFactory._precedence


def _operator(name: str, arity: int, importance: int, method: Callable[..., Tensor], right=False):
    return Element(name, arity, _p(importance), right, False, method)


def _function(name: str, arity: int, method: Callable[..., Tensor]) -> Element:
    return Element(name, arity, _p(0), False, True, method)


def _and(a: Tensor, b: Tensor) -> Tensor:
    return _truth(torch.logical_and(a, b), a)


def _or(a: Tensor, b: Tensor) -> Tensor:
    return _truth(torch.logical_or(a, b), a)


ELEMENTS: dict[str, Element] = {
    e.name: e
    for e in (
        _operator("!", 1, 0, lambda a: _truth(torch.logical_not(a), a), right=True),
        _operator("~", 1, 0, torch.neg, right=True),
        _operator("^", 2, 1, torch.pow, right=True),
        _operator("**", 2, 1, torch.pow, right=True),
        _operator(".-", 1, 1, torch.neg, right=True),
        _operator(".+", 1, 1, lambda a: a, right=True),
        _operator("*", 2, 2, torch.mul),
        _operator("/", 2, 2, torch.div),
        _operator("%", 2, 2, torch.remainder),
        _operator("+", 2, 3, torch.add),
        _operator("-", 2, 3, torch.sub),
        _operator("and", 2, 4, _and),
        _operator("or", 2, 5, _or),
        _function("gt", 2, lambda a, b: _truth(a > b, a)),
        _function("ge", 2, lambda a, b: _truth((a >= b) | _isclose_exact(a, b), a)),
        _function("eq", 2, lambda a, b: _truth(_isclose_exact(a, b), a)),
        _function("neq", 2, lambda a, b: _truth(~_isclose_exact(a, b), a)),
        _function("le", 2, lambda a, b: _truth((a <= b) | _isclose_exact(a, b), a)),
        _function("lt", 2, lambda a, b: _truth(a < b, a)),
        # fuzzylite uses Python's builtin min/max: `a` unless `b` is strictly smaller/larger.
        _function("min", 2, lambda a, b: torch.where(b < a, b, a)),
        _function("max", 2, lambda a, b: torch.where(b > a, b, a)),
        _function("acos", 1, torch.acos),
        _function("asin", 1, torch.asin),
        _function("atan", 1, torch.atan),
        _function("ceil", 1, torch.ceil),
        _function("cos", 1, torch.cos),
        _function("cosh", 1, torch.cosh),
        _function("exp", 1, torch.exp),
        _function("abs", 1, torch.abs),
        _function("fabs", 1, torch.abs),
        _function("floor", 1, torch.floor),
        _function("log", 1, torch.log),
        _function("log10", 1, torch.log10),
        _function("round", 1, torch.round),  # half to even, like np.round
        _function("sin", 1, torch.sin),
        _function("sinh", 1, torch.sinh),
        _function("sqrt", 1, torch.sqrt),
        _function("tan", 1, torch.tan),
        _function("tanh", 1, torch.tanh),
        _function("log1p", 1, torch.log1p),
        _function("acosh", 1, torch.acosh),
        _function("asinh", 1, torch.asinh),
        _function("atanh", 1, torch.atanh),
        _function("pow", 2, torch.pow),
        _function("atan2", 2, torch.atan2),
        _function("fmod", 2, torch.fmod),
        _function("pi", 0, lambda: torch.tensor(math.pi, dtype=torch.float64)),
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
  | (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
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
            if element is not None and element.is_function:
                following = tokens[index + 1].text if index + 1 < len(tokens) else ""
                if element.arity == 0 and following != "(":
                    output.append((Call(text_, ()), token))
                    expect_operand = False
                    continue
                stack.append(token)
                expect_operand = True
                continue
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


# ------------------------------------------------------------------------------- evaluation


def evaluate(node: Node, values: Mapping[str, Tensor], like: Tensor) -> Tensor:
    """Evaluate a formula on tensors; `like` gives the dtype and device of constants."""
    if isinstance(node, Constant):
        return torch.tensor(node.value, dtype=like.dtype, device=like.device)
    if isinstance(node, Variable):
        try:
            return values[node.name]
        except KeyError:
            raise FuzzcError(
                f"formula reads unknown variable {node.name!r}",
                hint="known: " + ", ".join(sorted(values)) if values else None,
            ) from None
    element = ELEMENTS[node.name]
    if element.arity == 0:
        return element.method().to(dtype=like.dtype, device=like.device)
    args = [evaluate(a, values, like) for a in node.args]
    if element.arity == 2:
        args = list(torch.broadcast_tensors(*args))
    booleans = [a.dtype == torch.bool for a in args]
    if all(booleans) and node.name in _BOOLEAN:
        return _BOOLEAN[node.name](*args)
    if all(booleans) and node.name in ("-", "~", ".-"):
        raise FuzzcError(f"{node.name!r} on the booleans of comparisons (numpy refuses it)")
    if node.name not in _LOGICAL:
        args = [a.to(like.dtype) if b else a for a, b in zip(args, booleans, strict=True)]
    return element.method(*args)


# numpy's arithmetic on two booleans, which fuzzylite inherits: `+` is OR and `*` is AND.
_BOOLEAN: dict[str, Callable[[Tensor, Tensor], Tensor]] = {
    "+": torch.logical_or,
    "*": torch.logical_and,
}
_LOGICAL = frozenset({"!", "and", "or", "min", "max"})


def evaluate_float(node: Node, values: Mapping[str, Tensor], like: Tensor) -> Tensor:
    """`evaluate`, with a boolean result (a bare comparison) as 0.0/1.0 in `like`'s dtype."""
    result = evaluate(node, values, like)
    return result.to(like.dtype) if result.dtype == torch.bool else result

"""`.fz` text to the IR: Lark's LALR parser with an inline transformer.

The transformer runs while the parser reduces (no parse tree is built), which keeps 10,000-rule
files fast and means no recursion over nested expressions. Every IR object gets a `Span`.
`parse()` raises `FuzzcError` with a location and the source attached, and nothing else: Lark's
exceptions are translated into words a rule author understands (see `fuzzc.language.syntax_errors`).

This module does structure only (names, numbers, which keyword goes where); meaning (unknown
terms, parameters out of order, ...) is `fuzzc.language.check`'s job, so that one run reports every
semantic problem at once.
"""

from __future__ import annotations

import math
import os
import re
import stat
import sys
import threading
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path
from typing import Any

import lark
from lark import Lark, Token, Transformer
from lark.exceptions import UnexpectedInput

from fuzzc import ir
from fuzzc.allocation import no_gc
from fuzzc.errors import FuzzcError, suggest
from fuzzc.language.lexer import RESERVED, FzLexer
from fuzzc.language.matlab_terms import MATLAB_MFS, MATLAB_PARAMETERS, as_fuzzc, same_order
from fuzzc.language.operators import DEFUZZIFIER_ALIASES, resolve_snorm, resolve_tnorm
from fuzzc.language.printer import Comment
from fuzzc.language.syntax_errors import translate
from fuzzc.terms import ALIASES, TERM_KINDS

GRAMMAR_PATH = Path(__file__).with_name("grammar.lark")

# Expressions deeper than this are refused with a located error: every consumer of the IR
# (equality, printing, compiling) walks expressions recursively, and Python's stack is finite.
MAX_EXPRESSION_DEPTH = 200

# `from obs[2]`: the observation itself, as opposed to a named feature
OBSERVATION = "obs"

# Files larger than this are refused before parsing, so a stray multi-gigabyte file cannot
# exhaust memory. 10,000-rule files are about 0.5 MB.
MAX_SOURCE_CHARS = 64 * 1024 * 1024


# ------------------------------------------------------------------------------ helpers


def token_span(file: str, token: Token) -> ir.Span:
    return ir.Span(file, token.line, token.column, token.end_line, token.end_column)


def join_spans(first: ir.Span | None, last: ir.Span | None) -> ir.Span | None:
    if first is None or last is None:
        return first or last
    return ir.Span(first.file, first.line, first.column, last.end_line, last.end_column)


_ESCAPES = {"n": "\n", "t": "\t", "r": "\r", "0": "\0"}
_ESCAPE_RE = re.compile(r"\\(u\{[0-9a-fA-F]{1,6}\}|.)", re.DOTALL)


def unescape(body: str) -> str:
    """The text of a quoted string or backquoted name: \\n \\t \\r \\0 \\u{hex}, else the char."""

    def one(match: re.Match[str]) -> str:
        code = match.group(1)
        if code.startswith("u{"):
            return chr(min(int(code[2:-1], 16), 0x10FFFF))
        return _ESCAPES.get(code, code)

    return _ESCAPE_RE.sub(one, body)


@dataclass(frozen=True)
class _Number:
    value: float
    text: str
    span: ir.Span


@dataclass(frozen=True)
class _Expr:
    """An expression under construction, with its nesting depth (never reaches the IR)."""

    node: ir.Expression
    depth: int


@dataclass(frozen=True)
class _RuleRun:
    """Consecutive plain rule lines, scanned by the lexer as one token (`rule_scanner`)."""

    rules: list[ir.Rule]


@dataclass(frozen=True)
class _Setting:
    """One `keyword value` line inside a block, before the block assembles them."""

    key: str
    value: Any
    span: ir.Span | None


@dataclass(frozen=True)
class _Monotone:
    """`monotone DIRECTION in A, B` inside a variable block: one declaration per input."""

    declarations: tuple[ir.Monotonicity, ...]
    span: ir.Span


@dataclass(frozen=True)
class _TermDecl:
    term: ir.Term
    # Keyword coefficients of a `linear(...)` term, resolved once all inputs are known.
    linear_keywords: tuple[tuple[str, float, ir.Span], ...] | None = None
    linear_positional: tuple[float, ...] = ()


# --------------------------------------------------------------------------- transformer


class _ToIR(Transformer):  # type: ignore[type-arg]
    """Callbacks run at each LALR reduction; `file` is set per parse (under `_LOCK`)."""

    file = "<string>"

    # -- leaves ---------------------------------------------------------------------------
    def _span(self, token: Token) -> ir.Span:
        return token_span(self.file, token)

    def _name(self, token: Token) -> str:
        if token.type == "QUOTED_NAME":
            return unescape(token[1:-1])
        if token.lower() in RESERVED:
            raise FuzzcError(
                f"expected a name, found the keyword '{token}'",
                self._span(token),
                hint=f"to use it as a name, write it in backquotes: `{token}`",
            )
        return str(token)

    def _string(self, token: Token) -> str:
        return unescape(token[1:-1])

    def number(self, children: list[Token]) -> _Number:
        (token,) = children
        text = str(token)
        try:
            value = float(text)
        except (ValueError, OverflowError):
            raise FuzzcError(f"not a number: {text[:40]!r}", self._span(token)) from None
        return _Number(value, text, self._span(token))

    def _integer(self, number: _Number, what: str, minimum: int = 0) -> int:
        if not math.isfinite(number.value) or number.value != int(number.value):
            raise FuzzcError(f"{what} must be a whole number, not {number.text[:40]}", number.span)
        value = int(number.value)
        if value < minimum:
            raise FuzzcError(f"{what} must be at least {minimum}, not {value}", number.span)
        return value

    def _interval(self, lo: _Number, hi: _Number) -> tuple[float, float]:
        return (lo.value, hi.value)

    # -- system ---------------------------------------------------------------------------
    def start(self, children: list[Any]) -> ir.FuzzySystem:
        header, *statements = children
        name, description, span = header
        settings: dict[str, _Setting] = {}
        inputs: list[ir.InputVariable] = []
        outputs: list[tuple[ir.OutputVariable, list[_TermDecl]]] = []
        blocks: list[ir.RuleBlock] = []
        safety: list[ir.SafetyConstraint] = []
        for statement in statements:
            if isinstance(statement, _Setting):
                _set_once(settings, statement, "the system")
            elif isinstance(statement, ir.InputVariable):
                inputs.append(statement)
            elif isinstance(statement, tuple) and isinstance(statement[0], ir.OutputVariable):
                outputs.append(statement)
            elif isinstance(statement, ir.RuleBlock):
                blocks.append(statement)
            else:
                safety.extend(statement)
        if "description" in settings:
            if description:
                raise FuzzcError(
                    "the system description is given twice",
                    settings["description"].span,
                    hint="keep either the text after the system name or the description line",
                )
            description = settings["description"].value
        input_names = tuple(v.name for v in inputs)
        resolved = tuple(_resolve_linear(var, decls, input_names) for var, decls in outputs)
        # Input terms may be linear too (unusual, but the IR allows it).
        return ir.FuzzySystem(
            name=name,
            inputs=tuple(inputs),
            outputs=resolved,
            rule_blocks=tuple(blocks),
            description=description,
            safety=tuple(safety),
            environment=settings["environment"].value if "environment" in settings else None,
            learn=settings["learn"].value if "learn" in settings else None,
            span=span,
        )

    def system_header(self, children: list[Any]) -> tuple[str, str, ir.Span]:
        name_token, description = children
        return (
            self._name(name_token),
            self._string(description) if description is not None else "",
            self._span(name_token),
        )

    def environment(self, children: list[Token]) -> _Setting:
        return _Setting("environment", self._string(children[0]), self._span(children[0]))

    def description(self, children: list[Token]) -> _Setting:
        return _Setting("description", self._string(children[0]), self._span(children[0]))

    # -- variables ------------------------------------------------------------------------
    def universe(self, children: list[_Number]) -> tuple[float, float, ir.Span | None]:
        lo, hi = children
        return lo.value, hi.value, join_spans(lo.span, hi.span)

    def _variable_settings(
        self, items: list[Any], allowed: set[str], kind: str, name: str
    ) -> tuple[dict[str, _Setting], list[_TermDecl]]:
        settings: dict[str, _Setting] = {}
        terms: list[_TermDecl] = []
        monotone: list[ir.Monotonicity] = []
        for item in items:
            if isinstance(item, _TermDecl):
                terms.append(item)
                continue
            if isinstance(item, _Monotone):
                if kind != "output":
                    raise FuzzcError(
                        "'monotone' is not a setting of an input variable",
                        item.span,
                        hint="declare it on the output: `monotone increasing in "
                        f"{name}` inside the output's block",
                    )
                monotone.extend(item.declarations)
                continue
            if item.key not in allowed:
                raise FuzzcError(
                    f"'{_KEYWORD_OF[item.key]}' is not a setting of an {kind} variable",
                    item.span,
                    hint=_WRONG_PLACE_HINTS.get((kind, item.key)),
                )
            _set_once(settings, item, f"{kind} {name!r}")
        if monotone:
            settings["monotone"] = _Setting("monotone", tuple(monotone), None)
        return settings, terms

    def input_block(self, children: list[Any]) -> ir.InputVariable:
        keyword, name_token, (lo, hi, _), *items, end = children
        name = self._name(name_token)
        settings, decls = self._variable_settings(items, _INPUT_SETTINGS, "input", name)
        value = _values(settings)
        binding = value.get("feature")  # a feature's name, or observation indices
        terms = tuple(_resolve_linear_term(d, None) for d in decls)
        return ir.InputVariable(
            name=name,
            minimum=lo,
            maximum=hi,
            terms=terms,
            description=value.get("description", ""),
            unit=value.get("unit"),
            enabled=value.get("enabled", True),
            lock_range=value.get("clamp", True),
            feature=binding if isinstance(binding, str) else None,
            observation=binding if isinstance(binding, tuple) else None,
            learn=value.get("learn"),
            span=join_spans(self._span(keyword), self._span(end)),
        )

    def output_block(self, children: list[Any]) -> tuple[ir.OutputVariable, list[_TermDecl]]:
        keyword, name_token, (lo, hi, _), *items, end = children
        name = self._name(name_token)
        span = join_spans(self._span(keyword), self._span(end))
        settings, decls = self._variable_settings(items, _OUTPUT_SETTINGS, "output", name)
        value = _values(settings)
        if "default" not in value:
            raise FuzzcError(
                f"output {name!r} has no default value",
                token_span(self.file, name_token),
                hint="say what it outputs when no rule fires, e.g. `default 0` "
                "(write `default nan` if NaN is really what you want)",
            )
        variable = ir.OutputVariable(
            name=name,
            minimum=lo,
            maximum=hi,
            terms=(),
            description=value.get("description", ""),
            unit=value.get("unit"),
            enabled=value.get("enabled", True),
            aggregation=value.get("aggregation", _default_aggregation(value.get("defuzzifier"))),
            defuzzifier=value.get("defuzzifier"),
            default=value["default"],
            lock_previous=value.get("keep_previous", False),
            lock_range=value.get("clamp", False),
            action=value.get("action"),
            learn=value.get("learn"),
            span=span,
            monotone=value.get("monotone", ()),
        )
        return variable, decls

    def monotone(self, children: list[Token]) -> _Monotone:
        direction, *names = children
        declarations = tuple(
            ir.Monotonicity(self._name(n), direction.lower(), self._span(n)) for n in names
        )
        return _Monotone(declarations, self._span(direction))

    def unit(self, children: list[Token]) -> _Setting:
        return _Setting("unit", self._string(children[0]), self._span(children[0]))

    def feature(self, children: list[Token]) -> _Setting:
        (token,) = children
        text = self._string(token) if token.type == "STRING" else self._name(token)
        return _Setting("feature", text, self._span(token))

    def observation(self, children: list[Any]) -> _Setting:
        name_token, *numbers = children
        if self._name(name_token) != OBSERVATION:
            raise FuzzcError(
                f"only `{OBSERVATION}[...]` takes an index, not {self._name(name_token)!r}",
                self._span(name_token),
                hint=f"`from {OBSERVATION}[2]` reads element 2 of the observation; "
                "`from NAME` reads a named feature",
            )
        indices = tuple(self._integer(n, "an observation index") for n in numbers)
        span = join_spans(self._span(name_token), numbers[-1].span)
        # the same setting as `from FEATURE`: giving both is "'from' is given twice"
        return _Setting("feature", indices, span)

    def action(self, children: list[_Number]) -> _Setting:
        (number,) = children
        return _Setting("action", self._integer(number, "an action index"), number.span)

    def switch(self, children: list[Token]) -> tuple[bool, ir.Span]:
        (token,) = children
        return token.type == "ON", self._span(token)

    def clamp(self, children: list[Any]) -> _Setting:
        on, span = children[0]
        return _Setting("clamp", on, span)

    def enabled(self, children: list[Any]) -> _Setting:
        on, span = children[0]
        return _Setting("enabled", on, span)

    def aggregation(self, children: list[tuple[str | None, ir.Span]]) -> _Setting:
        ((name, span),) = children
        return _Setting("aggregation", _operator(name, span, "aggregation", snorm=True), span)

    def operator(self, children: list[Token]) -> tuple[str | None, ir.Span]:
        (token,) = children
        name = self._name(token)
        return (None if name.lower() == "none" and token.type == "NAME" else name), self._span(
            token
        )

    def defuzzifier(self, children: list[Any]) -> _Setting:
        name_token, *options = children
        span = self._span(name_token)
        name = self._name(name_token)
        if name.lower() == "none" and name_token.type == "NAME":
            if options:
                raise FuzzcError("`defuzzifier none` takes no options", options[0].span)
            return _Setting("defuzzifier", None, span)
        kind = DEFUZZIFIER_ALIASES.get(name.lower()) or DEFUZZIFIER_ALIASES.get(_snake(name))
        if kind is None:
            raise FuzzcError(
                f"unknown defuzzifier {name!r}",
                span,
                hint=suggest(name, DEFUZZIFIER_ALIASES)
                or "use one of " + ", ".join(ir.DEFUZZIFIERS),
            )
        fields: dict[str, _Setting] = {}
        for option in options:
            _set_once(fields, option, f"defuzzifier {name!r}", same=("resolution", "samples"))
        resolution, sampling = 1000, "midpoint"
        if "resolution" in fields:
            resolution = fields["resolution"].value
        if "samples" in fields:
            resolution, sampling = fields["samples"].value, "linspace"
        ts_type = fields["ts_type"].value if "ts_type" in fields else None
        return _Setting("defuzzifier", ir.Defuzzifier(kind, resolution, sampling, ts_type), span)

    def resolution(self, children: list[_Number]) -> _Setting:
        (number,) = children
        return _Setting("resolution", self._integer(number, "a resolution", 1), number.span)

    def samples(self, children: list[_Number]) -> _Setting:
        (number,) = children
        # `resolution` and `samples` exclude each other; both count as one setting.
        return _Setting("samples", self._integer(number, "a number of samples", 2), number.span)

    def ts_type(self, children: list[Token]) -> _Setting:
        (token,) = children
        return _Setting("ts_type", token.lower(), self._span(token))

    def default(self, children: list[_Number]) -> _Setting:
        (number,) = children
        return _Setting("default", number.value, number.span)

    def keep_previous(self, children: list[Any]) -> _Setting:
        return _Setting("keep_previous", True, None)

    def learn_spec(self, children: list[Any]) -> _Setting:
        token, *rest = children
        if token.type == "FIXED":
            return _Setting("learn", ir.Learn(enabled=False), self._span(token))
        bounds = rest[0] if rest else None
        return _Setting("learn", ir.Learn(enabled=True, bounds=bounds), self._span(token))

    def within(self, children: list[tuple[float, float]]) -> tuple[float, float]:
        return children[0]

    def interval(self, children: list[_Number]) -> tuple[float, float]:
        lo, hi = children
        return (lo.value, hi.value)

    # -- terms ----------------------------------------------------------------------------
    def term(self, children: list[Any]) -> _TermDecl:
        keyword, name_token, kind_token, arguments, *options = children
        name = self._name(name_token)
        kind_text = self._name(kind_token)
        kind_span = self._span(kind_token)
        arguments = arguments or []
        kind = ALIASES.get(kind_text.lower()) or ALIASES.get(_snake(kind_text))
        if kind is None and kind_text.lower() in MATLAB_MFS:
            kind = _matlab_kind(kind_text.lower(), kind_span, arguments)
        if kind is None:
            raise FuzzcError(
                f"unknown kind of term {kind_text!r}",
                kind_span,
                hint=suggest(kind_text, ALIASES) or "see `fuzzc.terms` for the list",
            )
        settings: dict[str, _Setting] = {}
        for option in options:
            _set_once(settings, option, f"term {name!r}")
        height = settings["height"].value if "height" in settings else 1.0
        learn = settings["learn"].value if "learn" in settings else None
        end_span = options[-1].span if options and options[-1].span else kind_span
        span = join_spans(self._span(keyword), end_span)
        base = ir.Term(name, kind, (), height, None, learn, span)
        return _term_arguments(base, kind_span, arguments)

    def arguments(self, children: list[Any]) -> list[Any]:
        return children

    def positional(self, children: list[_Number]) -> tuple[str, _Number]:
        return ("positional", children[0])

    def keyword(self, children: list[Any]) -> tuple[str, tuple[str, _Number, ir.Span]]:
        name_token, number = children
        return ("keyword", (self._name(name_token), number, self._span(name_token)))

    def point(self, children: list[_Number]) -> tuple[str, tuple[_Number, _Number]]:
        return ("point", (children[0], children[1]))

    def formula(self, children: list[Token]) -> tuple[str, tuple[str, ir.Span]]:
        return ("formula", (self._string(children[0]), self._span(children[0])))

    def height(self, children: list[_Number]) -> _Setting:
        return _Setting("height", children[0].value, children[0].span)

    # -- rule blocks ----------------------------------------------------------------------
    def rules_block(self, children: list[Any]) -> ir.RuleBlock:
        keyword, name_token, *items, end = children
        # An unnamed block (`rules` alone) is the IR's name "", as the importers produce.
        name = self._name(name_token) if name_token is not None else ""
        owner = f"rules {name!r}" if name else f"the unnamed rule block at {keyword.line}"
        settings: dict[str, _Setting] = {}
        rules: list[ir.Rule] = []
        for item in items:
            if isinstance(item, ir.Rule):
                rules.append(item)
            elif isinstance(item, _RuleRun):
                rules.extend(item.rules)
            else:
                _set_once(settings, item, owner)
        value = _values(settings)
        role = value.get("role")
        return ir.RuleBlock(
            name=name,
            rules=tuple(rules),
            description=value.get("description", ""),
            enabled=value.get("enabled", True),
            conjunction=value.get("conjunction", "minimum"),
            disjunction=value.get("disjunction", "maximum"),
            implication=value.get("implication", "minimum"),
            activation=value.get("activation", ir.Activation()),
            role=role[0] if role else None,
            fusion=value.get("fusion", role[1] if role else None),
            span=join_spans(self._span(keyword), self._span(end)),
        )

    def role(self, children: list[Token | None]) -> _Setting:
        role, fusion = children
        assert role is not None
        return _Setting(
            "role", (role.lower(), fusion.lower() if fusion else None), self._span(role)
        )

    def fusion(self, children: list[Token]) -> _Setting:
        return _Setting("fusion", children[0].lower(), self._span(children[0]))

    def conjunction(self, children: list[tuple[str | None, ir.Span]]) -> _Setting:
        ((name, span),) = children
        return _Setting("conjunction", _operator(name, span, "conjunction", snorm=False), span)

    def disjunction(self, children: list[tuple[str | None, ir.Span]]) -> _Setting:
        ((name, span),) = children
        return _Setting("disjunction", _operator(name, span, "disjunction", snorm=True), span)

    def implication(self, children: list[tuple[str | None, ir.Span]]) -> _Setting:
        ((name, span),) = children
        return _Setting("implication", _operator(name, span, "implication", snorm=False), span)

    def activation(self, children: list[Any]) -> _Setting:
        name_token, count, comparison, threshold_cmp, threshold_kw, threshold = children
        span = self._span(name_token)
        kind = self._name(name_token).lower()
        if kind not in ir.ACTIVATIONS:
            raise FuzzcError(
                f"unknown activation {self._name(name_token)!r}",
                span,
                hint=suggest(kind, ir.ACTIVATIONS) or "use one of " + ", ".join(ir.ACTIVATIONS),
            )
        if comparison is not None and threshold is not None:
            raise FuzzcError(
                "give the threshold once: either `>= 0.5` or `threshold 0.5`", threshold.span
            )
        value = ir.Activation(
            kind=kind,
            count=self._integer(count, "a number of rules") if count is not None else None,
            comparison=str(comparison) if comparison is not None else None,
            threshold=(
                threshold_cmp.value
                if threshold_cmp is not None
                else threshold.value
                if threshold is not None
                else None
            ),
        )
        return _Setting("activation", value, span)

    def rule(self, children: list[Any]) -> ir.Rule:
        disabled, rule_kw, name_token, if_kw, expression, consequents, weight, learn = children
        first = disabled or rule_kw or if_kw
        last = consequents[-1].span
        if weight is not None:
            last = weight.span
        if learn is not None:
            last = learn.span
        return ir.Rule(
            antecedent=expression.node,
            consequents=tuple(consequents),
            weight=weight.value if weight is not None else 1.0,
            name=self._name(name_token) if name_token is not None else None,
            enabled=disabled is None,
            learn_weight=learn.value if learn is not None else None,
            span=join_spans(self._span(first), last),
        )

    def fast_rule(self, children: list[Token]) -> _RuleRun:
        return _RuleRun(children[0].value)  # type: ignore[arg-type]

    def weight(self, children: list[_Number]) -> _Number:
        return children[0]

    def consequents(self, children: list[Any]) -> list[ir.Proposition]:
        flat: list[ir.Proposition] = []
        for child in children:  # a parenthesised group arrives as its own list
            flat.extend(child if isinstance(child, list) else [child.node])
        return flat

    # -- expressions ----------------------------------------------------------------------
    def _nest(self, node: ir.Expression, depth: int) -> _Expr:
        if depth > MAX_EXPRESSION_DEPTH:
            raise FuzzcError(
                f"this condition nests more than {MAX_EXPRESSION_DEPTH} levels deep",
                node.span,
                hint="split it into several rules",
            )
        return _Expr(node, depth)

    def or_(self, children: list[_Expr]) -> _Expr:
        left, right = children
        span = join_spans(left.node.span, right.node.span)
        return self._nest(ir.Or(left.node, right.node, span), max(left.depth, right.depth) + 1)

    def and_(self, children: list[_Expr]) -> _Expr:
        left, right = children
        span = join_spans(left.node.span, right.node.span)
        return self._nest(ir.And(left.node, right.node, span), max(left.depth, right.depth) + 1)

    def not_(self, children: list[Any]) -> _Expr:
        keyword, operand = children
        span = join_spans(self._span(keyword), operand.node.span)
        return self._nest(ir.Not(operand.node, span), operand.depth + 1)

    def proposition(self, children: list[Any]) -> _Expr:
        variable, _is, *hedges, term = children
        if term.type == "NAME" and term.lower() in RESERVED:
            raise FuzzcError(
                f"expected a term name after 'is', found '{term}'",
                self._span(term),
                hint="hedges (very, somewhat, extremely, seldom, not) go before the term",
            )
        span = join_spans(self._span(variable), self._span(term))
        node = ir.Proposition(self._name(variable), self._name(term), tuple(hedges), span)
        return _Expr(node, 1)

    def any_proposition(self, children: list[Any]) -> _Expr:
        variable, _is, *hedges, any_token = children
        span = join_spans(self._span(variable), self._span(any_token))
        node = ir.Proposition(self._name(variable), None, (*hedges, "any"), span)
        return _Expr(node, 1)

    def hedge(self, children: list[Token]) -> str:
        return children[0].lower()

    # -- safety ---------------------------------------------------------------------------
    def safety_block(self, children: list[Any]) -> list[ir.SafetyConstraint]:
        return children[1:-1]

    def bound(self, children: list[Any]) -> ir.SafetyConstraint:
        name, _if, condition, output, op, value = children
        first = name or _if or output
        if op not in ("<=", ">="):
            raise FuzzcError(
                f"a safety limit is `<=` or `>=`, not `{op}`",
                self._span(op),
                hint="write `OUTPUT in [lo, hi]` for both limits at once",
            )
        return ir.SafetyConstraint(
            output=self._name(output),
            op=str(op),
            bounds=(value.value, value.value),
            condition=condition.node if condition is not None else None,
            name=self._name(name) if name is not None else None,
            span=join_spans(self._span(first), value.span),
        )

    def range(self, children: list[Any]) -> ir.SafetyConstraint:
        name, _if, condition, output, bounds = children
        first = name or _if or output
        return ir.SafetyConstraint(
            output=self._name(output),
            op="in",
            bounds=bounds,
            condition=condition.node if condition is not None else None,
            name=self._name(name) if name is not None else None,
            span=join_spans(self._span(first), self._span(output)),
        )


# ---------------------------------------------------------------------- block assembling

_INPUT_SETTINGS = {"description", "unit", "feature", "learn", "clamp", "enabled"}
_OUTPUT_SETTINGS = {
    "description",
    "unit",
    "action",
    "learn",
    "clamp",
    "enabled",
    "aggregation",
    "defuzzifier",
    "default",
    "keep_previous",
}
_KEYWORD_OF = {
    "feature": "from",
    "action": "to action",
    "keep_previous": "keep previous",
    "clamp": "clamp",
}
_KEYWORD_OF.update({k: k for k in _OUTPUT_SETTINGS | _INPUT_SETTINGS if k not in _KEYWORD_OF})
_WRONG_PLACE_HINTS = {
    ("input", "action"): "inputs read features (`from FEATURE`); outputs act (`to action N`)",
    ("output", "feature"): "outputs act on an action (`to action N`); inputs read features",
    ("input", "default"): "only outputs have a default (the value when no rule fires)",
    ("input", "defuzzifier"): "only outputs are defuzzified",
    ("input", "aggregation"): "only outputs aggregate rule conclusions",
}


def _default_aggregation(defuzzifier: ir.Defuzzifier | None) -> str | None:
    """`maximum` for an integrated output; none for a weighted one (Takagi-Sugeno, Tsukamoto):
    each rule's conclusion counts apart, as in MATLAB's Sugeno systems and fuzzylite's default,
    so that such an output exports to FIS."""
    if defuzzifier is not None and defuzzifier.kind in ir.WEIGHTED_DEFUZZIFIERS:
        return None
    return "maximum"


def _values(settings: dict[str, _Setting]) -> dict[str, Any]:
    return {key: setting.value for key, setting in settings.items()}


def _set_once(
    settings: dict[str, _Setting],
    item: _Setting,
    owner: str,
    same: tuple[str, ...] = (),
) -> None:
    keys = same if item.key in same else (item.key,)
    for key in keys:
        if key in settings:
            previous = settings[key].span
            where = f" (first at {previous.line}:{previous.column})" if previous else ""
            raise FuzzcError(
                f"'{_KEYWORD_OF.get(key, key)}' is given twice for {owner}{where}", item.span
            )
    settings[item.key] = item


def _snake(name: str) -> str:
    """FLL and MATLAB spellings to ours: AlgebraicProduct -> algebraic_product, gbell -> gbell."""
    name = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name)
    return name.replace("-", "_").lower()


def _operator(name: str | None, span: ir.Span, setting: str, *, snorm: bool) -> str | None:
    if name is None:
        return None
    resolve = resolve_snorm if snorm else resolve_tnorm
    resolved = resolve(name) or resolve(_snake(name))
    if resolved is None:
        family = ir.SNORMS if snorm else ir.TNORMS
        kind = "an s-norm" if snorm else "a t-norm"
        raise FuzzcError(
            f"unknown {setting} operator {name!r}: {setting} takes {kind}",
            span,
            hint=suggest(_snake(name), family) or "use one of " + ", ".join(family) + " or none",
        )
    return resolved


def _matlab_kind(name: str, span: ir.Span, arguments: list[Any]) -> str:
    """MATLAB's `trimf` is fuzzc's triangle; `gaussmf`, whose [sigma c] fuzzc orders the other
    way round, is refused with the fuzzc term its numbers make (see matlab_terms)."""
    kind, _ = MATLAB_MFS[name]
    if same_order(name):
        return kind
    numbers = [a.value for tag, a in arguments if tag == "positional"]
    rewritten = as_fuzzc(name, numbers if len(numbers) == len(arguments) else None)
    raise FuzzcError(
        f"'{name}' is MATLAB's name for a {kind}, whose parameters it orders "
        f"{MATLAB_PARAMETERS[name]}; fuzzc's {kind} takes {', '.join(TERM_KINDS[kind].params)}",
        span,
        hint=f"write {rewritten}",
    )


def _term_arguments(base: ir.Term, kind_span: ir.Span, arguments: list[Any]) -> _TermDecl:
    """Map `(positional..., keyword=...)` onto the kind's positional parameters."""
    kind = TERM_KINDS[base.kind]
    positional = [a for tag, a in arguments if tag == "positional"]
    keywords = [a for tag, a in arguments if tag == "keyword"]
    points = [a for tag, a in arguments if tag == "point"]
    formulas = [a for tag, a in arguments if tag == "formula"]
    tags = [tag for tag, _ in arguments]
    if "keyword" in tags and "positional" in tags[tags.index("keyword") :]:
        span = positional[-1].span
        raise FuzzcError("a positional argument follows a keyword argument", span)

    if base.kind == "function":
        if len(formulas) != 1 or len(arguments) != 1:
            raise FuzzcError(
                "a function term takes one quoted formula",
                kind_span,
                hint='e.g. function("0.1 * distance + sin(heading)")',
            )
        return _TermDecl(replace(base, formula=formulas[0][0]))
    if formulas:
        raise FuzzcError(
            f"a {base.kind} term takes numbers, not a quoted formula",
            formulas[0][1],
            hint="only `function(...)` takes a formula",
        )
    if base.kind == "discrete":
        if keywords:
            raise FuzzcError("a discrete term takes (x, y) points", keywords[0][2])
        if points and positional:
            raise FuzzcError(
                "write every point of a discrete term as (x, y), or none of them",
                positional[0].span,
            )
        values = [n.value for point in points for n in point] or [n.value for n in positional]
        return _TermDecl(replace(base, params=tuple(values)))
    if points:
        raise FuzzcError(
            f"a {base.kind} term takes numbers, not (x, y) points",
            points[0][0].span,
            hint="only `discrete(...)` takes points",
        )
    if base.kind == "linear":
        if keywords:
            return _TermDecl(
                base,
                linear_keywords=tuple((n, v.value, s) for n, v, s in keywords),
                linear_positional=tuple(n.value for n in positional),
            )
        return _TermDecl(replace(base, params=tuple(n.value for n in positional)))

    # Fixed-arity kinds. A wrong count of positional numbers is kept (check reports it with
    # every other problem); keyword arguments must name the kind's parameters exactly.
    if not keywords:
        return _TermDecl(replace(base, params=tuple(n.value for n in positional)))
    names = kind.params
    values: dict[str, float] = {
        names[i]: n.value for i, n in enumerate(positional) if i < len(names)
    }
    if len(positional) > len(names):
        raise FuzzcError(
            f"a {base.kind} term takes {len(names)} parameters ({', '.join(names)})",
            positional[len(names)].span,
        )
    for name, number, span in keywords:
        if name not in names:
            raise FuzzcError(
                f"a {base.kind} term has no parameter {name!r}",
                span,
                hint=suggest(name, names) or f"its parameters are {', '.join(names)}",
            )
        if name in values:
            raise FuzzcError(f"parameter {name!r} is given twice", span)
        values[name] = number.value
    missing = [n for n in names if n not in values]
    if missing:
        raise FuzzcError(
            f"term {base.name!r} lacks the parameter{'s' if len(missing) > 1 else ''} "
            + ", ".join(missing),
            kind_span,
            hint=f"a {base.kind} term takes {', '.join(names)}",
        )
    return _TermDecl(replace(base, params=tuple(values[n] for n in names)))


def _resolve_linear_term(decl: _TermDecl, inputs: tuple[str, ...] | None) -> ir.Term:
    if decl.linear_keywords is None:
        return decl.term
    if inputs is None:
        span = decl.linear_keywords[0][2]
        raise FuzzcError(
            "only output terms can be linear with named coefficients",
            span,
            hint="write the coefficients positionally",
        )
    if decl.linear_positional:
        raise FuzzcError(
            "write a linear term's coefficients all by name or all by position",
            decl.linear_keywords[0][2],
        )
    coefficients: dict[str, float] = {}
    for name, value, span in decl.linear_keywords:
        if name != "constant" and name not in inputs:
            raise FuzzcError(
                f"linear term {decl.term.name!r}: {name!r} is not an input",
                span,
                hint=suggest(name, (*inputs, "constant"))
                or "name one coefficient per input, and `constant`",
            )
        if name in coefficients:
            raise FuzzcError(f"coefficient {name!r} is given twice", span)
        coefficients[name] = value
    missing = [n for n in (*inputs, "constant") if n not in coefficients]
    if missing:
        raise FuzzcError(
            f"linear term {decl.term.name!r} lacks a coefficient for " + ", ".join(missing),
            decl.term.span,
            hint="give one coefficient per input (0 for inputs it ignores) and the constant",
        )
    params = tuple(coefficients[n] for n in (*inputs, "constant"))
    return replace(decl.term, params=params)


def _resolve_linear(
    variable: ir.OutputVariable, decls: list[_TermDecl], inputs: tuple[str, ...]
) -> ir.OutputVariable:
    terms = tuple(_resolve_linear_term(d, inputs) for d in decls)
    return replace(variable, terms=terms)


# ---------------------------------------------------------------------------------- entry

_LOCK = threading.RLock()


# Comment tokens of the parse in progress (under `_LOCK`), for `parse_with_comments`.
_COMMENTS: list[Token] = []


def grammar_cache() -> str | bool:
    """Where Lark keeps the analysed grammar between processes, or False for no cache.

    Building the LALR tables takes 0.12 s, a tenth of `fuzzc compile` on 10,000 rules; loading
    them takes 0.02 s. Lark names the grammar, its options and its own version in the file and
    rebuilds (and rewrites) it when any differs, or when it cannot read it. The file is a pickle,
    so it lives in a folder only this user can write (`$XDG_CACHE_HOME/fuzzc`, else
    `~/.cache/fuzzc`), never in the shared temporary folder Lark would pick; anything else
    (no home, a folder others can write) means no cache. FUZZC_NO_CACHE=1 turns it off.
    """
    if os.environ.get("FUZZC_NO_CACHE"):
        return False
    try:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        folder = base / "fuzzc"
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        status = folder.stat()
    except (OSError, RuntimeError):  # RuntimeError: Path.home() without a home
        return False
    owner = os.getuid() if hasattr(os, "getuid") else status.st_uid  # no owners on Windows
    if status.st_uid != owner or status.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return False
    version = "{}{}".format(*sys.version_info[:2])
    return str(folder / f"grammar-lark{lark.__version__}-py{version}.cache")


@cache
def _parser() -> tuple[Lark, _ToIR]:
    transformer = _ToIR()
    lark_parser = Lark(
        GRAMMAR_PATH.read_text(encoding="utf-8"),
        parser="lalr",
        lexer=FzLexer,
        transformer=transformer,
        maybe_placeholders=True,
        cache=grammar_cache(),
    )
    lexer = lark_parser.parser.lexer
    lexer.comments = _COMMENTS
    lexer.max_depth = MAX_EXPRESSION_DEPTH
    return lark_parser, transformer


def parse_with_comments(text: str, file: str = "<string>") -> tuple[ir.FuzzySystem, list[Comment]]:
    """Like `parse`, and the source's comments, for `fuzzc fmt` to put back."""
    with _LOCK, no_gc():
        _COMMENTS.clear()
        try:
            system = _parse_locked(text, file)
            tokens = list(_COMMENTS)
        finally:
            _COMMENTS.clear()
    comments = []
    for token in tokens:
        line_start = text.rfind("\n", 0, token.start_pos) + 1
        before = text[line_start : token.start_pos]
        if before.strip():
            next_line, next_word = token.line, before.split()[0]
        else:
            next_line, next_word = _next_code_line(text, token.end_pos)
        comment = Comment(
            token.line, str(token).rstrip(), bool(before.strip()), next_line, next_word
        )
        comments.append(comment)
    return system, comments


def _next_code_line(text: str, position: int) -> tuple[int | None, str | None]:
    """(line number, first word) of the first line after `position` with code on it."""
    line = text.count("\n", 0, position) + 1
    for raw in text[position:].split("\n")[1:]:
        line += 1
        code = raw.split("#", 1)[0].strip()
        if code:
            return line, code.split()[0]
    return None, None


def parse(text: str, file: str = "<string>") -> ir.FuzzySystem:
    """Parse `.fz` source into a FuzzySystem; any failure is a located FuzzcError."""
    with _LOCK, no_gc():
        try:
            return _parse_locked(text, file)
        finally:
            _COMMENTS.clear()


def _parse_locked(text: str, file: str) -> ir.FuzzySystem:
    lark, transformer = _parser()
    try:
        if len(text) > MAX_SOURCE_CHARS:
            raise FuzzcError(
                f"the file is too large to be a rule file ({len(text) // 2**20} MiB)",
                ir.Span(file, 1, 1),
            )
        transformer.file = lark.parser.lexer.file = file
        return lark.parse(text)  # type: ignore[return-value]
    except FuzzcError as err:
        err.source = text
        if err.span is None:
            err.span = ir.Span(file, 1, 1)
        raise
    except UnexpectedInput as err:
        raise translate(err, text, file, lark.terminals) from None
    except Exception as err:  # noqa: BLE001 - the contract: nothing but FuzzcError escapes
        # The grammar and transformer are written to never get here; if they do, the user still
        # gets a located message rather than a traceback.
        raise FuzzcError(
            f"cannot parse this file ({type(err).__name__}: {err})",
            ir.Span(file, 1, 1),
            source=text,
        ) from None

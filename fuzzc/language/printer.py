"""The IR as canonical `.fz` text: one layout, every field kept, `parse(to_text(s)) == s`.

Layout: settings that differ from the language defaults, in a fixed order; term columns aligned;
numbers at full precision (`repr`, with whole numbers written without `.0`); names that are not
plain identifiers, or that are words of the language, in backquotes; expressions with the
parentheses the precedence (NOT over AND over OR, left-associative) needs and no others.

Comments: `to_text(system, comments)` puts each comment back before the construct that followed
it in the source (or at the end of that construct's line when it trailed it). Constructs that have
no span of their own (a `clamp` line) pass their comments on to the next construct.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from fuzzc import ir

INDENT = "    "

_PLAIN_NAME = re.compile(r"(?!\d)\w+(?:\.\w+)*")
# Words of the language that would read as keywords (or numbers) where a name stands; `none`
# stays bare because no name position ever takes the keyword `none`.
_LANGUAGE_WORDS = """
    if then and or with is end not any very somewhat extremely seldom term input output rules
    rule safety system learn fixed within in inf infinity nan on off true false yes no
    default disabled threshold role fusion advisory gating supervisory additive multiplicative
    mixture automatic takagi_sugeno tsukamoto inverse_tsukamoto description unit from to action
    clamp enabled aggregation defuzzifier resolution samples keep previous height conjunction
    disjunction implication activation environment monotone increasing decreasing"""
QUOTED_WORDS = frozenset(_LANGUAGE_WORDS.split())


@dataclass(frozen=True)
class Comment:
    """A `#` comment of the source: its line, and whether code stood before it on that line."""

    line: int
    text: str
    trailing: bool = False
    # The code the comment belongs to: the next code line (its own line when trailing) and
    # that line's first word, so comments on settings (`default 0  # ...`) find their line.
    next_line: int | None = None
    next_word: str | None = None


# ------------------------------------------------------------------------------ atoms


def format_name(name: str) -> str:
    if _PLAIN_NAME.fullmatch(name) and name.lower() not in QUOTED_WORDS:
        return name
    return "`" + _escape(name, "`") + "`"


def format_string(text: str) -> str:
    return '"' + _escape(text, '"') + '"'


def _escape(text: str, quote: str) -> str:
    out = []
    for char in text:
        if char in ("\\", quote):
            out.append("\\" + char)
        elif char == "\n":
            out.append("\\n")
        elif char == "\t":
            out.append("\\t")
        elif char == "\r":
            out.append("\\r")
        elif not char.isprintable():
            out.append(f"\\u{{{ord(char):x}}}")
        else:
            out.append(char)
    return "".join(out)


def format_number(value: float) -> str:
    """Full precision; 4 rather than 4.0 for readability (both parse to the same float)."""
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if value.is_integer() and abs(value) < 1e15:
        # int() drops the sign of -0.0, which reads back as +0.0
        return str(int(value)) if value or math.copysign(1.0, value) > 0 else "-0"
    return repr(value)


def _interval(lo: float, hi: float) -> str:
    return f"[{format_number(lo)}, {format_number(hi)}]"


def _learn(learn: ir.Learn | None) -> str:
    if learn is None:
        return ""
    if not learn.enabled:
        return " fixed"
    if learn.bounds is None:
        return " learn"
    return f" learn within {_interval(*learn.bounds)}"


# -------------------------------------------------------------------------- expressions

_PRECEDENCE = {ir.Or: 1, ir.And: 2, ir.Not: 3, ir.Proposition: 4}


def format_proposition(p: ir.Proposition) -> str:
    hedges = list(p.hedges)
    if p.term is None:
        # `any` ends a proposition; the IR's `any` hedge is the term's place.
        if hedges and hedges[-1] == "any":
            hedges.pop()
        words = [*hedges, "any"]
    else:
        words = [h for h in hedges if h != "any"] + [format_name(p.term)]
    return f"{format_name(p.variable)} is {' '.join(words)}"


def format_expression(expression: ir.Expression) -> str:
    if isinstance(expression, ir.Proposition):
        return format_proposition(expression)
    if isinstance(expression, ir.Not):
        operand = format_expression(expression.operand)
        if _PRECEDENCE[type(expression.operand)] < _PRECEDENCE[ir.Not]:
            operand = f"({operand})"
        return f"not {operand}"
    own = _PRECEDENCE[type(expression)]
    word = "and" if isinstance(expression, ir.And) else "or"
    left = format_expression(expression.left)
    right = format_expression(expression.right)
    # Left-associative: a right operand of the same precedence needs parentheses.
    if _PRECEDENCE[type(expression.left)] < own:
        left = f"({left})"
    if _PRECEDENCE[type(expression.right)] <= own:
        right = f"({right})"
    return f"{left} {word} {right}"


# -------------------------------------------------------------------------------- terms


def _term_arguments(term: ir.Term, inputs: Sequence[str]) -> str:
    params = term.params
    if term.kind == "function":
        return format_string(term.formula or "")
    if term.kind == "discrete" and len(params) % 2 == 0 and params:
        pairs = zip(params[::2], params[1::2], strict=True)
        return ", ".join(f"({format_number(x)}, {format_number(y)})" for x, y in pairs)
    if (
        term.kind == "linear"
        and len(params) == len(inputs) + 1
        and "constant" not in inputs
        and len(set(inputs)) == len(inputs)
    ):
        names = (*inputs, "constant")
        return ", ".join(
            f"{format_name(n)}={format_number(v)}" for n, v in zip(names, params, strict=True)
        )
    return ", ".join(format_number(p) for p in params)


def _term_lines(
    terms: Sequence[ir.Term], inputs: Sequence[str]
) -> list[tuple[str, ir.Span | None]]:
    width = max((len(format_name(t.name)) for t in terms), default=0)
    lines = []
    for term in terms:
        text = f"{INDENT}term {format_name(term.name):<{width}}  {term.kind}("
        text += _term_arguments(term, inputs) + ")"
        if term.height != 1.0:
            text += f" height {format_number(term.height)}"
        text += _learn(term.learn)
        lines.append((text, term.span))
    return lines


# ---------------------------------------------------------------------------- sections

_Line = tuple[str, ir.Span | None]


def _input_lines(v: ir.InputVariable) -> list[_Line]:
    header = f"input {format_name(v.name)} {_interval(v.minimum, v.maximum)}"
    if v.unit is not None:
        header += f" unit {format_string(v.unit)}"
    if v.feature is not None:
        header += f" from {format_name(v.feature)}"
    if v.observation is not None:
        header += f" from obs[{', '.join(str(i) for i in v.observation)}]"
    header += _learn(v.learn)
    lines: list[_Line] = [(header, v.span)]
    if v.description:
        lines.append((f"{INDENT}description {format_string(v.description)}", None))
    if not v.enabled:
        lines.append((f"{INDENT}enabled off", None))
    if not v.lock_range:
        lines.append((f"{INDENT}clamp off", None))
    lines.extend(_term_lines(v.terms, ()))
    lines.append(("end", None))
    return lines


def _defuzzifier(d: ir.Defuzzifier | None) -> str:
    if d is None:
        return "defuzzifier none"
    text = f"defuzzifier {d.kind}"
    if d.sampling == "linspace":
        text += f" samples {d.resolution}"
    elif d.kind in ir.INTEGRAL_DEFUZZIFIERS or d.resolution != 1000:
        text += f" resolution {d.resolution}"
    if d.ts_type is not None:
        text += f" {d.ts_type}"
    return text


def _output_lines(v: ir.OutputVariable, inputs: Sequence[str]) -> list[_Line]:
    header = f"output {format_name(v.name)} {_interval(v.minimum, v.maximum)}"
    if v.unit is not None:
        header += f" unit {format_string(v.unit)}"
    if v.action is not None:
        header += f" to action {v.action}"
    header += _learn(v.learn)
    lines: list[_Line] = [(header, v.span)]
    if v.description:
        lines.append((f"{INDENT}description {format_string(v.description)}", None))
    if not v.enabled:
        lines.append((f"{INDENT}enabled off", None))
    lines.extend(_term_lines(v.terms, inputs))
    lines.append((f"{INDENT}aggregation {v.aggregation or 'none'}", None))
    if v.defuzzifier is not None:
        lines.append((f"{INDENT}{_defuzzifier(v.defuzzifier)}", None))
    lines.append((f"{INDENT}default {format_number(v.default)}", None))
    if v.lock_previous:
        lines.append((f"{INDENT}keep previous", None))
    if v.lock_range:
        lines.append((f"{INDENT}clamp on", None))
    for m in v.monotone:
        lines.append((f"{INDENT}monotone {m.direction} in {format_name(m.input)}", m.span))
    lines.append(("end", None))
    return lines


def _activation(a: ir.Activation) -> str:
    text = f"activation {a.kind}"
    if a.count is not None:
        text += f" {a.count}"
    if a.threshold is not None:
        if a.comparison is not None:
            text += f" {a.comparison} {format_number(a.threshold)}"
        else:
            text += f" threshold {format_number(a.threshold)}"
    return text


def format_rule(rule: ir.Rule) -> str:
    text = "disabled " if not rule.enabled else ""
    if rule.name is not None:
        text += f"rule {format_name(rule.name)}: "
    text += f"if {format_expression(rule.antecedent)} then "
    text += " and ".join(format_proposition(c) for c in rule.consequents)
    if rule.weight != 1.0:
        text += f" with {format_number(rule.weight)}"
    return text + _learn(rule.learn_weight)


def _block_lines(b: ir.RuleBlock) -> list[_Line]:
    # Importers give unnamed blocks the name "": print `rules` alone, which parses back to "".
    header = f"rules {format_name(b.name)}" if b.name else "rules"
    if b.role is not None:
        header += f" role {b.role}"
        if b.fusion is not None:
            header += f" {b.fusion}"
    lines: list[_Line] = [(header, b.span)]
    if b.fusion is not None and b.role is None:
        lines.append((f"{INDENT}fusion {b.fusion}", None))
    if b.description:
        lines.append((f"{INDENT}description {format_string(b.description)}", None))
    if not b.enabled:
        lines.append((f"{INDENT}enabled off", None))
    lines.append((f"{INDENT}conjunction {b.conjunction or 'none'}", None))
    lines.append((f"{INDENT}disjunction {b.disjunction or 'none'}", None))
    lines.append((f"{INDENT}implication {b.implication or 'none'}", None))
    lines.append((f"{INDENT}{_activation(b.activation)}", None))
    lines.extend((f"{INDENT}{format_rule(r)}", r.span) for r in b.rules)
    lines.append(("end", None))
    return lines


def format_constraint(c: ir.SafetyConstraint) -> str:
    text = f"{format_name(c.name)}: " if c.name is not None else ""
    if c.condition is not None:
        text += f"if {format_expression(c.condition)} then "
    if c.op == "in":
        return text + f"{format_name(c.output)} in {_interval(*c.bounds)}"
    return text + f"{format_name(c.output)} {c.op} {format_number(c.bounds[0])}"


def _lines(system: ir.FuzzySystem) -> list[_Line]:
    header = f"system {format_name(system.name)}"
    if system.description:
        header += f" {format_string(system.description)}"
    lines: list[_Line] = [(header, system.span)]
    if system.environment is not None:
        lines.append((f"environment {format_string(system.environment)}", None))
    if system.learn is not None:
        lines.append((_learn(system.learn).strip(), None))
    inputs = tuple(v.name for v in system.inputs)
    sections: list[list[_Line]] = [_input_lines(v) for v in system.inputs]
    sections += [_output_lines(v, inputs) for v in system.outputs]
    sections += [_block_lines(b) for b in system.rule_blocks]
    if system.safety:
        safety: list[_Line] = [("safety", None)]
        safety += [(f"{INDENT}{format_constraint(c)}", c.span) for c in system.safety]
        sections.append([*safety, ("end", None)])
    for section in sections:
        lines.append(("", None))
        lines.extend(section)
    return lines


def _owners(system: ir.FuzzySystem, lines: list[_Line]) -> list[ir.Span | None]:
    """For each printed line, the span of the block it belongs to (None at the top level)."""
    owners: list[ir.Span | None] = []
    owner: ir.Span | None = None
    for text, span in lines:
        if not text.startswith(INDENT) and text not in ("", "end"):
            owner = span if text.split(" ", 1)[0] in ("input", "output", "rules") else None
        owners.append(owner)
        if text == "end":
            owner = None
    return owners


def to_text(system: ir.FuzzySystem, comments: Iterable[Comment] = ()) -> str:
    """Canonical .fz source for `system`, with `comments` (from `parse_with_comments`) kept."""
    lines = _lines(system)
    comments = list(comments)
    if not comments:
        return "\n".join(text for text, _ in lines) + "\n"
    return _with_comments(lines, _owners(system, lines), comments)


def _place(comment: Comment, lines: list[_Line], owners: list[ir.Span | None]) -> tuple[int, bool]:
    """(index of the printed line a comment goes with, whether that is its own code line).

    Index len(lines) is the end of the file. A comment whose code is not printed (a setting at
    its default value) goes above the next construct instead.
    """
    target = comment.next_line
    if target is None:
        return len(lines), False
    for index, (_, span) in enumerate(lines):
        if span is not None and span.line == target:
            return index, True
    word = (comment.next_word or "").lower()
    for index, (text, span) in enumerate(lines):
        owner = owners[index]
        inside = owner is None or (owner.line <= target <= (owner.end_line or owner.line))
        if span is None and inside and text.strip().split(" ", 1)[0].lower() == word:
            return index, True
    for index, (_, span) in enumerate(lines):
        if span is not None and span.line > target:
            return index, False
    return len(lines), False


def _with_comments(
    lines: list[_Line], owners: list[ir.Span | None], comments: list[Comment]
) -> str:
    leading: dict[int, list[str]] = {}
    trailing: dict[int, list[str]] = {}
    for comment in sorted(comments, key=lambda c: c.line):
        index, exact = _place(comment, lines, owners)
        on_line = comment.trailing and exact
        (trailing if on_line else leading).setdefault(index, []).append(comment.text)
    out: list[str] = []
    for index, (text, _) in enumerate(lines):
        indent = text[: len(text) - len(text.lstrip())]
        out.extend(indent + c for c in leading.get(index, ()))
        if index in trailing:
            text += "  " + " ".join(trailing[index])
        out.append(text)
    out.extend(leading.get(len(lines), ()))
    return "\n".join(out) + "\n"

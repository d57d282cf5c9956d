"""What the FIS and FCL modules share: names, numbers, rule shapes and the metadata they drop.

FIS and FCL files hold fuzzy logic only. fuzzc's agent bindings and documentation (descriptions,
units, features, actions, learn settings, the environment) have no place in them; `dropped_metadata`
lists what an export leaves out so the CLI can say so, and `docs/interchange.md` lists it too.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from fuzzc import ir
from fuzzc.errors import FuzzcError
from fuzzc.language.numbers import parse_number as strict_number

# Linear, Constant and Function terms make an output Takagi-Sugeno: it cannot be integrated.
TAKAGI_SUGENO_KINDS = frozenset({"constant", "linear", "function"})
# Terms fuzzylite treats as monotonic (Tsukamoto outputs), see fuzzylite.term.*.is_monotonic.
MONOTONIC_KINDS = frozenset({"ramp", "sigmoid", "s_shape", "z_shape", "concave", "binary"})


def valid_name(name: str, fallback: str = "unnamed") -> str:
    """An identifier made of letters, digits and underscores, as fuzzylite's `Op::validName` does.

    A leading digit gets an underscore in front so that the name still parses as a .fz identifier.
    """
    cleaned = re.sub(r"[^A-Za-z0-9_]", "", name)
    if not cleaned:
        return fallback
    return f"_{cleaned}" if cleaned[0].isdigit() else cleaned


def name_from_file(file: str) -> str:
    return valid_name(Path(file).stem, "system")


def unique_names(names: list[str]) -> list[str]:
    """Repeated names made unique: the last keeps the name, earlier ones get `_1`, `_2`, ...

    MATLAB rules refer to terms by index, so a file may repeat a name (MATLAB's own examples name
    every Sugeno output term 'out1mf'); fuzzc may not. A rule that names a repeated term means the
    last one in fuzzylite (and in fuzzc's compiler), hence the last keeps the name.
    """
    taken = set(names)
    last = {name: i for i, name in enumerate(names)}
    result = []
    count: dict[str, int] = {}
    for i, name in enumerate(names):
        if last[name] == i:
            result.append(name)
            continue
        candidate = name
        while candidate in taken:
            count[name] = count.get(name, 0) + 1
            candidate = f"{name}_{count[name]}"
        taken.add(candidate)
        result.append(candidate)
    return result


def fmt_number(value: float) -> str:
    """The shortest text that reads back as exactly the same float (integers without '.0')."""
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def parse_number(text: str) -> float:
    """A float as MATLAB, Octave and fuzzylite write them (`nan`, `NaN`, `Inf`, `-inf`, `1e-3`);
    ValueError for what only Python reads as one (`1_0`, see fuzzc.language.numbers)."""
    return ir.canonical_float(strict_number(text))


def inferred_ts_type(output: ir.OutputVariable) -> str:
    """What fuzzylite's `WeightedDefuzzifier.infer_type` makes of an output's terms."""
    kinds = {t.kind for t in output.terms}
    if kinds and kinds <= TAKAGI_SUGENO_KINDS:
        return "takagi_sugeno"
    if kinds and kinds <= MONOTONIC_KINDS:
        return "tsukamoto"
    return "automatic"


def is_takagi_sugeno(output: ir.OutputVariable) -> bool:
    return bool(output.terms) and all(t.kind in TAKAGI_SUGENO_KINDS for t in output.terms)


def flat_connective(expression: ir.Expression) -> tuple[str | None, list[ir.Expression]]:
    """An antecedent as one connective ("and", "or" or None) over its operands, if it is one.

    `a and (b and c)` flattens to and[a, b, c] (t-norms and s-norms are associative); a mix of
    `and` and `or` returns ("mixed", []).
    """
    if not isinstance(expression, ir.And | ir.Or):
        return None, [expression]
    kind = "and" if isinstance(expression, ir.And) else "or"
    operands: list[ir.Expression] = []
    stack: list[ir.Expression] = [expression]
    while stack:
        node = stack.pop()
        if isinstance(node, ir.And | ir.Or):
            if ("and" if isinstance(node, ir.And) else "or") != kind:
                return "mixed", []
            stack.append(node.right)
            stack.append(node.left)
        else:
            operands.append(node)
    return kind, operands


def chain(kind: str, operands: list[ir.Expression]) -> ir.Expression:
    """Left-nested `a and b and c`, the shape the .fz and FLL parsers give."""
    result = operands[0]
    for operand in operands[1:]:
        result = ir.And(result, operand) if kind == "and" else ir.Or(result, operand)
    return result


def where(span: ir.Span | None) -> str:
    return f" (at {span})" if span is not None else ""


def refuse(fmt: str, construct: str, span: ir.Span | None, hint: str | None = None) -> FuzzcError:
    """The error an exporter raises for a construct the target format cannot express."""
    return FuzzcError(f"{fmt} cannot express {construct}", span, hint)


def dropped_metadata(system: ir.FuzzySystem, fmt: str = "fis") -> list[str]:
    """fuzzc-only annotations an export leaves out (they do not change any output value).

    FLL keeps descriptions; FIS and FCL have no place for them either."""
    dropped: list[str] = []

    def note(what: str, span: ir.Span | None) -> None:
        if fmt == "fll" and what.startswith(("description", "the system's description")):
            return
        dropped.append(f"{what}{where(span)}")

    if system.description:
        note("the system's description", system.span)
    if system.environment:
        note(f"environment {system.environment!r}", system.span)
    if system.learn is not None:
        note("the system's learn setting", system.span)
    for variable in (*system.inputs, *system.outputs):
        if variable.description:
            note(f"description of {variable.name!r}", variable.span)
        if variable.unit:
            note(f"unit of {variable.name!r}", variable.span)
        if variable.learn is not None:
            note(f"learn setting of {variable.name!r}", variable.span)
        if any(t.learn is not None for t in variable.terms):
            note(f"learn settings of terms of {variable.name!r}", variable.span)
        if isinstance(variable, ir.InputVariable) and variable.feature:
            note(f"feature binding of {variable.name!r}", variable.span)
        if isinstance(variable, ir.InputVariable) and variable.observation is not None:
            note(f"observation binding of {variable.name!r}", variable.span)
        if isinstance(variable, ir.OutputVariable) and variable.action is not None:
            note(f"action binding of {variable.name!r}", variable.span)
        if isinstance(variable, ir.OutputVariable) and variable.monotone:
            note(f"monotonicity declarations of {variable.name!r}", variable.span)
    for block in system.rule_blocks:
        if block.description:
            note(f"description of rule block {block.name!r}", block.span)
        if block.role is not None:
            note(f"role of rule block {block.name!r}", block.span)
        for rule in block.rules:
            if rule.learn_weight is not None:
                note("a rule's learn setting", rule.span)
    return dropped

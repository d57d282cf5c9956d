"""IR to plain data and back (dicts, lists, strings, numbers).

Used by compiled artifacts and checkpoints: plain data loads under `torch.load(weights_only=True)`,
so no pickled code is ever needed to restore a system.
"""

from __future__ import annotations

import dataclasses
import json
import math
import secrets
from collections.abc import Callable
from typing import Any

from fuzzc import ir
from fuzzc.errors import FuzzcError

_CLASSES = {
    cls.__name__: cls
    for cls in (
        ir.Span,
        ir.Learn,
        ir.Term,
        ir.InputVariable,
        ir.Defuzzifier,
        ir.OutputVariable,
        ir.Monotonicity,
        ir.Proposition,
        ir.And,
        ir.Or,
        ir.Not,
        ir.Rule,
        ir.Activation,
        ir.RuleBlock,
        ir.SafetyConstraint,
        ir.FuzzySystem,
    )
}


def to_data(obj: Any) -> Any:
    """An IR object as nested dicts with a `"type"` key; floats stay floats (NaN and inf too).

    A span, which every record holds, is the short list [file, line, column, end_line,
    end_column]; `from_data` reads that and the record form older files hold."""
    if type(obj) is ir.Span:
        return [obj.file, obj.line, obj.column, obj.end_line, obj.end_column]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        data: dict[str, Any] = {"type": type(obj).__name__}
        for f in dataclasses.fields(obj):
            data[f.name] = to_data(getattr(obj, f.name))
        return data
    if isinstance(obj, tuple | list):
        return [to_data(o) for o in obj]
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    raise TypeError(f"cannot serialise {type(obj).__name__}")


def from_data(data: Any) -> Any:
    """The inverse of `to_data`."""
    if isinstance(data, dict):
        name = data.get("type")
        cls = _CLASSES.get(name)  # type: ignore[arg-type]
        if cls is None:
            raise FuzzcError(f"not a fuzzc system: unknown record type {name!r}")
        kwargs = {k: from_data(v) for k, v in data.items() if k != "type"}
        span = kwargs.get("span")
        if isinstance(span, list):  # the compact form artifacts write: [file, line, column, ...]
            kwargs["span"] = _span(span)
        for f in dataclasses.fields(cls):
            if f.name in kwargs and isinstance(kwargs[f.name], list):
                kwargs[f.name] = tuple(kwargs[f.name])
        try:
            return cls(**kwargs)
        except TypeError as err:
            raise FuzzcError(f"not a fuzzc system: {err}") from None
    if isinstance(data, list):
        return [from_data(d) for d in data]
    if isinstance(data, float) and math.isnan(data):
        return ir.NAN
    return data


def _span(values: list[Any]) -> ir.Span:
    if not 3 <= len(values) <= 5 or not isinstance(values[0], str):
        raise FuzzcError(f"not a fuzzc system: a malformed span {values!r}"[:120])
    return ir.Span(*values)


def system_to_data(system: ir.FuzzySystem) -> dict[str, Any]:
    return to_data(system)


def system_from_data(data: Any) -> ir.FuzzySystem:
    system = from_data(data)
    if not isinstance(system, ir.FuzzySystem):
        raise FuzzcError("not a fuzzc system: the record is not a FuzzySystem")
    return system


# ----------------------------------------------------------------------------- as JSON text

_FIELDS: dict[type, tuple[str, ...]] = {}
_SEPARATORS = (",", ":")


def _record(obj: Any) -> dict[str, Any] | list[Any]:
    """`to_data(obj)` one level deep, for json.dumps's `default` (which recurses itself)."""
    if type(obj) is ir.Span:  # a span in every record: a short list, not a dict of names
        return [obj.file, obj.line, obj.column, obj.end_line, obj.end_column]
    names = _FIELDS.get(type(obj))
    if names is None:
        if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
            raise TypeError(f"cannot serialise {type(obj).__name__}")
        names = _FIELDS[type(obj)] = tuple(f.name for f in dataclasses.fields(obj))
    record = {"type": type(obj).__name__}
    for name in names:
        record[name] = getattr(obj, name)
    return record


def _generic(obj: Any) -> str:
    return json.dumps(obj, default=_record, separators=_SEPARATORS)


def _rule_writer() -> Callable[[ir.Rule], str]:
    """A function writing one rule as JSON text directly: 10,000 rules are 200,000 records, and
    handing each to json.dumps's `default` (a dict built per record, then encoded) was most of
    the save. Closures over locals, as every attribute or method look-up here runs 100,000 times.

    It writes exactly the text `_generic` writes (tests/fuzzc/compiler/test_serialize_json.py
    compares them byte for byte); a rule holding anything but the plain types below (a weight
    that is not a finite float, learn bounds, a span without its ends) goes to `_generic` whole.
    """
    strings: dict[str, str] = {}  # a big rule set repeats a few names many times
    heads: dict[tuple[Any, Any, Any], str] = {}  # and a few propositions: all but their spans
    span_type, proposition, rule_type = ir.Span, ir.Proposition, ir.Rule
    pair = {ir.And: '{"type":"And","left":', ir.Or: '{"type":"Or","left":'}

    def string(text: str) -> str:
        encoded = strings.get(text)
        if encoded is None:
            if not isinstance(text, str):  # 1 == True, but they are written differently
                raise _Unusual
            encoded = strings[text] = json.dumps(text)
        return encoded

    def span(value: ir.Span) -> str:
        fields = value.__dict__
        line, column = fields["line"], fields["column"]
        end_line, end_column = fields["end_line"], fields["end_column"]
        if type(value) is not span_type or not (
            type(line) is type(column) is type(end_line) is type(end_column) is int
        ):
            raise _Unusual
        file = strings.get(fields["file"]) or string(fields["file"])
        return f"[{file},{line},{column},{end_line},{end_column}]"

    def expression(node: ir.Expression) -> str:
        kind = type(node)
        fields = node.__dict__
        if kind is proposition:
            key = (fields["variable"], fields["term"], fields["hedges"])
            head = heads.get(key)
            if head is None:
                head = heads[key] = _proposition_head(*key, string)
            return f"{head}{span(fields['span'])}}}"
        head = pair.get(kind)
        if head is not None:
            return (
                f'{head}{expression(fields["left"])},"right":{expression(fields["right"])},'
                f'"span":{span(fields["span"])}}}'
            )
        if kind is ir.Not:
            return (
                f'{{"type":"Not","operand":{expression(fields["operand"])},'
                f'"span":{span(fields["span"])}}}'
            )
        raise _Unusual

    def rule(value: ir.Rule) -> str:
        try:
            fields = value.__dict__
            weight, name, enabled = fields["weight"], fields["name"], fields["enabled"]
            consequents = fields["consequents"]
            if (
                type(value) is not rule_type
                or type(weight) is not float
                or not math.isfinite(weight)
                or type(enabled) is not bool
                or fields["learn_weight"] is not None
                or type(consequents) is not tuple
                or (name is not None and type(name) is not str)
            ):
                raise _Unusual
            return (
                f'{{"type":"Rule","antecedent":{expression(fields["antecedent"])},'
                f'"consequents":[{",".join(map(expression, consequents))}],"weight":{weight!r},'
                f'"name":{"null" if name is None else string(name)},'
                f'"enabled":{"true" if enabled else "false"},"learn_weight":null,'
                f'"span":{span(fields["span"])}}}'
            )
        except (_Unusual, AttributeError, KeyError, TypeError, RecursionError):
            return _generic(value)

    return rule


def _proposition_head(
    variable: str, term: str | None, hedges: tuple[str, ...], string: Callable[[str], str]
) -> str:
    """A proposition's JSON up to its span's value."""
    if type(hedges) is not tuple:
        raise _Unusual
    return (
        f'{{"type":"Proposition","variable":{string(variable)},'
        f'"term":{"null" if term is None else string(term)},'
        f'"hedges":[{",".join(map(string, hedges))}],"span":'
    )


class _Unusual(Exception):
    """A rule the direct writer leaves to json.dumps."""


# The fields the direct writer spells out, in order; were a record to gain one, every rule goes
# to json.dumps until the writer learns it.
_WRITTEN = {
    ir.Span: ("file", "line", "column", "end_line", "end_column"),
    ir.Proposition: ("variable", "term", "hedges", "span"),
    ir.And: ("left", "right", "span"),
    ir.Or: ("left", "right", "span"),
    ir.Not: ("operand", "span"),
    ir.Rule: ("antecedent", "consequents", "weight", "name", "enabled", "learn_weight", "span"),
}
_DIRECT = all(
    tuple(f.name for f in dataclasses.fields(cls)) == names for cls, names in _WRITTEN.items()
)


def system_json(system: ir.FuzzySystem) -> str:
    """`json.dumps(to_data(system))` (compact separators) as one string, written fast.

    Artifacts hold the IR as this one string rather than nested dicts: torch's weights-only
    unpickler is pure Python and took 6.6 s to read 10,000 rules as dicts. NaN and infinities are
    legal in the IR; JSON's NaN/Infinity extension keeps them. A span is the list [file, line,
    column, end_line, end_column]; `from_data` reads both that and the record form, and
    artifacts holding dicts still load. Everything but the rules goes through json.dumps's C
    encoder; each block's rules are written by `_rule_writer` (0.27 -> 0.08 s at 10,000 rules) and
    put in place of a marker no system can contain (it holds a fresh random token)."""
    blocks = system.rule_blocks if type(system) is ir.FuzzySystem and _DIRECT else ()
    if not any(type(block) is ir.RuleBlock and block.rules for block in blocks):
        return _generic(system)
    marker = f"fuzzc-rules-{secrets.token_hex(16)}-"
    texts: dict[str, str] = {}
    write_rule = _rule_writer()

    def record(obj: Any) -> dict[str, Any] | list[Any]:
        data = _record(obj)
        if type(obj) is ir.RuleBlock and obj.rules:
            key = f"{marker}{len(texts)}"
            texts[json.dumps(key)] = "[" + ",".join(map(write_rule, obj.rules)) + "]"
            data["rules"] = key  # type: ignore[call-overload]
        return data

    text = json.dumps(system, default=record, separators=_SEPARATORS)
    for key, rules in texts.items():
        text = text.replace(key, rules, 1)
    return text

"""IR to plain data and back (dicts, lists, strings, numbers).

Used by compiled artifacts and checkpoints: plain data loads under `torch.load(weights_only=True)`,
so no pickled code is ever needed to restore a system.
"""

from __future__ import annotations

import dataclasses
import math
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

"""Evaluation of `Function` formulas (parsed by `fuzzc.language.formula`) with torch operations.

Each element of the formula language computes what fuzzylite's (numpy's) computes, so gradients
flow through formulas and results match fuzzylite's to the last bit where torch and numpy agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import torch
from torch import Tensor

from fuzzc.errors import FuzzcError
from fuzzc.language.formula import (
    ARGUMENT,
    ELEMENTS,
    Constant,
    Node,
    Variable,
    parse_formula,
    variables,
)

__all__ = [
    "ARGUMENT",
    "METHODS",
    "Node",
    "evaluate",
    "evaluate_float",
    "parse_formula",
    "variables",
]


def _truth(value: Tensor, like: Tensor) -> Tensor:
    # fuzzylite's comparisons and logical operators give numpy booleans; keep them boolean so
    # arithmetic on two of them follows numpy (see `_BOOLEAN`).
    return value


def _isclose_exact(a: Tensor, b: Tensor) -> Tensor:
    # np.isclose(a, b, rtol=0, atol=0, equal_nan=True): equal, or both NaN.
    return (a == b) | (torch.isnan(a) & torch.isnan(b))


def _and(a: Tensor, b: Tensor) -> Tensor:
    return _truth(torch.logical_and(a, b), a)


def _or(a: Tensor, b: Tensor) -> Tensor:
    return _truth(torch.logical_or(a, b), a)


METHODS: dict[str, Callable[..., Tensor]] = {
    "!": lambda a: _truth(torch.logical_not(a), a),
    "~": torch.neg,
    "^": torch.pow,
    "**": torch.pow,
    ".-": torch.neg,
    ".+": lambda a: a,
    "*": torch.mul,
    "/": torch.div,
    "%": torch.remainder,
    "+": torch.add,
    "-": torch.sub,
    "and": _and,
    "or": _or,
    "gt": lambda a, b: _truth(a > b, a),
    "ge": lambda a, b: _truth((a >= b) | _isclose_exact(a, b), a),
    "eq": lambda a, b: _truth(_isclose_exact(a, b), a),
    "neq": lambda a, b: _truth(~_isclose_exact(a, b), a),
    "le": lambda a, b: _truth((a <= b) | _isclose_exact(a, b), a),
    "lt": lambda a, b: _truth(a < b, a),
    # fuzzylite uses Python's builtin min/max: `a` unless `b` is strictly smaller/larger.
    "min": lambda a, b: torch.where(b < a, b, a),
    "max": lambda a, b: torch.where(b > a, b, a),
    "acos": torch.acos,
    "asin": torch.asin,
    "atan": torch.atan,
    "ceil": torch.ceil,
    "cos": torch.cos,
    "cosh": torch.cosh,
    "exp": torch.exp,
    "abs": torch.abs,
    "fabs": torch.abs,
    "floor": torch.floor,
    "log": torch.log,
    "log10": torch.log10,
    "round": torch.round,  # half to even, like np.round
    "sin": torch.sin,
    "sinh": torch.sinh,
    "sqrt": torch.sqrt,
    "tan": torch.tan,
    "tanh": torch.tanh,
    "log1p": torch.log1p,
    "acosh": torch.acosh,
    "asinh": torch.asinh,
    "atanh": torch.atanh,
    "pow": torch.pow,
    "atan2": torch.atan2,
    "fmod": torch.fmod,
    "pi": lambda: torch.tensor(math.pi, dtype=torch.float64),
}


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
    method = METHODS[node.name]
    if element.arity == 0:
        return method().to(dtype=like.dtype, device=like.device)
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
    return method(*args)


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

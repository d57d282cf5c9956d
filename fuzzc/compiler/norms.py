"""T-norms, s-norms and hedges in torch, exactly as pyfuzzylite 8.0.6 defines them.

Keyed by the IR's canonical names (`ir.TNORMS`, `ir.SNORMS`, `ir.HEDGES`). NaN propagates the way
numpy's does in fuzzylite (`torch.minimum`/`maximum` propagate NaN like `np.minimum`/`maximum`;
comparisons with NaN are false in both).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

Norm = Callable[[Tensor, Tensor], Tensor]


def _where(cond: Tensor, a: Tensor | float, b: Tensor | float, like: Tensor) -> Tensor:
    a = a if isinstance(a, Tensor) else torch.tensor(a, dtype=like.dtype, device=like.device)
    b = b if isinstance(b, Tensor) else torch.tensor(b, dtype=like.dtype, device=like.device)
    return torch.where(cond, a, b)


def _zero(a: Tensor) -> Tensor:
    return torch.zeros((), dtype=a.dtype, device=a.device)


# a * b is computed once: the same value either way, one pass over the operands fewer (these run
# on (rows, resolution) blocks in integrals).
def _einstein_product(a: Tensor, b: Tensor) -> Tensor:
    ab = a * b
    return ab / (2.0 - (a + b - ab))


def _hamacher_product(a: Tensor, b: Tensor) -> Tensor:
    ab = a * b
    return _where(a + b != 0.0, ab / (a + b - ab), 0.0, a)


TNORMS: dict[str, Norm] = {
    "minimum": torch.minimum,
    "algebraic_product": lambda a, b: a * b,
    "bounded_difference": lambda a, b: torch.maximum(_zero(a), a + b - 1),
    "drastic_product": lambda a, b: _where(torch.maximum(a, b) == 1.0, torch.minimum(a, b), 0.0, a),
    "einstein_product": _einstein_product,
    "hamacher_product": _hamacher_product,
    "nilpotent_minimum": lambda a, b: _where(a + b > 1.0, torch.minimum(a, b), 0.0, a),
}

SNORMS: dict[str, Norm] = {
    "maximum": torch.maximum,
    "algebraic_sum": lambda a, b: a + b - (a * b),
    "bounded_sum": lambda a, b: torch.minimum(
        torch.ones((), dtype=a.dtype, device=a.device), a + b
    ),
    "drastic_sum": lambda a, b: _where(torch.minimum(a, b) == 0.0, torch.maximum(a, b), 1.0, a),
    "einstein_sum": lambda a, b: (a + b) / (1.0 + a * b),
    "hamacher_sum": lambda a, b: _where(
        a * b != 1.0, (a + b - 2.0 * a * b) / (1.0 - a * b), 1.0, a
    ),
    "nilpotent_maximum": lambda a, b: _where(a + b < 1.0, torch.maximum(a, b), 1.0, a),
    "normalized_sum": lambda a, b: (
        (a + b) / torch.maximum(torch.ones((), dtype=a.dtype, device=a.device), a + b)
    ),
    "unbounded_sum": lambda a, b: a + b,
}


def _extremely(x: Tensor) -> Tensor:
    return torch.where(x <= 0.5, 2 * x**2, 1 - 2 * (1 - x) ** 2)


def _seldom(x: Tensor) -> Tensor:
    return torch.where(x <= 0.5, torch.sqrt(0.5 * x), 1 - torch.sqrt(0.5 * (1 - x)))


HEDGES: dict[str, Callable[[Tensor], Tensor]] = {
    "any": lambda x: torch.ones_like(x),
    "not": lambda x: 1 - x,
    "extremely": _extremely,
    "seldom": _seldom,
    "somewhat": torch.sqrt,
    "very": lambda x: x**2,
}


def apply_hedges(hedges: tuple[str, ...], degree: Tensor) -> Tensor:
    """Hedges as written, outermost first: the innermost (last) applies first, like fuzzylite."""
    for hedge in reversed(hedges):
        degree = HEDGES[hedge](degree)
    return degree

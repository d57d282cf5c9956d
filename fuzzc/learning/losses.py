"""The regularisers of the composite objective L = task + beta * L_reg + eta * L_interp.

L_reg (membership complexity) keeps the learned sets readable: a set may not collapse to a point
or spread over the whole universe, must keep its place among its neighbours ("close" stays left
of "moderate"), and must stay inside its universe. L_interp is L1 sparsity on rule weights, so
rules that do not help fade out and can be pruned on export.

Every term is a hinge that is exactly zero while the sets are well-behaved, so with sensible sets
the regulariser does not pull the fit away from the data; each is normalised by the universe's
length, so beta means the same for a universe [0, 1] as for [0, 1000].
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

# Default limits on a set's half-membership width, as fractions of its universe.
MIN_WIDTH = 0.02
MAX_WIDTH = 0.75
# Neighbouring sets are pushed apart once their centres come closer than this universe fraction.
ORDER_MARGIN = 0.01


@dataclass(frozen=True)
class SetPlace:
    """A learnable set's location and width (tensors carrying gradients) on its universe."""

    variable: str
    term: str
    minimum: float
    maximum: float
    centre: Tensor
    width: Tensor | None = None
    # Fixed sets still take part in the order hinge (a learned set must not overtake them), but
    # their own width and position are the author's business, not the regulariser's.
    learnable: bool = True

    @property
    def span(self) -> float:
        return max(self.maximum - self.minimum, 1e-12)


@dataclass(frozen=True)
class SetTable:
    """Many sets at once: one entry per set, so each hinge is a handful of vector operations.

    `width` is NaN for sets without one (shoulders). `learning.fit` builds it straight from the
    module's parameters each step; `from_places` builds it from `SetPlace` records.
    """

    names: tuple[tuple[str, str], ...]  # (variable, term)
    centre: Tensor
    width: Tensor
    minimum: Tensor
    maximum: Tensor
    learnable: Tensor  # bool

    @property
    def span(self) -> Tensor:
        return (self.maximum - self.minimum).clamp_min(1e-12)

    @classmethod
    def from_places(cls, places: Sequence[SetPlace]) -> SetTable:
        nan = torch.tensor(float("nan"))
        return cls(
            names=tuple((p.variable, p.term) for p in places),
            centre=_stack([p.centre for p in places]),
            width=_stack([nan if p.width is None else p.width for p in places]),
            minimum=torch.tensor([p.minimum for p in places]),
            maximum=torch.tensor([p.maximum for p in places]),
            learnable=torch.tensor([p.learnable for p in places], dtype=torch.bool),
        )


Sets = SetTable | Sequence[SetPlace]


def _table(sets: Sets) -> SetTable:
    return sets if isinstance(sets, SetTable) else SetTable.from_places(list(sets))


def width_penalty(sets: Sets, min_width: float = MIN_WIDTH, max_width: float = MAX_WIDTH) -> Tensor:
    """Mean squared hinge on widths below `min_width` or above `max_width` (universe fractions)."""
    table = _table(sets)
    if not table.names:
        return torch.zeros(())
    sized = table.learnable & ~torch.isnan(table.width)
    if not bool(sized.any()):
        return torch.zeros(())
    fraction = table.width[sized] / table.span[sized]
    collapse = torch.relu(1.0 - fraction / min_width)  # 1 at width 0, 0 from min_width on
    spread = torch.relu(fraction / max_width - 1.0)  # 0 up to max_width, then grows
    return (collapse**2 + spread**2).mean()


def universe_penalty(sets: Sets) -> Tensor:
    """Mean squared distance (universe fractions) of each centre outside its universe."""
    table = _table(sets)
    if not table.names or not bool(table.learnable.any()):
        return torch.zeros(())
    centre, learned = table.centre[table.learnable], table.learnable
    outside = torch.relu(table.minimum[learned] - centre) + torch.relu(
        centre - table.maximum[learned]
    )
    return ((outside / table.span[learned]) ** 2).mean()


def order_penalty(sets: Sets, order: dict[str, Sequence[str]]) -> Tensor:
    """Hinge on neighbours closer than ORDER_MARGIN: `order[variable]` lists terms left to right.

    The order is the one the rule author wrote (measured on the initial sets), so a set that
    starts to overtake its neighbour is pushed back before its name stops describing its place.
    Unlike the other hinges this one is linear and summed over pairs, not a mean of squares: a
    squared hinge barely pushes at the moment of crossing, and one crossing among many pairs
    must not be diluted, because a swapped pair makes two names lie.
    """
    table = _table(sets)
    index = {name: i for i, name in enumerate(table.names)}
    left, right = [], []
    for variable, names in order.items():
        for left_name, right_name in zip(names, names[1:], strict=False):
            i, j = index.get((variable, left_name)), index.get((variable, right_name))
            if i is not None and j is not None:
                left.append(i)
                right.append(j)
    if not left:
        return torch.zeros(())
    i, j = torch.tensor(left), torch.tensor(right)
    moving = table.learnable[i] | table.learnable[j]  # two fixed sets are the author's business
    if not bool(moving.any()):
        return torch.zeros(())
    closeness = (table.centre[i] - table.centre[j]) / table.span[i] + ORDER_MARGIN
    return torch.relu(closeness[moving]).sum()


def membership_complexity(
    places: Sets,
    order: dict[str, Sequence[str]],
    min_width: float = MIN_WIDTH,
    max_width: float = MAX_WIDTH,
) -> Tensor:
    """L_reg: width, order and universe hinges together (each already a mean over sets)."""
    places = _table(places)
    return (
        width_penalty(places, min_width, max_width)
        + order_penalty(places, order)
        + universe_penalty(places)
    )


def rule_sparsity(weights: Iterable[Tensor]) -> Tensor:
    """L_interp: mean absolute learnable rule weight over the largest one (0 when none learn).

    Relative, not absolute: under a weighted average only the ratios of the weights matter, and a
    plain mean would shrink every weight alike (to 0.02 on Mackey-Glass) without changing the
    output, until `--simplify` pruned them all. Over the largest, the penalty falls only as rules
    fade against the strongest one.
    """
    flat = [w.reshape(-1).abs() for w in weights]
    if not flat:
        return torch.zeros(())
    values = torch.cat(flat)
    return values.mean() / values.max().clamp_min(1e-12)


def _stack(values: Sequence[Tensor | float]) -> Tensor:
    return torch.stack([torch.as_tensor(v).reshape(()) for v in values])

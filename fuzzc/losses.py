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


def width_penalty(
    places: Iterable[SetPlace], min_width: float = MIN_WIDTH, max_width: float = MAX_WIDTH
) -> Tensor:
    """Mean squared hinge on widths below `min_width` or above `max_width` (universe fractions)."""
    terms = []
    for place in places:
        if place.width is None or not place.learnable:
            continue
        fraction = place.width / place.span
        collapse = torch.relu(1.0 - fraction / min_width)  # 1 at width 0, 0 from min_width on
        spread = torch.relu(fraction / max_width - 1.0)  # 0 up to max_width, then grows
        terms.append(collapse**2 + spread**2)
    return _mean(terms)


def universe_penalty(places: Iterable[SetPlace]) -> Tensor:
    """Mean squared distance (universe fractions) of each centre outside its universe."""
    terms = [
        (torch.relu(p.minimum - p.centre) + torch.relu(p.centre - p.maximum)) ** 2 / p.span**2
        for p in places
        if p.learnable
    ]
    return _mean(terms)


def order_penalty(places: Sequence[SetPlace], order: dict[str, Sequence[str]]) -> Tensor:
    """Mean squared hinge on neighbours that crossed: `order[variable]` lists terms left to right.

    The order is the one the rule author wrote (measured on the initial sets), so a set that
    starts to overtake its neighbour is pushed back before its name stops describing its place.
    """
    by_name = {(p.variable, p.term): p for p in places}
    terms = []
    for variable, names in order.items():
        for left_name, right_name in zip(names, names[1:], strict=False):
            left, right = by_name.get((variable, left_name)), by_name.get((variable, right_name))
            if left is None or right is None:
                continue
            terms.append(torch.relu(left.centre - right.centre) ** 2 / left.span**2)
    return _mean(terms)


def membership_complexity(
    places: Sequence[SetPlace],
    order: dict[str, Sequence[str]],
    min_width: float = MIN_WIDTH,
    max_width: float = MAX_WIDTH,
) -> Tensor:
    """L_reg: width, order and universe hinges together (each already a mean over sets)."""
    return (
        width_penalty(places, min_width, max_width)
        + order_penalty(places, order)
        + universe_penalty(places)
    )


def rule_sparsity(weights: Iterable[Tensor]) -> Tensor:
    """L_interp: mean absolute rule weight over the learnable weights (0 when none learn)."""
    flat = [w.reshape(-1).abs() for w in weights]
    if not flat:
        return torch.zeros(())
    return torch.cat(flat).mean()


def _mean(terms: list[Tensor]) -> Tensor:
    if not terms:
        return torch.zeros(())
    return torch.stack([t.reshape(()) for t in terms]).mean()

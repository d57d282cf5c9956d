"""How alike two fuzzy sets are: the Jaccard index |A and B| / |A or B| on a grid.

The set-theoretic similarity of Setnes, Babuska, Kaymak and van Nauta Lemke (1998), "Similarity
measures in fuzzy rule base simplification", with min as intersection and max as union, sampled
on the universe. It drives `--simplify` (merge sets above a threshold, drop sets that are nearly
the whole universe) and `fuzzc diff` (how much a learned set still overlaps its old self).
Memberships come from `fuzzc.compiler.membership`, the compiler's own formulas, in float64.
"""

from __future__ import annotations

import torch

from fuzzc.compiler import membership
from fuzzc.ir import Term, Variable

RESOLUTION = 1001


def grid(lo: float, hi: float, resolution: int = RESOLUTION) -> torch.Tensor:
    return torch.linspace(lo, hi, resolution, dtype=torch.float64)


def degrees(term: Term, x: torch.Tensor) -> torch.Tensor:
    """Membership of every point of `x` in a shaped term (float64)."""
    params = [torch.tensor(p, dtype=torch.float64) for p in term.params]
    height = torch.tensor(term.height, dtype=torch.float64)
    return membership.membership(term.kind, x, params, height).nan_to_num(0.0).clamp(0.0, 1.0)


def jaccard(a: Term, a_var: Variable, b: Term, b_var: Variable | None = None) -> float:
    """Similarity in [0, 1] of two shaped sets, over the union of their universes."""
    b_var = b_var or a_var
    x = grid(min(a_var.minimum, b_var.minimum), max(a_var.maximum, b_var.maximum))
    return _jaccard(degrees(a, x), degrees(b, x))


def universe_similarity(term: Term, variable: Variable) -> float:
    """Similarity of a set with its whole universe (the set that is 1 everywhere)."""
    mu = degrees(term, grid(variable.minimum, variable.maximum))
    return _jaccard(mu, torch.ones_like(mu))


def _jaccard(mu_a: torch.Tensor, mu_b: torch.Tensor) -> float:
    union = torch.maximum(mu_a, mu_b).sum()
    if union.item() == 0.0:
        return 1.0  # two empty sets are the same set
    return float(torch.minimum(mu_a, mu_b).sum() / union)

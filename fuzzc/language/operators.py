"""Friendly names of fuzzy operators and defuzzifiers, mapped to the canonical IR names.

The `.fz` language accepts the canonical snake_case names (`ir.TNORMS`, `ir.SNORMS`,
`ir.DEFUZZIFIERS`) and the short names control engineers know from MATLAB, FCL and textbooks.
Some aliases mean a t-norm as a conjunction and an s-norm as a disjunction (`drastic`,
`einstein`, `hamacher`, `nilpotent`), so the look-up depends on which family is wanted.
"""

from __future__ import annotations

from fuzzc import ir

TNORM_ALIASES: dict[str, str] = {
    **{name: name for name in ir.TNORMS},
    "min": "minimum",
    "prod": "algebraic_product",
    "product": "algebraic_product",
    "bounded_product": "bounded_difference",
    "bdif": "bounded_difference",
    "drastic": "drastic_product",
    "dmin": "drastic_product",
    "einstein": "einstein_product",
    "hamacher": "hamacher_product",
    "nilpotent": "nilpotent_minimum",
    "nipmin": "nilpotent_minimum",
}

SNORM_ALIASES: dict[str, str] = {
    **{name: name for name in ir.SNORMS},
    "max": "maximum",
    "probor": "algebraic_sum",
    "asum": "algebraic_sum",
    "bsum": "bounded_sum",
    "drastic": "drastic_sum",
    "dmax": "drastic_sum",
    "einstein": "einstein_sum",
    "hamacher": "hamacher_sum",
    "nilpotent": "nilpotent_maximum",
    "nipmax": "nilpotent_maximum",
    "nsum": "normalized_sum",
    # MATLAB's `sum` aggregation adds without clipping (fuzzylite imports it as UnboundedSum).
    "sum": "unbounded_sum",
}

DEFUZZIFIER_ALIASES: dict[str, str] = {
    **{name: name for name in ir.DEFUZZIFIERS},
    "cog": "centroid",
    "center_of_gravity": "centroid",
    "coa": "bisector",
    "som": "smallest_of_maximum",
    "mom": "mean_of_maximum",
    "lom": "largest_of_maximum",
    "wtaver": "weighted_average",
    "wtsum": "weighted_sum",
}


def resolve_tnorm(name: str) -> str | None:
    return TNORM_ALIASES.get(name.lower())


def resolve_snorm(name: str) -> str | None:
    return SNORM_ALIASES.get(name.lower())

"""The catalogue of term kinds: parameter names and order, and the names other formats use.

Shared by the parser and printer (keyword parameters, aliases), the checker (parameter counts),
the compiler (parameter names in the state dict) and the interchange formats (FLL names).
Parameter order is fuzzylite's for every kind.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TermKind:
    name: str
    params: tuple[str, ...]
    fll: str
    aliases: tuple[str, ...] = ()
    # Variadic kinds take any number of parameters: discrete (x y pairs) and linear (one
    # coefficient per input, then the constant).
    variadic: bool = False
    has_height: bool = True
    description: str = ""


TERM_KINDS: dict[str, TermKind] = {
    k.name: k
    for k in (
        TermKind(
            "triangle", ("a", "b", "c"), "Triangle", ("tri",), description="rises a->b, falls b->c"
        ),
        TermKind(
            "trapezoid", ("a", "b", "c", "d"), "Trapezoid", ("trap",), description="plateau b..c"
        ),
        TermKind("rectangle", ("start", "end"), "Rectangle", description="1 on [start, end]"),
        TermKind("gaussian", ("mean", "sigma"), "Gaussian", ("gauss",)),
        TermKind(
            "gaussian_product",
            ("mean_a", "sigma_a", "mean_b", "sigma_b"),
            "GaussianProduct",
            ("two_sided_gaussian", "gauss2"),
            description="left half of gaussian a, right half of gaussian b",
        ),
        TermKind("bell", ("center", "width", "slope"), "Bell", ("generalized_bell", "gbell")),
        TermKind("sigmoid", ("inflection", "slope"), "Sigmoid", ("sigm",)),
        TermKind(
            "sigmoid_difference",
            ("left", "rising", "falling", "right"),
            "SigmoidDifference",
            ("dsigmoid",),
        ),
        TermKind(
            "sigmoid_product",
            ("left", "rising", "falling", "right"),
            "SigmoidProduct",
            ("psigmoid",),
        ),
        TermKind("s_shape", ("start", "end"), "SShape", ("s",)),
        TermKind("z_shape", ("start", "end"), "ZShape", ("z",)),
        TermKind(
            "pi_shape",
            ("bottom_left", "top_left", "top_right", "bottom_right"),
            "PiShape",
            ("pi",),
        ),
        TermKind("ramp", ("start", "end"), "Ramp"),
        TermKind("cosine", ("center", "width"), "Cosine"),
        TermKind("concave", ("inflection", "end"), "Concave"),
        TermKind("spike", ("center", "width"), "Spike"),
        TermKind("binary", ("start", "direction"), "Binary"),
        TermKind("arc", ("start", "end"), "Arc"),
        TermKind("semi_ellipse", ("start", "end"), "SemiEllipse"),
        TermKind("discrete", (), "Discrete", variadic=True, description="x y pairs"),
        TermKind("constant", ("value",), "Constant", ("singleton",), has_height=False),
        TermKind(
            "linear",
            (),
            "Linear",
            variadic=True,
            has_height=False,
            description="one coefficient per input, then the constant",
        ),
        TermKind("function", (), "Function", has_height=False, description="formula text"),
    )
}

ALIASES: dict[str, str] = {
    alias: kind.name for kind in TERM_KINDS.values() for alias in (kind.name, *kind.aliases)
}
FLL_NAMES: dict[str, str] = {kind.fll: kind.name for kind in TERM_KINDS.values()}


def parameter_names(kind: str, count: int, inputs: tuple[str, ...] = ()) -> tuple[str, ...]:
    """Names of a term's parameters, for messages and state-dict keys.

    discrete: x0, y0, x1, y1, ...; linear: the input names, then "constant".
    """
    spec = TERM_KINDS[kind]
    if kind == "discrete":
        return tuple(f"{axis}{i // 2}" for i, axis in zip(range(count), "xy" * count, strict=False))
    if kind == "linear":
        names = tuple(inputs[: count - 1]) if inputs else tuple(f"c{i}" for i in range(count - 1))
        return (*names, "constant")
    return spec.params

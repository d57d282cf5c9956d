"""MATLAB's membership-function names, and how their parameters map onto fuzzc's kinds.

One table for both places that meet them: the `.fis` reader (`fuzzc.interop.fis`), and the
`.fz` parser, where people who know MATLAB write `trimf(0, 5, 10)`. The parser takes a MATLAB
name as an alias where MATLAB's parameter order is fuzzc's (`trimf`, `trapmf`, `smf`, `zmf`,
`pimf`, `linsmf`); where MATLAB orders them otherwise (`gaussmf [sigma c]` is `gaussian(c,
sigma)`) it refuses the name and writes out the fuzzc term with the numbers in their places,
because reading `gaussmf(1.5, 0)` in either order would surprise half of its readers.
"""

from __future__ import annotations

from fuzzc.terms import TERM_KINDS

# MATLAB name -> (fuzzc kind, index in MATLAB's list of each fuzzc parameter); None as the
# order: the same order, any count (linear coefficients).
MATLAB_MFS: dict[str, tuple[str, tuple[int, ...] | None]] = {
    "trimf": ("triangle", (0, 1, 2)),
    "trapmf": ("trapezoid", (0, 1, 2, 3)),
    "gaussmf": ("gaussian", (1, 0)),  # [sigma c]
    "gauss2mf": ("gaussian_product", (1, 0, 3, 2)),  # [sigma1 c1 sigma2 c2]
    "gbellmf": ("bell", (2, 0, 1)),  # [a=width b=slope c=center]
    "sigmf": ("sigmoid", (1, 0)),  # [a=slope c=inflection]
    "dsigmf": ("sigmoid_difference", (1, 0, 2, 3)),  # [a1 c1 a2 c2]
    "psigmf": ("sigmoid_product", (1, 0, 2, 3)),  # [a1 c1 a2 c2]
    "pimf": ("pi_shape", (0, 1, 2, 3)),
    "smf": ("s_shape", (0, 1)),
    "zmf": ("z_shape", (0, 1)),
    "linsmf": ("ramp", (0, 1)),  # 0 below a, 1 above b: a rising ramp
    "linzmf": ("ramp", (1, 0)),  # 1 below a, 0 above b: ramp(start=b, end=a) falls
    "constant": ("constant", (0,)),
    "linear": ("linear", None),
}

# MATLAB's parameter names, for hints: gaussmf [sigma c].
MATLAB_PARAMETERS: dict[str, str] = {
    "trimf": "[a b c]",
    "trapmf": "[a b c d]",
    "gaussmf": "[sigma c]",
    "gauss2mf": "[sigma1 c1 sigma2 c2]",
    "gbellmf": "[a b c]",
    "sigmf": "[a c]",
    "dsigmf": "[a1 c1 a2 c2]",
    "psigmf": "[a1 c1 a2 c2]",
    "pimf": "[a b c d]",
    "smf": "[a b]",
    "zmf": "[a b]",
    "linsmf": "[a b]",
    "linzmf": "[a b]",
    "constant": "[c]",
    "linear": "[c1 ... cn c0]",
}


def same_order(name: str) -> bool:
    """Whether MATLAB's `name` lists its parameters in fuzzc's order (then it is an alias)."""
    _, order = MATLAB_MFS[name]
    return order is None or order == tuple(range(len(order)))


def as_fuzzc(name: str, values: list[float] | None = None) -> str:
    """The fuzzc term for MATLAB's `name`, with `values` (MATLAB's order) in fuzzc's places."""
    kind, order = MATLAB_MFS[name]
    params = TERM_KINDS[kind].params
    if order is None:
        return f"{kind}(...)"
    if values is not None and len(values) == len(order):
        return f"{kind}({', '.join(_number(values[i]) for i in order)})"
    matlab = MATLAB_PARAMETERS[name].strip("[]").split()
    named = ", ".join(f"{p}={matlab[i]}" for p, i in zip(params, order, strict=True))
    return f"{kind}({named})"


def _number(value: float) -> str:
    from fuzzc.language.printer import format_number

    return format_number(value)

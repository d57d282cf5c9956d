"""Membership functions of the 23 term kinds in torch, exactly as pyfuzzylite 8.0.6 computes them.

Every function takes `x` and its parameters as tensors that broadcast together: 0-d parameters
for one term (exact mode), or vectors of parameters to evaluate many terms of one kind at once
(smooth mode). Formulas, branch order, edge cases (x on a knot, infinite knots, NaN inputs) and
the height factor follow fuzzylite's `term.py` line by line, so results agree with fuzzylite's in
float64 up to the last bit of torch's exp/log/sqrt, which may differ from numpy's by one ulp.
`tsukamoto` holds the inverses fuzzylite uses for monotonic consequents.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import torch
from torch import Tensor

from fuzzc.compiler import expression

NAN = math.nan
INF = math.inf


@dataclass
class Context:
    """What `linear` and `function` terms read besides x: the current values of the variables.

    `inputs` is (N, n_inputs) in system order (lock-range already applied); `values` maps every
    variable name to its current (N,) value, as fuzzylite's engine exposes them to formulas.
    """

    inputs: Tensor | None = None
    values: Mapping[str, Tensor] = field(default_factory=dict)


def _nan_guard(x: Tensor) -> Tensor:
    # fuzzylite multiplies by np.where(np.isnan(x), nan, 1.0) so NaN inputs give NaN memberships.
    return torch.where(torch.isnan(x), NAN, 1.0).to(x.dtype)


def _where(cond: Tensor, a: Tensor | float, b: Tensor | float, like: Tensor) -> Tensor:
    if isinstance(a, Tensor) or isinstance(b, Tensor):  # a Python number takes the tensor's dtype
        return torch.where(cond, a, b)
    return torch.where(
        cond,
        torch.tensor(a, dtype=like.dtype, device=like.device),
        torch.tensor(b, dtype=like.dtype, device=like.device),
    )


def _width(d: Tensor) -> Tensor:
    """d, or 1 where d is 0: a zero width (coinciding knots, a shoulder) only divides in a branch
    the wheres never select there, and dividing by 1 keeps that branch finite, so its gradient
    is 0 rather than 0 * inf = NaN (learnable shoulders). Selected values are unchanged."""
    return torch.where(d == 0, torch.ones_like(d), d)


def triangle(x: Tensor, a: Tensor, b: Tensor, c: Tensor, h: Tensor) -> Tensor:
    inner = _where(
        x < b, (x - a) / _width(b - a), _where(x > b, (c - x) / _width(c - b), NAN, x), x
    )
    top = (x == b) | ((a == -INF) & (x < b)) | ((c == INF) & (x > b))
    y = _where((x < a) | (x > c), 0.0, _where(top, 1.0, inner, x), x)
    return h * _nan_guard(x) * y


def trapezoid(x: Tensor, a: Tensor, b: Tensor, c: Tensor, d: Tensor, h: Tensor) -> Tensor:
    inner = _where(
        x < b, (x - a) / _width(b - a), _where(x > c, (d - x) / _width(d - c), NAN, x), x
    )
    top = ((b <= x) & (x <= c)) | ((a == -INF) & (x < b)) | ((d == INF) & (x > c))
    y = _where((x < a) | (x > d), 0.0, _where(top, 1.0, inner, x), x)
    return h * _nan_guard(x) * y


def rectangle(x: Tensor, start: Tensor, end: Tensor, h: Tensor) -> Tensor:
    s = torch.minimum(start, end)
    e = torch.maximum(start, end)
    return h * _nan_guard(x) * ((s <= x) & (x <= e)).to(x.dtype)


def gaussian(x: Tensor, mean: Tensor, sigma: Tensor, h: Tensor) -> Tensor:
    return h * _nan_guard(x) * torch.exp(-torch.square(x - mean) / (2.0 * sigma**2))


def gaussian_product(
    x: Tensor, mean_a: Tensor, sigma_a: Tensor, mean_b: Tensor, sigma_b: Tensor, h: Tensor
) -> Tensor:
    one = torch.ones((), dtype=x.dtype, device=x.device)
    a = _where(x < mean_a, gaussian(x, mean_a, sigma_a, one), 1.0, x)
    b = _where(x > mean_b, gaussian(x, mean_b, sigma_b, one), 1.0, x)
    return h * _nan_guard(x) * a * b


def bell(x: Tensor, center: Tensor, width: Tensor, slope: Tensor, h: Tensor) -> Tensor:
    return (
        h * _nan_guard(x) * (1.0 / (1.0 + torch.pow(torch.abs((x - center) / width), 2.0 * slope)))
    )


def sigmoid(x: Tensor, inflection: Tensor, slope: Tensor, h: Tensor) -> Tensor:
    return h * _nan_guard(x) / (1.0 + torch.exp(-slope * (x - inflection)))


def sigmoid_difference(
    x: Tensor, left: Tensor, rising: Tensor, falling: Tensor, right: Tensor, h: Tensor
) -> Tensor:
    one = torch.ones((), dtype=x.dtype, device=x.device)
    a = sigmoid(x, left, rising, one)
    b = sigmoid(x, right, falling, one)
    return h * _nan_guard(x) * torch.abs(a - b)


def sigmoid_product(
    x: Tensor, left: Tensor, rising: Tensor, falling: Tensor, right: Tensor, h: Tensor
) -> Tensor:
    one = torch.ones((), dtype=x.dtype, device=x.device)
    a = sigmoid(x, left, rising, one)
    b = sigmoid(x, right, falling, one)
    return h * _nan_guard(x) * (a * b)


def s_shape(x: Tensor, start: Tensor, end: Tensor, h: Tensor) -> Tensor:
    s, e = start, end
    y = _where(
        x <= s,
        0.0,
        _where(
            x <= 0.5 * (s + e),
            2.0 * torch.square((x - s) / _width(e - s)),
            _where(x < e, 1.0 - 2.0 * torch.square((x - e) / _width(e - s)), 1.0, x),
            x,
        ),
        x,
    )
    return h * _nan_guard(x) * y


def z_shape(x: Tensor, start: Tensor, end: Tensor, h: Tensor) -> Tensor:
    s, e = start, end
    y = _where(
        x <= s,
        1.0,
        _where(
            x < 0.5 * (s + e),
            1.0 - 2.0 * torch.square((x - s) / _width(e - s)),
            _where(x < e, 2.0 * torch.square((x - e) / _width(e - s)), 0.0, x),
            x,
        ),
        x,
    )
    return h * _nan_guard(x) * y


def pi_shape(x: Tensor, bl: Tensor, tl: Tensor, tr: Tensor, br: Tensor, h: Tensor) -> Tensor:
    one = torch.ones((), dtype=x.dtype, device=x.device)
    return h * _nan_guard(x) * s_shape(x, bl, tl, one) * z_shape(x, tr, br, one)


def ramp(x: Tensor, start: Tensor, end: Tensor, h: Tensor) -> Tensor:
    s, e = start, end
    increasing = s < e
    decreasing = s > e
    guard = _where(torch.isnan(x) | (increasing == decreasing), NAN, 1.0, x)
    y = _where(
        increasing & (e > x) & (x > s),
        (x - s) / (e - s),
        _where(
            decreasing & (e < x) & (x < s),
            (s - x) / (s - e),
            ((increasing & (x >= e)) | (decreasing & (x <= e))).to(x.dtype),
            x,
        ),
        x,
    )
    return h * guard * y


def cosine(x: Tensor, center: Tensor, width: Tensor, h: Tensor) -> Tensor:
    within = (x >= center - 0.5 * width) & (x <= center + 0.5 * width)
    y = _where(
        torch.isfinite(x) & within,
        0.5 * (1.0 + torch.cos(2.0 / width * math.pi * (x - center))),
        0.0,
        x,
    )
    return h * _nan_guard(x) * y


def concave(x: Tensor, inflection: Tensor, end: Tensor, h: Tensor) -> Tensor:
    i, e = inflection, end
    increasing = (i <= e) & (x < e)
    decreasing = (i >= e) & (x > e)
    y = _where(
        increasing,
        (e - i) / (2.0 * e - i - x),
        _where(decreasing, (i - e) / (i - 2.0 * e + x), 1.0, x),
        x,
    )
    return h * _nan_guard(x) * y


def spike(x: Tensor, center: Tensor, width: Tensor, h: Tensor) -> Tensor:
    return h * _nan_guard(x) * torch.exp(-torch.abs(10.0 / width * (x - center)))


def binary(x: Tensor, start: Tensor, direction: Tensor, h: Tensor) -> Tensor:
    right = (direction > start) & (x >= start)
    left = (direction < start) & (x <= start)
    return h * _nan_guard(x) * (right | left).to(x.dtype)


def arc(x: Tensor, start: Tensor, end: Tensor, h: Tensor) -> Tensor:
    s, e = start, end
    r = e - s
    c = s + r
    left = s > e
    right = s < e
    on_arc = (left & (c <= x) & (x <= s)) | (right & (s <= x) & (x <= c))
    outside = ((left & (x < e)) | (right & (x > e))).to(x.dtype)
    y = _where(on_arc, torch.sqrt(r**2 - torch.square(x - c)) / torch.abs(r), outside, x)
    return h * _nan_guard(x) * y


def semi_ellipse(x: Tensor, start: Tensor, end: Tensor, h: Tensor) -> Tensor:
    s = torch.minimum(start, end)
    e = torch.maximum(start, end)
    r = (e - s) / 2
    c = s + r
    y = _where((x >= s) & (x <= e), torch.sqrt(r**2 - torch.square(x - c)) / r, 0.0, x)
    return h * _nan_guard(x) * y


def discrete(x: Tensor, xy: Sequence[Tensor], h: Tensor) -> Tensor:
    """np.interp over the (x, y) pairs, including numpy's handling of ties and the last point."""
    xp = torch.stack(list(xy[0::2])).to(x.dtype)
    fp = torch.stack(list(xy[1::2])).to(x.dtype)
    n = xp.shape[0]
    if n == 1:
        return h * _nan_guard(x) * fp[0].expand_as(x)
    flat = x.reshape(-1)
    j = torch.searchsorted(xp.detach().contiguous(), flat.detach().contiguous(), right=True) - 1
    j = j.clamp(0, n - 2)
    x0, x1, y0, y1 = xp[j], xp[j + 1], fp[j], fp[j + 1]
    slope = (y1 - y0) / (x1 - x0)
    y = slope * (flat - x0) + y0
    # numpy retries from the right end of the segment on NaN, then takes y0 on a flat segment.
    retry = slope * (flat - x1) + y1
    y = torch.where(torch.isnan(y), retry, y)
    y = torch.where(torch.isnan(y) & (y0 == y1), y0, y)
    y = torch.where(flat >= xp[-1], fp[-1], y)
    y = torch.where(flat < xp[0], fp[0], y)
    y = torch.where(torch.isnan(flat), NAN, y)
    return h * y.reshape(x.shape)


def constant(x: Tensor, value: Tensor) -> Tensor:
    return torch.full_like(x, 1.0) * value


def linear(x: Tensor, coefficients: Sequence[Tensor], context: Context) -> Tensor:
    """Coefficients times the (locked) input values plus the constant, per row of the batch."""
    if context.inputs is None:
        raise ValueError("linear terms need the input values")
    inputs = context.inputs
    y = coefficients[-1].to(inputs.dtype).expand(inputs.shape[0])
    if len(coefficients) > 1:
        coef = torch.stack(list(coefficients[:-1])).to(inputs.dtype)
        if inputs.shape[1] < 8:
            # numpy sums fewer than 8 values left to right (pairwise blocks start at 8): the same
            # order by hand is the same result, and much faster than torch's reduction over a
            # short inner dimension.
            y = inputs[:, 0] * coef[0]
            for i in range(1, inputs.shape[1]):
                y = y + inputs[:, i] * coef[i]
            y = y + coefficients[-1]
        else:
            y = (inputs * coef).sum(dim=1) + coefficients[-1]
    # Shape (N, 1) on a grid (N, R) so each row uses its own inputs; (N,) for x of shape (N,).
    return y.reshape(-1, *([1] * (x.dim() - 1))) if x.dim() > 1 else y


def function(x: Tensor, formula: expression.Node, context: Context) -> Tensor:
    values = dict(context.values)
    if x.dim() > 1:  # on an (N, R) grid each row reads its own variable values
        values = {k: v.reshape(-1, *([1] * (x.dim() - 1))) for k, v in values.items()}
    values[expression.ARGUMENT] = x
    y = expression.evaluate_float(formula, values, x)
    return y.expand(torch.broadcast_shapes(y.shape, x.shape)).to(x.dtype)


_SHAPED: dict[str, Callable[..., Tensor]] = {
    "triangle": triangle,
    "trapezoid": trapezoid,
    "rectangle": rectangle,
    "gaussian": gaussian,
    "gaussian_product": gaussian_product,
    "bell": bell,
    "sigmoid": sigmoid,
    "sigmoid_difference": sigmoid_difference,
    "sigmoid_product": sigmoid_product,
    "s_shape": s_shape,
    "z_shape": z_shape,
    "pi_shape": pi_shape,
    "ramp": ramp,
    "cosine": cosine,
    "concave": concave,
    "spike": spike,
    "binary": binary,
    "arc": arc,
    "semi_ellipse": semi_ellipse,
}

MONOTONIC = frozenset({"arc", "concave", "ramp", "sigmoid", "s_shape", "z_shape"})
TAKAGI_SUGENO = frozenset({"constant", "linear", "function"})


def membership(
    kind: str,
    x: Tensor,
    params: Sequence[Tensor],
    height: Tensor,
    formula: expression.Node | None = None,
    context: Context | None = None,
) -> Tensor:
    """The membership degree of `x` in a term of `kind` (fuzzylite's `Term.membership`)."""
    if kind in _SHAPED:
        return _SHAPED[kind](x, *params, height)
    if kind == "discrete":
        return discrete(x, params, height)
    if kind == "constant":
        return constant(x, params[0])
    if kind == "linear":
        return linear(x, params, context or Context())
    if kind == "function":
        if formula is None:
            raise ValueError("function terms need their parsed formula")
        return function(x, formula, context or Context())
    raise ValueError(f"unknown term kind {kind!r}")


def tsukamoto(kind: str, y: Tensor, params: Sequence[Tensor], height: Tensor) -> Tensor:
    """The x at which a monotonic term reaches membership `y` (fuzzylite's `Term.tsukamoto`)."""
    h = height
    if kind == "arc":
        s, e = params
        r = e - s
        c = s + r
        sign = torch.where(s < e, -1.0, 1.0).to(y.dtype)
        return c + sign * torch.sqrt(r**2 - torch.square(y * r / h))
    if kind == "concave":
        i, e = params
        return h * (i - e) / y + 2 * e - i
    if kind == "ramp":
        s, e = params
        return s + (e - s) * y / h
    if kind == "sigmoid":
        i, s = params
        return i + torch.log(h / y - 1.0) / -s
    if kind == "s_shape":
        s, e = params
        return torch.where(
            y <= h / 2.0,
            s + (e - s) * torch.sqrt(y / (2 * h)),
            e - (e - s) * torch.sqrt((h - y) / (2 * h)),
        )
    if kind == "z_shape":
        s, e = params
        return torch.where(
            y <= h / 2.0,
            e - (e - s) * torch.sqrt(y / (2 * h)),
            s + (e - s) * torch.sqrt((h - y) / (2 * h)),
        )
    raise ValueError(f"term kind {kind!r} is not monotonic: it has no Tsukamoto inverse")

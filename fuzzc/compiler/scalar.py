"""Membership functions, norms and hedges on Python floats: one row without tensors.

A torch operation costs a few microseconds of dispatch whatever its size, so one row through
the stacked plan costs what a thousand rows do (0.2 to 1 ms for the shipped rules). For one row
the same formulas on Python floats take some tens of nanoseconds each. The functions here
follow `membership.py`, `norms.py` (and so fuzzylite's `term.py` and `norm.py`) branch for
branch, with IEEE results where Python would raise: x / 0 is +-inf or NaN, exp overflows to
inf, sqrt of a negative number is NaN. Results agree with the tensor versions to the last bit
except where torch's vectorised exp, log, pow or sqrt round differently from the C library's
(one unit in the last place, as between torch and numpy).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Sequence

NAN = math.nan
INF = math.inf

Scalar = Callable[..., float]


def div(a: float, b: float) -> float:
    """a / b with IEEE semantics for a zero divisor (Python raises)."""
    if b:
        return a / b
    if a != a or a == 0.0:
        return NAN
    return math.copysign(INF, a) * math.copysign(1.0, b)


def exp(v: float) -> float:
    try:
        return math.exp(v)
    except OverflowError:
        return INF


def sqrt(v: float) -> float:
    return math.sqrt(v) if v >= 0.0 else NAN


def log(v: float) -> float:
    if v > 0.0:
        return math.log(v) if v != INF else INF
    return -INF if v == 0.0 else NAN


def log1p(v: float) -> float:
    if v > -1.0:
        return math.log1p(v) if v != INF else INF
    return -INF if v == -1.0 else NAN


def power(a: float, b: float) -> float:
    """torch.pow for floats: inf on overflow, NaN where the real power is undefined."""
    try:
        result = a**b
    except OverflowError:
        return INF
    except ZeroDivisionError:  # 0 ** negative
        return INF
    return NAN if isinstance(result, complex) else float(result)


def minimum(a: float, b: float) -> float:
    """torch.minimum: NaN if either is (a + b is NaN exactly then)."""
    return a if a <= b else (b if b < a else a + b)


def maximum(a: float, b: float) -> float:
    return a if a >= b else (b if b > a else a + b)


def _guard(x: float, y: float) -> float:
    # fuzzylite's np.where(np.isnan(x), nan, 1.0) factor
    return NAN if x != x else y


# ----------------------------------------------------------------------------- memberships


def triangle(x: float, a: float, b: float, c: float, h: float) -> float:
    if x < a or x > c:
        y = 0.0
    elif x == b or (a == -INF and x < b) or (c == INF and x > b):
        y = 1.0
    elif x < b:
        y = div(x - a, b - a)
    elif x > b:
        y = div(c - x, c - b)
    else:
        y = NAN
    return h * _guard(x, 1.0) * y


def trapezoid(x: float, a: float, b: float, c: float, d: float, h: float) -> float:
    if x < a or x > d:
        y = 0.0
    elif (b <= x <= c) or (a == -INF and x < b) or (d == INF and x > c):
        y = 1.0
    elif x < b:
        y = div(x - a, b - a)
    elif x > c:
        y = div(d - x, d - c)
    else:
        y = NAN
    return h * _guard(x, 1.0) * y


def rectangle(x: float, start: float, end: float, h: float) -> float:
    s, e = minimum(start, end), maximum(start, end)
    return h * _guard(x, 1.0) * (1.0 if s <= x <= e else 0.0)


def gaussian(x: float, mean: float, sigma: float, h: float) -> float:
    d = x - mean
    return h * _guard(x, 1.0) * exp(div(-(d * d), 2.0 * (sigma * sigma)))


def gaussian_product(x: float, ma: float, sa: float, mb: float, sb: float, h: float) -> float:
    a = gaussian(x, ma, sa, 1.0) if x < ma else 1.0
    b = gaussian(x, mb, sb, 1.0) if x > mb else 1.0
    return h * _guard(x, 1.0) * a * b


def bell(x: float, center: float, width: float, slope: float, h: float) -> float:
    ratio = abs(div(x - center, width))
    return h * _guard(x, 1.0) * div(1.0, 1.0 + power(ratio, 2.0 * slope))


def sigmoid(x: float, inflection: float, slope: float, h: float) -> float:
    return div(h * _guard(x, 1.0), 1.0 + exp(-slope * (x - inflection)))


def sigmoid_difference(x: float, left: float, rising: float, falling: float, right: float,
                       h: float) -> float:  # fmt: skip
    a = sigmoid(x, left, rising, 1.0)
    b = sigmoid(x, right, falling, 1.0)
    return h * _guard(x, 1.0) * abs(a - b)


def sigmoid_product(x: float, left: float, rising: float, falling: float, right: float,
                    h: float) -> float:  # fmt: skip
    a = sigmoid(x, left, rising, 1.0)
    b = sigmoid(x, right, falling, 1.0)
    return h * _guard(x, 1.0) * (a * b)


def s_shape(x: float, start: float, end: float, h: float) -> float:
    s, e = start, end
    if x <= s:
        y = 0.0
    elif x <= 0.5 * (s + e):
        r = div(x - s, e - s)
        y = 2.0 * (r * r)
    elif x < e:
        r = div(x - e, e - s)
        y = 1.0 - 2.0 * (r * r)
    else:
        y = 1.0
    return h * _guard(x, 1.0) * y


def z_shape(x: float, start: float, end: float, h: float) -> float:
    s, e = start, end
    if x <= s:
        y = 1.0
    elif x < 0.5 * (s + e):
        r = div(x - s, e - s)
        y = 1.0 - 2.0 * (r * r)
    elif x < e:
        r = div(x - e, e - s)
        y = 2.0 * (r * r)
    else:
        y = 0.0
    return h * _guard(x, 1.0) * y


def pi_shape(x: float, bl: float, tl: float, tr: float, br: float, h: float) -> float:
    return h * _guard(x, 1.0) * s_shape(x, bl, tl, 1.0) * z_shape(x, tr, br, 1.0)


def ramp(x: float, start: float, end: float, h: float) -> float:
    s, e = start, end
    increasing, decreasing = s < e, s > e
    guard = NAN if x != x or increasing == decreasing else 1.0
    if increasing and e > x > s:
        y = div(x - s, e - s)
    elif decreasing and e < x < s:
        y = div(s - x, s - e)
    else:
        y = 1.0 if (increasing and x >= e) or (decreasing and x <= e) else 0.0
    return h * guard * y


def cosine(x: float, center: float, width: float, h: float) -> float:
    within = center - 0.5 * width <= x <= center + 0.5 * width
    if math.isfinite(x) and within:
        y = 0.5 * (1.0 + math.cos(div(2.0, width) * math.pi * (x - center)))
    else:
        y = 0.0
    return h * _guard(x, 1.0) * y


def concave(x: float, inflection: float, end: float, h: float) -> float:
    i, e = inflection, end
    if i <= e and x < e:
        y = div(e - i, 2.0 * e - i - x)
    elif i >= e and x > e:
        y = div(i - e, i - 2.0 * e + x)
    else:
        y = 1.0
    return h * _guard(x, 1.0) * y


def spike(x: float, center: float, width: float, h: float) -> float:
    return h * _guard(x, 1.0) * exp(-abs(div(10.0, width) * (x - center)))


def binary(x: float, start: float, direction: float, h: float) -> float:
    on = (direction > start and x >= start) or (direction < start and x <= start)
    return h * _guard(x, 1.0) * (1.0 if on else 0.0)


def arc(x: float, start: float, end: float, h: float) -> float:
    s, e = start, end
    r = e - s
    c = s + r
    left, right = s > e, s < e
    if (left and c <= x <= s) or (right and s <= x <= c):
        d = x - c
        y = div(sqrt(r * r - d * d), abs(r))
    else:
        y = 1.0 if (left and x < e) or (right and x > e) else 0.0
    return h * _guard(x, 1.0) * y


def semi_ellipse(x: float, start: float, end: float, h: float) -> float:
    s, e = minimum(start, end), maximum(start, end)
    r = (e - s) / 2
    c = s + r
    if s <= x <= e:
        d = x - c
        y = div(sqrt(r * r - d * d), r)
    else:
        y = 0.0
    return h * _guard(x, 1.0) * y


def discrete(x: float, *params: float) -> float:
    """np.interp over (x, y) pairs, as `membership.discrete` computes it; the height last."""
    *xy, h = params
    xp, fp = xy[0::2], xy[1::2]
    n = len(xp)
    if n == 1:
        return h * _guard(x, 1.0) * fp[0]
    if x != x:
        return NAN
    j = min(max(bisect_right(xp, x) - 1, 0), n - 2)
    x0, x1, y0, y1 = xp[j], xp[j + 1], fp[j], fp[j + 1]
    slope = div(y1 - y0, x1 - x0)
    y = slope * (x - x0) + y0
    if y != y:
        y = slope * (x - x1) + y1
    if y != y and y0 == y1:
        y = y0
    if x >= xp[-1]:
        y = fp[-1]
    if x < xp[0]:
        y = fp[0]
    return h * y


SHAPED: dict[str, Scalar] = {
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
    "discrete": discrete,
}


def membership_function(
    kind: str, params: Sequence[float], height: float
) -> Callable[[float], float] | None:
    """x -> membership of a term with these values, or None for kinds that need more than x
    (linear, function) or tensors."""
    f = SHAPED.get(kind)
    if f is None:
        if kind == "constant":
            value = params[0]
            return lambda x: 1.0 * value
        return None
    if kind == "discrete":
        xs = params[0::2]
        if len(params) % 2 or not params or any(a > b for a, b in zip(xs, xs[1:], strict=False)):
            return None  # torch.searchsorted's answer on unsorted knots is not np.interp's
        bound = (*params, height)
        return lambda x: discrete(x, *bound)
    bound = (*params, height)
    if kind == "triangle":
        a, b, c = params
        return lambda x: triangle(x, a, b, c, height)
    if kind == "trapezoid":
        a, b, c, d = params
        return lambda x: trapezoid(x, a, b, c, d, height)
    if kind == "gaussian":
        mean, sigma = params
        return lambda x: gaussian(x, mean, sigma, height)
    if kind in ("s_shape", "z_shape"):
        return _spline(kind == "s_shape", params[0], params[1], height)
    return lambda x: f(x, *bound)


def _spline(rising: bool, s: float, e: float, h: float) -> Callable[[float], float]:
    """`s_shape` or `z_shape` with its constants worked out once (one call a membership, the
    rules' commonest kinds). The same numbers: `div(a, e - s)` is only reached where x lies
    strictly between distinct s and e, so e - s is not 0 there and it is a plain division;
    the height times `_guard`'s 1.0 is the height, and a NaN x is NaN."""
    mid = 0.5 * (s + e)
    w = e - s

    if rising:

        def s_curve(x: float) -> float:
            if x <= s:
                y = 0.0
            elif x <= mid:
                r = (x - s) / w
                y = 2.0 * (r * r)
            elif x < e:
                r = (x - e) / w
                y = 1.0 - 2.0 * (r * r)
            elif x != x:
                return NAN
            else:
                y = 1.0
            return h * y

        return s_curve

    def z_curve(x: float) -> float:
        if x <= s:
            y = 1.0
        elif x < mid:
            r = (x - s) / w
            y = 1.0 - 2.0 * (r * r)
        elif x < e:
            r = (x - e) / w
            y = 2.0 * (r * r)
        elif x != x:
            return NAN
        else:
            y = 0.0
        return h * y

    return z_curve


def tsukamoto(kind: str, y: float, params: Sequence[float], h: float) -> float | None:
    """`membership.tsukamoto` on floats; None for a kind without an inverse."""
    if kind == "arc":
        s, e = params
        r = e - s
        c = s + r
        sign = -1.0 if s < e else 1.0
        q = div(y * r, h)
        return c + sign * sqrt(r * r - q * q)
    if kind == "concave":
        i, e = params
        return div(h * (i - e), y) + 2 * e - i
    if kind == "ramp":
        s, e = params
        return s + div((e - s) * y, h)
    if kind == "sigmoid":
        i, s = params
        return i + div(log(div(h, y) - 1.0), -s)
    if kind == "s_shape":
        s, e = params
        if y <= h / 2.0:
            return s + (e - s) * sqrt(div(y, 2 * h))
        return e - (e - s) * sqrt(div(h - y, 2 * h))
    if kind == "z_shape":
        s, e = params
        if y <= h / 2.0:
            return e - (e - s) * sqrt(div(y, 2 * h))
        return s + (e - s) * sqrt(div(h - y, 2 * h))
    return None


# ---------------------------------------------------------------------------------- norms


def _drastic_product(a: float, b: float) -> float:
    return minimum(a, b) if maximum(a, b) == 1.0 else 0.0


def _einstein_product(a: float, b: float) -> float:
    ab = a * b
    return div(ab, 2.0 - (a + b - ab))


def _hamacher_product(a: float, b: float) -> float:
    ab = a * b
    return div(ab, a + b - ab) if a + b != 0.0 else 0.0


TNORMS: dict[str, Callable[[float, float], float]] = {
    "minimum": minimum,
    "algebraic_product": lambda a, b: a * b,
    "bounded_difference": lambda a, b: maximum(0.0, a + b - 1),
    "drastic_product": _drastic_product,
    "einstein_product": _einstein_product,
    "hamacher_product": _hamacher_product,
    "nilpotent_minimum": lambda a, b: minimum(a, b) if a + b > 1.0 else 0.0,
}


def _hamacher_sum(a: float, b: float) -> float:
    ab = a * b
    return div(a + b - 2.0 * a * b, 1.0 - ab) if ab != 1.0 else 1.0


SNORMS: dict[str, Callable[[float, float], float]] = {
    "maximum": maximum,
    "algebraic_sum": lambda a, b: a + b - (a * b),
    "bounded_sum": lambda a, b: minimum(1.0, a + b),
    "drastic_sum": lambda a, b: maximum(a, b) if minimum(a, b) == 0.0 else 1.0,
    "einstein_sum": lambda a, b: div(a + b, 1.0 + a * b),
    "hamacher_sum": _hamacher_sum,
    "nilpotent_maximum": lambda a, b: maximum(a, b) if a + b < 1.0 else 1.0,
    "normalized_sum": lambda a, b: div(a + b, maximum(1.0, a + b)),
    "unbounded_sum": lambda a, b: a + b,
}


def _extremely(x: float) -> float:
    if x <= 0.5:
        return 2 * (x * x)
    d = 1 - x
    return 1 - 2 * (d * d)


def _seldom(x: float) -> float:
    return sqrt(0.5 * x) if x <= 0.5 else 1 - sqrt(0.5 * (1 - x))


HEDGES: dict[str, Callable[[float], float]] = {
    "any": lambda x: 1.0,
    "not": lambda x: 1 - x,
    "extremely": _extremely,
    "seldom": _seldom,
    "somewhat": sqrt,
    "very": lambda x: x * x,
}


def apply_hedges(hedges: tuple[str, ...], degree: float) -> float:
    for hedge in reversed(hedges):
        degree = HEDGES[hedge](degree)
    return degree


def nan_to_num(d: float) -> float:
    """fuzzylite's Activated.degree setter: NaN -> 0, +inf -> 1, -inf -> 0."""
    if d != d:
        return 0.0
    if d == INF:
        return 1.0
    return 0.0 if d == -INF else d


def clamp(x: float, lo: float, hi: float) -> float:
    """torch.clamp: NaN stays NaN."""
    return lo if x < lo else (hi if x > hi else x)


__all__ = ["HEDGES", "SNORMS", "TNORMS", "membership_function", "tsukamoto"]

"""Set centres and widths from parameters: the half-membership cut of the actual shape."""

from __future__ import annotations

import math

import pytest

from fuzzc.learning import shapes


@pytest.mark.parametrize(
    ("kind", "params", "membership"),
    [
        ("triangle", (1.0, 3.0, 7.0), lambda x: max(min((x - 1) / 2, (7 - x) / 4), 0.0)),
        ("gaussian", (4.0, 1.5), lambda x: math.exp(-((x - 4) ** 2) / (2 * 1.5**2))),
        ("bell", (5.0, 2.0, 3.0), lambda x: 1 / (1 + abs((x - 5) / 2.0) ** 6)),
        ("trapezoid", (1.0, 3.0, 5.0, 9.0), lambda x: max(min((x - 1) / 2, 1.0, (9 - x) / 4), 0)),
    ],
)
def test_width_is_the_half_membership_cut(kind, params, membership) -> None:  # type: ignore[no-untyped-def]
    grid = [i / 1000 for i in range(-2000, 12001)]
    cut = [x for x in grid if membership(x) >= 0.5]
    assert shapes.width(kind, params) == pytest.approx(cut[-1] - cut[0], abs=2e-3)
    peak = max(grid, key=membership)
    assert cut[0] <= shapes.centre(kind, params) <= cut[-1]
    assert membership(shapes.centre(kind, params)) == pytest.approx(membership(peak), abs=1e-9)


def test_placeless_consequents_have_no_centre() -> None:
    assert shapes.centre("linear", (1.0, 2.0)) is None
    assert shapes.width("sigmoid", (5.0, 2.0)) is None
    assert shapes.centre("constant", (0.3,)) == 0.3

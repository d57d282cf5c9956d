"""The regularisers: zero on well-behaved sets, growing as sets collapse, spread, cross or leave."""

from __future__ import annotations

import pytest
import torch

from fuzzc.learning.losses import (
    SetPlace,
    membership_complexity,
    order_penalty,
    rule_sparsity,
    universe_penalty,
    width_penalty,
)


def _place(term: str, centre: float, width: float | None = 2.0) -> SetPlace:
    c = torch.tensor(centre, requires_grad=True)
    w = None if width is None else torch.tensor(width, requires_grad=True)
    return SetPlace("x", term, 0.0, 10.0, c, w)


def test_well_behaved_sets_cost_nothing() -> None:
    places = [_place("low", 2.0), _place("mid", 5.0), _place("high", 8.0)]
    loss = membership_complexity(places, {"x": ["low", "mid", "high"]})
    assert loss.item() == 0.0


def test_collapse_and_spread_are_penalised_and_push_back() -> None:
    narrow, wide = _place("narrow", 5.0, 0.01), _place("wide", 5.0, 9.9)
    assert width_penalty([narrow]).item() > 0.9  # near 1 at width 0
    assert width_penalty([wide]).item() > 0.0
    width_penalty([narrow, wide]).backward()
    assert narrow.width.grad.item() < 0  # descending the gradient widens the narrow set
    assert wide.width.grad.item() > 0  # ... and narrows the wide one


def test_shoulders_have_no_width_to_penalise() -> None:
    assert width_penalty([_place("shoulder", 9.0, None)]).item() == 0.0


def test_crossed_neighbours_are_pushed_apart() -> None:
    left, right = _place("left", 6.0), _place("right", 4.0)
    loss = order_penalty([left, right], {"x": ["left", "right"]})
    assert loss.item() == pytest.approx(2.0 / 10.0 + 0.01)  # linear, with the margin
    loss.backward()
    assert left.centre.grad.item() > 0 and right.centre.grad.item() < 0


def test_centre_outside_universe_is_penalised() -> None:
    assert universe_penalty([_place("in", 10.0)]).item() == 0.0
    assert universe_penalty([_place("out", 12.0)]).item() == pytest.approx(0.04)


def test_rule_sparsity_is_mean_absolute_weight() -> None:
    assert rule_sparsity([torch.tensor([0.5, 1.0]), torch.tensor(0.0)]).item() == 0.5
    assert rule_sparsity([]).item() == 0.0


def test_rule_sparsity_is_relative_to_the_largest_weight() -> None:
    """Shrinking every weight alike changes nothing a weighted average computes: no reward."""
    assert rule_sparsity([torch.tensor([0.25, 0.5]), torch.tensor(0.0)]).item() == 0.5
    assert rule_sparsity([torch.tensor([0.02, 0.02])]).item() == 1.0
    assert rule_sparsity([torch.tensor([1.0, 0.0, 0.0, 0.0])]).item() == 0.25


def test_fixed_sets_only_take_part_in_the_order() -> None:
    fixed = SetPlace("x", "fixed", 0.0, 10.0, torch.tensor(12.0), torch.tensor(0.0), False)
    learned = _place("learned", 11.0)
    assert width_penalty([fixed]).item() == 0.0
    assert universe_penalty([fixed]).item() == 0.0
    assert order_penalty([learned, fixed], {"x": ["fixed", "learned"]}).item() > 0.0

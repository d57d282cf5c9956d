"""Soundness of the verifier's bounds: they contain every output exact mode computes.

Over generated systems (every term kind, norm, hedge, activation and defuzzifier the strategies
draw), on the whole universe and on random sub-boxes, and for each kind, norm and hedge alone on
random intervals. Lock-previous is switched off (it carries state between calls, which a bound
on one call does not cover); what the verifier reports unsupported is skipped, and the share it
supports is checked so the property cannot pass by skipping everything. Proved safety sections
are checked against the controller's own clipping code on samples, refuted ones at their
counterexamples.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.analysis.abstract import AbstractSystem, Bound
from fuzzc.analysis.intervals import (
    Interval,
    Unsupported,
    apply_hedges,
    membership_range,
    snorm,
    tnorm,
)
from fuzzc.analysis.verify import Limits, Verifier
from fuzzc.compiler.compile import compile_system
from fuzzc.compiler.membership import membership
from fuzzc.compiler.norms import HEDGES, SNORMS, TNORMS
from fuzzc.compiler.norms import apply_hedges as exact_hedges
from fuzzc.errors import FuzzcError
from tests.fuzzc.strategies import shaped_terms, systems

SUPPORTED: dict[str, int] = {"yes": 0, "no": 0}
VERDICTS: dict[str, int] = {"proved": 0, "refuted": 0, "unknown": 0}


def _stateless(system: ir.FuzzySystem) -> ir.FuzzySystem:
    return replace(system, outputs=tuple(replace(o, lock_previous=False) for o in system.outputs))


def _samples(box: tuple[Interval, ...], seed: int, n: int = 200) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor([i.lo for i in box], dtype=torch.float64)
    hi = torch.tensor([i.hi for i in box], dtype=torch.float64)
    x = lo + (hi - lo) * torch.rand(n, len(box), generator=g, dtype=torch.float64)
    corners = torch.stack([lo, hi, 0.5 * (lo + hi)])
    return torch.cat([x, corners])


def _exact(system: ir.FuzzySystem, x: torch.Tensor) -> torch.Tensor:
    module = compile_system(system, "exact", torch.float64)
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        return module(x)


def _assert_contains(bounds: list[Bound], y: torch.Tensor) -> None:
    for j, bound in enumerate(bounds):
        column = y[:, j]
        nan = torch.isnan(column)
        if bool(nan.any()):
            assert bound.nan, f"output {j} is NaN somewhere, its bound {bound} says never"
        values = column[~nan]
        if values.numel():
            assert bound.value is not None, f"output {j} has values, its bound {bound} none"
            assert bound.value.lo <= float(values.min()), (j, bound, float(values.min()))
            assert float(values.max()) <= bound.value.hi, (j, bound, float(values.max()))


def _bounds(system: ir.FuzzySystem, box=None) -> list[Bound] | None:  # type: ignore[no-untyped-def]
    try:
        abstract = AbstractSystem(system)
        bounds = abstract.outputs(box or abstract.root())
    except Unsupported:
        SUPPORTED["no"] += 1
        return None
    SUPPORTED["yes"] += 1
    return bounds


DRASTIC_AT_ONE = """\
system s
input a [0, 1]
    term t triangle(0, 0.3333, 1)
end
output b [0, 1]
    term t triangle(0, 0.3333, 1)
    aggregation maximum
    defuzzifier centroid resolution 1000
    default 1
end
rules r
    implication drastic_product
    if a is any then b is very t
end
"""


def test_a_drastic_implication_at_degree_one_keeps_its_set() -> None:
    """`make fuzz` found it: the degree's rounding slack carried 1 to 1 + 1e-12, where the
    drastic product is 0, so the bound said no rule fires (the default, 1) while exact mode
    gives the centroid of the whole set, 0.4444."""
    from fuzzc.language.parser import parse

    system = parse(DRASTIC_AT_ONE, "drastic.fz")
    x = torch.linspace(0, 1, 11, dtype=torch.float64)[:, None]
    y = _exact(system, x)
    assert float(y[0, 0]) == pytest.approx(0.4444, abs=1e-3)
    bounds = _bounds(system)
    assert bounds is not None
    _assert_contains(bounds, y)


@settings(max_examples=120)
@given(systems(max_inputs=2, max_rules=4), st.integers(0, 2**31 - 1), st.data())
def test_bounds_contain_every_sampled_output(system: ir.FuzzySystem, seed: int, data) -> None:  # type: ignore[no-untyped-def]
    system = _stateless(system)
    try:
        AbstractSystem(system)
        compile_system(system, "exact", torch.float64)
    except FuzzcError:  # a system exact mode itself refuses (mixed weighted kinds, ...)
        return
    root = tuple(Interval(v.minimum, v.maximum) for v in system.inputs)
    bounds = _bounds(system)
    if bounds is None:
        return
    try:
        y = _exact(system, _samples(root, seed))
    except KeyError:  # exact mode's own crash: an integral output with no aggregation
        return
    _assert_contains(bounds, y)
    # A random sub-box: the bound on it holds for the points in it.
    box = []
    for interval in root:
        a, b = sorted(data.draw(st.lists(st.floats(0, 1), min_size=2, max_size=2)))
        box.append(Interval(interval.lo + a * interval.width, interval.lo + b * interval.width))
    sub = _bounds(system, tuple(box))
    if sub is None:  # a sub-box can meet what the root did not (a degree outside [0, 1])
        return
    try:
        y = _exact(system, _samples(tuple(box), seed + 1, 50))
    except KeyError:  # as above
        return
    _assert_contains(sub, y)


def test_the_property_covers_most_systems() -> None:
    """Run after the property above: the verifier supported most of the generated systems."""
    if SUPPORTED["yes"] + SUPPORTED["no"] == 0:
        pytest.skip("runs after test_bounds_contain_every_sampled_output")
    share = SUPPORTED["yes"] / (SUPPORTED["yes"] + SUPPORTED["no"])
    assert share > 0.6, SUPPORTED


@settings(max_examples=150)
@given(st.data())
def test_membership_ranges_contain_the_memberships_of_every_kind(data) -> None:  # type: ignore[no-untyped-def]
    lo, hi = -3.0, 5.0
    term = data.draw(shaped_terms("t", lo, hi))
    a, b = sorted(data.draw(st.lists(st.floats(lo, hi), min_size=2, max_size=2)))
    bound = membership_range(term, Interval(a, b))
    x = torch.linspace(a, b, 401, dtype=torch.float64)
    params = [torch.tensor(p, dtype=torch.float64) for p in term.params]
    y = membership(term.kind, x, params, torch.tensor(term.height, dtype=torch.float64))
    assert bound.lo <= float(y.min()) and float(y.max()) <= bound.hi, (term, a, b, bound)


@pytest.mark.parametrize("name", sorted(TNORMS) + sorted(SNORMS))
def test_norm_intervals_contain_the_norm_of_every_pair(name: str) -> None:
    g = torch.Generator().manual_seed(7)
    table = TNORMS if name in TNORMS else SNORMS
    bounded = tnorm if name in TNORMS else snorm
    for _ in range(50):
        ends = torch.rand(4, generator=g, dtype=torch.float64).tolist()
        ends[0] = 0.0 if ends[0] < 0.1 else ends[0]
        ends[3] = 1.0 if ends[3] > 0.9 else ends[3]
        a = Interval(*sorted(ends[:2]))
        b = Interval(*sorted(ends[2:]))
        bound = bounded(name, a, b)
        xa = torch.linspace(a.lo, a.hi, 21, dtype=torch.float64)[:, None]
        xb = torch.linspace(b.lo, b.hi, 21, dtype=torch.float64)[None, :]
        values = table[name](xa.expand(21, 21), xb.expand(21, 21))
        assert bound.lo <= float(values.min()) and float(values.max()) <= bound.hi, (a, b, bound)


@pytest.mark.parametrize("name", sorted(HEDGES))
def test_hedge_intervals_contain_the_hedged_degrees(name: str) -> None:
    for lo, hi in [(0.0, 0.3), (0.2, 0.7), (0.5, 1.0), (0.0, 1.0)]:
        bound = apply_hedges((name,), Interval(lo, hi))
        x = torch.linspace(lo, hi, 101, dtype=torch.float64)
        y = exact_hedges((name,), x)
        assert bound.lo <= float(y.min()) and float(y.max()) <= bound.hi


@settings(max_examples=15)
@given(systems(max_inputs=2, max_rules=3, max_outputs=1), st.integers(0, 2**31 - 1))
def test_refined_ranges_contain_the_samples_and_tighten(system: ir.FuzzySystem, seed: int) -> None:
    system = _stateless(system)
    try:
        verifier = Verifier(system, limits=Limits(time=0.5, boxes=64))
        root_bounds = verifier.abstract.outputs(verifier.root)
    except (Unsupported, FuzzcError):
        return
    result = verifier.output_range(system.outputs[0].name)
    y = _exact(system, _samples(verifier.root, seed))[:, 0]
    values = y[~torch.isnan(y)]
    if result.verdict != "proved" or result.bounds is None or not values.numel():
        return
    assert result.bounds.lo <= float(values.min()) and float(values.max()) <= result.bounds.hi
    root = root_bounds[0].value
    assert root is not None
    assert root.lo <= result.bounds.lo and result.bounds.hi <= root.hi  # never looser
    assert math.isfinite(result.bounds.width)


@settings(max_examples=40)
@given(systems(max_inputs=2, max_rules=3, max_outputs=2), st.integers(0, 2**31 - 1))
def test_proved_safety_sections_hold_and_refuted_ones_break(
    system: ir.FuzzySystem, seed: int
) -> None:
    """Against the controller's own code: `with_conditions`, then `apply_safety`."""
    from fuzzc.agents.controller import Limit, apply_safety, with_conditions

    system = _stateless(system)
    if not system.safety:
        return
    try:
        verifier = Verifier(system, limits=Limits(time=0.5, boxes=200))
    except (Unsupported, FuzzcError):
        return
    results = verifier.safety()
    names = [o.name for o in system.outputs]
    limits, conditional = [], 0
    for c in system.safety:
        lo, hi = c.bounds
        lo = -math.inf if c.op == "<=" else lo
        hi = math.inf if c.op == ">=" else hi
        limits.append(
            Limit(names.index(c.output), lo, hi, None if c.condition is None else conditional)
        )
        conditional += c.condition is not None
    try:
        module = compile_system(with_conditions(system), "exact", torch.float64)
    except FuzzcError:  # the controller refuses it too (a condition's `and` with no conjunction)
        return
    x = _samples(verifier.root, seed)
    rows: dict[int, int] = {}  # result -> the row of its counterexample
    for k, result in enumerate(results):
        if result.counterexample is not None:
            point = [[result.counterexample[v.name] for v in system.inputs]]
            rows[k] = len(x)
            x = torch.cat([x, torch.tensor(point, dtype=torch.float64)])
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        try:
            full = module(x)
        except KeyError:  # exact mode's own crash: an integral output with no aggregation
            return
    n = len(system.outputs)
    executed = apply_safety(full[:, :n], full[:, n:], limits)
    for k, (result, limit, c) in enumerate(zip(results, limits, system.safety, strict=True)):
        applies = torch.ones(len(x), dtype=torch.bool)
        if limit.condition is not None:
            applies = full[:, n + limit.condition] >= 0.5
        value = executed[:, limit.column]
        broken = applies & (torch.isnan(value) | (value < limit.lo) | (value > limit.hi))
        if result.verdict == "proved":
            assert not bool(broken.any()), (k, c, result)
        elif result.verdict == "refuted":
            assert bool(broken[rows[k]]), (k, c, result)
        VERDICTS[result.verdict] += 1


def test_the_safety_property_met_both_verdicts() -> None:
    """Run after the property above: it checked proofs and refutations alike."""
    if sum(VERDICTS.values()) == 0:
        pytest.skip("runs after test_proved_safety_sections_hold_and_refuted_ones_break")
    assert VERDICTS["proved"] > 0 and VERDICTS["refuted"] > 0, VERDICTS


TSUKAMOTO = """\
system tsukamoto
input x [0, 10]
    term low  triangle(0, 0, 6)
    term high triangle(4, 10, 10)
end
output y [0, 10]
    term rising  ramp(0, 10)
    term falling s_shape(2, 9)
    term steep   sigmoid(5, -2)
    defuzzifier weighted_average tsukamoto
    default 5
end
rules r
    if x is low then y is rising
    if x is high then y is falling with 0.8
    if x is very high then y is steep with 0.5
end
"""


def test_tsukamoto_consequents_are_bounded_soundly() -> None:
    from fuzzc.language.parser import parse

    system = parse(TSUKAMOTO, "tsukamoto.fz")
    abstract = AbstractSystem(system)
    x = torch.linspace(0, 10, 2001, dtype=torch.float64)[:, None]
    y = _exact(system, x)[:, 0]
    bounded = 0
    for lo, hi in [(0.0, 10.0), (0.0, 3.0), (4.5, 5.5), (7.0, 10.0)]:
        try:
            bound = abstract.outputs((Interval(lo, hi),))[0]
        except Unsupported as why:  # degree 0 of the sigmoid: an infinite inverse
            assert "unbounded" in str(why)
            continue
        inside = y[(x[:, 0] >= lo) & (x[:, 0] <= hi)]
        assert bound.value is not None
        assert bound.value.lo <= float(inside.min()) and float(inside.max()) <= bound.value.hi
        assert bound.value.width < 10.0  # and not merely the universe
        bounded += 1
    assert bounded >= 2  # the boxes where `very high` can be 0 have no finite sigmoid inverse

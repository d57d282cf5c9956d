"""The one-row plan's short ways give its long way's numbers bit for bit: several rows in one
call (`RowExact.many`), rules that read one term by index, constant consequents aggregated by
the maximum without a call, s- and z-shapes with their constants worked out once."""

from __future__ import annotations

import math
import random

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.compiler import scalar
from fuzzc.compiler.compile import compile_system
from fuzzc.compiler.onerow import RowExact
from fuzzc.interop import load

from .test_inference import random_system
from .test_onerow import REFERENCE, ROOT, SPECIAL
from .test_stacked import points


def plans(system: ir.FuzzySystem) -> tuple[RowExact, RowExact] | None:
    """The module's one-row plan, and the same plan built to take none of the short ways:
    every rule a tree of calls, every output the general weighted value."""
    module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    if module.stacked is None:
        return None
    prepared, row = module._prepared()
    if row is None:
        return None
    values, weights = module.float_values()
    general = scalar.SNORMS["maximum"]
    scalar.SNORMS["maximum"] = lambda a, b: general(a, b)  # not `maximum` itself: no shortcut
    try:
        slow = RowExact(module.stacked, values, weights, prepared)
    finally:
        scalar.SNORMS["maximum"] = general
    slow.simple = None
    return row, slow


def same(a: list[list[float]], b: list[list[float]]) -> bool:
    def bits(x: float, y: float) -> bool:
        if x != x:
            return y != y
        return x == y and math.copysign(1.0, x) == math.copysign(1.0, y)

    return all(bits(x, y) for p, q in zip(a, b, strict=True) for x, y in zip(p, q, strict=True))


def assert_many_is_row_by_row(system: ir.FuzzySystem, rows: list[list[float]]) -> bool:
    found = plans(system)
    if found is None or found[0].locked:
        return False
    row, slow = found
    expected = [slow(r, [math.nan] * len(system.outputs))[0] for r in rows]
    assert same(row.many(rows), expected), system.name
    assert same([row(r, [math.nan] * len(expected[0]))[0] for r in rows], expected)
    return True


def test_many_is_row_by_row_on_the_shipped_rules() -> None:
    checked = 0
    for path in sorted((ROOT / "rules").glob("*.fz")):
        system = load(path)
        rng = random.Random(path.name)
        rows = [
            [rng.uniform(v.minimum - 1, v.maximum + 1) for v in system.inputs] for _ in range(40)
        ]
        rows[0] = [math.nan] * len(system.inputs)
        rows[1] = [v.minimum for v in system.inputs]
        checked += assert_many_is_row_by_row(system, rows)
    assert checked >= 6


@pytest.mark.skipif(not REFERENCE.is_dir(), reason=f"reference data not found at {REFERENCE}")
def test_many_is_row_by_row_on_every_reference_system() -> None:
    checked = 0
    for path in sorted(REFERENCE.rglob("*.fll")):
        system = load(path)
        checked += assert_many_is_row_by_row(system, points(system, 20).tolist())
    assert checked >= 40


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)
@given(system=random_system(), seed=st.integers(0, 2**16))
def test_many_is_row_by_row_on_random_systems(system: ir.FuzzySystem, seed: int) -> None:
    assert_many_is_row_by_row(system, points(system, 8, seed).tolist())


def test_the_shipped_cartpole_rules_take_every_short_way() -> None:
    found = plans(load(ROOT / "rules" / "control.fz"))
    assert found is not None
    row, slow = found
    assert row.simple is not None and row.direct is not None
    assert [o.__name__ for o in slow.outputs] == ["value"]
    assert [o.__name__ for o in row.outputs] == ["constants"]


@pytest.mark.parametrize("kind", ["s_shape", "z_shape"])
def test_splines_are_the_general_formula_bit_for_bit(kind: str) -> None:
    general = scalar.SHAPED[kind]
    rng = random.Random(kind)
    checked = 0
    for _ in range(300):
        params = [
            rng.choice(SPECIAL) if rng.random() < 0.2 else round(rng.uniform(-1, 2), 2)
            for _ in range(2)
        ]
        if rng.random() < 0.8:
            params.sort()
        height = rng.choice([1.0, 0.8, 0.0])
        f = scalar.membership_function(kind, params, height)
        assert f is not None
        mid = 0.5 * (params[0] + params[1])
        xs = [rng.uniform(-1.5, 2.5) for _ in range(10)] + SPECIAL + [math.nan, mid, *params]
        for x in xs:
            got, expected = f(x), general(x, *params, height)
            assert got == expected or (got != got and expected != expected), (params, x)
            assert math.copysign(1.0, got) == math.copysign(1.0, expected) or got != got
            checked += 1
    assert checked > 5000

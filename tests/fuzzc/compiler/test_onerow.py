"""One row on Python floats (fuzzc/compiler/scalar.py, onerow.py) computes what the tensors do.

A one-row batch on the CPU with nothing needing a gradient takes the float path; a batch of
more rows takes the stacked plan, so comparing row-by-row calls with one batched call compares
the two on the same module.
"""

from __future__ import annotations

import math
import random
import warnings
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.compiler import membership, norms, scalar
from fuzzc.compiler.compile import compile_system
from fuzzc.interop import fll, load
from fuzzc.terms import TERM_KINDS

from .test_inference import TSK, random_system
from .test_stacked import points

REFERENCE = Path(__file__).resolve().parents[3].parent / "shared" / "reference" / "fuzzylite"
ROOT = Path(__file__).resolve().parents[3]


def rows_and_batch(module, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with torch.no_grad():
            module.reset()
            one = torch.cat([module(x[i : i + 1]) for i in range(x.shape[0])])
            module.reset()
            batch = module(x)
    return one, batch


def close(a: float, b: float, tolerance: float) -> bool:
    return a == b or (a != a and b != b) or abs(a - b) <= tolerance * max(abs(b), 1.0)


@pytest.mark.skipif(not REFERENCE.is_dir(), reason=f"reference data not found at {REFERENCE}")
def test_one_row_equals_the_batch_on_every_reference_system() -> None:
    float_path = 0
    for path in sorted(REFERENCE.rglob("*.fll")):
        system = load(path)
        module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
        if module.stacked is not None:
            float_path += module._prepared()[1] is not None
        one, batch = rows_and_batch(module, points(system, 60))
        torch.testing.assert_close(
            one, batch, rtol=1e-12, atol=1e-12, equal_nan=True, msg=str(path)
        )
    assert float_path >= 50  # all but chained systems, function terms and unsorted discretes


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)
@given(system=random_system(), seed=st.integers(0, 2**16))
def test_one_row_equals_the_batch_on_random_systems(system: ir.FuzzySystem, seed: int) -> None:
    module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    one, batch = rows_and_batch(module, points(system, 12, seed))
    torch.testing.assert_close(one, batch, rtol=1e-12, atol=1e-12, equal_nan=True)


def test_lock_previous_carries_from_row_to_row() -> None:
    text = TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none").replace(
        "  default: 0.25\n", "  default: nan\n  lock-previous: true\n"
    )
    text = text.replace("term: curve Function a * a + sin(x)", "term: curve Constant 0.9")
    module = compile_system(fll.read(text), "exact", torch.float64, nan_policy="propagate")
    assert module._prepared()[1] is not None
    x = torch.tensor([[0.3], [math.nan], [0.9], [math.nan]], dtype=torch.float64)
    one, batch = rows_and_batch(module, x)
    torch.testing.assert_close(one, batch, rtol=0, atol=0, equal_nan=True)
    assert one[1, 0].item() == one[0, 0].item()  # the NaN row took the previous value


def test_nan_rows_take_the_default_and_the_warning_names_the_caller() -> None:
    module = compile_system(load(ROOT / "rules" / "tipper.fz"), "exact", torch.float64)
    with pytest.warns(RuntimeWarning, match="1 input row") as record, torch.no_grad():
        y = module(torch.tensor([[math.nan, 5.0]], dtype=torch.float64))
    assert y.tolist() == [[15.0]]  # tipper.fz's declared default
    assert record[0].filename == __file__


def test_float32_modules_give_the_float64_result_rounded() -> None:
    system = load(ROOT / "rules" / "tipper.fz")
    single = compile_system(system, "exact", torch.float32)
    double = compile_system(system, "exact", torch.float64)
    x = torch.tensor([[7.0, 8.0]])
    with torch.no_grad():
        got = single(x)
        expected = double(x.double())
    assert got.dtype == torch.float32
    assert got.item() == pytest.approx(expected.item(), rel=1e-6)
    assert got.item() == pytest.approx(20.3445, abs=5e-4)  # fuzzylite's 1000 midpoints


def test_gradients_skip_the_float_path() -> None:
    from dataclasses import replace

    system = fll.read(TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none"))
    module = compile_system(replace(system, learn=ir.Learn()), "exact", torch.float64)
    y = module(torch.tensor([[0.4]], dtype=torch.float64))
    assert y.requires_grad


# ------------------------------------------------------------------ the float formulas alone

SPECIAL = [0.0, 1.0, -1.0, 0.5, 2.0, math.inf, -math.inf]


@pytest.mark.parametrize("kind", sorted(scalar.SHAPED))
def test_membership_functions_match_the_tensor_ones(kind: str) -> None:
    count = len(TERM_KINDS[kind].params) if kind != "discrete" else 6
    rng = random.Random(kind)
    checked = 0
    for _ in range(150):
        params = [
            rng.choice(SPECIAL) if rng.random() < 0.15 else round(rng.uniform(-1, 2), 2)
            for _ in range(count)
        ]
        if kind == "discrete":
            params[0::2] = sorted(params[0::2])
        elif rng.random() < 0.7:
            params.sort()
        height = rng.choice([1.0, 0.8])
        f = scalar.membership_function(kind, params, height)
        assert f is not None
        xs = [rng.uniform(-1.5, 2.5) for _ in range(10)] + SPECIAL + [math.nan] + params
        tensors = [torch.tensor(p, dtype=torch.float64) for p in params]
        expected = membership.membership(
            kind,
            torch.tensor(xs, dtype=torch.float64),
            tensors,
            torch.tensor(height, dtype=torch.float64),
        ).tolist()
        for x, e in zip(xs, expected, strict=True):
            got = f(x)
            # exp, log and sqrt of the C library and of torch may differ by an ulp, which a
            # difference of sigmoids amplifies to ~1e-16 absolute
            assert close(got, e, 1e-15), (kind, params, height, x, got, e)
            checked += 1
    assert checked > 1000


VALUES = [0.0, 1.0, 0.3, 0.7, 1.5, -0.2, 2.0, 0.5, math.nan, math.inf]


@pytest.mark.parametrize(
    ("table", "tensors"), [(scalar.TNORMS, norms.TNORMS), (scalar.SNORMS, norms.SNORMS)]
)
def test_norms_match_the_tensor_ones(table, tensors) -> None:  # type: ignore[no-untyped-def]
    assert set(table) == set(tensors)
    for name, f in table.items():
        for a in VALUES:
            for b in VALUES:
                t = tensors[name](
                    torch.tensor(a, dtype=torch.float64), torch.tensor(b, dtype=torch.float64)
                )
                assert close(f(a, b), t.item(), 0.0), (name, a, b)


def test_hedges_and_tsukamoto_inverses_match_the_tensor_ones() -> None:
    assert set(scalar.HEDGES) == set(norms.HEDGES)
    for name, f in scalar.HEDGES.items():
        for v in VALUES:
            # torch's sqrt is not always correctly rounded (sqrt(0.5) is one ulp low there)
            assert close(
                f(v), norms.HEDGES[name](torch.tensor(v, dtype=torch.float64)).item(), 1e-15
            )
    rng = random.Random(0)
    for kind in sorted(membership.MONOTONIC):
        for _ in range(100):
            params = [round(rng.uniform(-1, 2), 2) for _ in range(2)]
            height = rng.choice([1.0, 0.8])
            for y in [rng.uniform(0, 1) for _ in range(4)] + [0.0, 1.0, 0.5, math.nan]:
                expected = membership.tsukamoto(
                    kind,
                    torch.tensor(y, dtype=torch.float64),
                    [torch.tensor(p, dtype=torch.float64) for p in params],
                    torch.tensor(height, dtype=torch.float64),
                ).item()
                got = scalar.tsukamoto(kind, y, params, height)
                assert got is not None and close(got, expected, 1e-14), (kind, params, y)


def test_ieee_results_where_python_would_raise() -> None:
    assert scalar.div(1.0, 0.0) == math.inf and scalar.div(-1.0, 0.0) == -math.inf
    assert math.isnan(scalar.div(0.0, 0.0)) and scalar.div(1.0, -0.0) == -math.inf
    assert scalar.exp(1000.0) == math.inf and math.isnan(scalar.sqrt(-1.0))
    assert scalar.power(0.0, -1.0) == math.inf and scalar.power(1e300, 2.0) == math.inf
    assert math.isnan(scalar.minimum(math.nan, 1.0)) and math.isnan(scalar.maximum(1.0, math.nan))
    assert math.isnan(scalar.clamp(math.nan, 0.0, 1.0)) and scalar.clamp(2.0, 0.0, 1.0) == 1.0


# ------------------------------------------------------------------------------ smooth mode


def smooth_modules(dtype: torch.dtype):  # type: ignore[no-untyped-def]
    from fuzzc.errors import FuzzcError

    files = sorted(REFERENCE.rglob("*.fll")) + sorted((ROOT / "rules").glob("*.fz"))
    for path in files:
        system = load(path)
        try:
            yield path, system, compile_system(system, "smooth", dtype)
        except FuzzcError:  # chained systems: smooth mode refuses them
            continue


@pytest.mark.skipif(not REFERENCE.is_dir(), reason=f"reference data not found at {REFERENCE}")
def test_smooth_one_row_equals_the_batch() -> None:
    float_path = 0
    for path, system, module in smooth_modules(torch.float64):
        float_path += module._prepared()[1] is not None
        one, batch = rows_and_batch(module, points(system, 40))
        torch.testing.assert_close(
            one, batch, rtol=1e-12, atol=1e-12, equal_nan=True, msg=str(path)
        )
    assert float_path >= 60  # all but function terms


def test_smooth_one_row_in_float32_is_the_float64_result_rounded() -> None:
    for name in ("nav.fz", "tipper.fz", "control.fz"):
        system = load(ROOT / "rules" / name)
        module = compile_system(system, "smooth")  # float32, the default
        one, batch = rows_and_batch(module, points(system, 30)[3:].float())
        assert one.dtype == torch.float32
        torch.testing.assert_close(one, batch, rtol=1e-5, atol=1e-5)


def test_smooth_nan_warning_names_the_caller_on_both_paths() -> None:
    module = compile_system(load(ROOT / "rules" / "tipper.fz"), "smooth", torch.float64)
    for x in ([[math.nan, 5.0]], [[math.nan, 5.0], [1.0, 2.0]]):
        with pytest.warns(RuntimeWarning, match="1 input row") as record, torch.no_grad():
            y = module(torch.tensor(x, dtype=torch.float64))
        assert y[0].tolist() == [15.0]
        assert record[0].filename == __file__


def test_smooth_gradients_skip_the_float_path() -> None:
    from dataclasses import replace

    system = load(ROOT / "rules" / "tipper.fz")
    module = compile_system(replace(system, learn=ir.Learn()), "smooth", torch.float64)
    y = module(torch.tensor([[3.0, 4.0]], dtype=torch.float64))
    assert y.requires_grad


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)
@given(system=random_system(), seed=st.integers(0, 2**16))
def test_smooth_one_row_equals_the_batch_on_random_systems(
    system: ir.FuzzySystem, seed: int
) -> None:
    module = compile_system(system, "smooth", torch.float64)
    one, batch = rows_and_batch(module, points(system, 12, seed))
    torch.testing.assert_close(one, batch, rtol=1e-12, atol=1e-12, equal_nan=True)

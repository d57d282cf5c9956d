"""The stacked plan (fuzzc/compiler/stacked.py) computes what ExactInference computes.

A module evaluates through the stacked plan when nothing needs a gradient and no trace is asked
for; `module(x, trace=True)` always takes the term-by-term engine, so comparing the two calls
compares the two engines on the same parameters.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.compiler.compile import compile_system
from fuzzc.interop import fll, load

from .test_inference import BASE, TSK, random_system

REFERENCE = Path(__file__).resolve().parents[3].parent / "shared" / "reference" / "fuzzylite"


def both(module, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # type: ignore[no-untyped-def]
    """(stacked, term by term) outputs of the module on x, each from a fresh lock-previous."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        module.reset()
        with torch.no_grad():
            fast = module(x)
        module.reset()
        slow, _ = module(x, trace=True)
    return fast, slow.detach()


def points(system: ir.FuzzySystem, n: int, seed: int = 0) -> torch.Tensor:
    generator = np.random.default_rng(seed)
    lo = np.array([v.minimum for v in system.inputs])
    hi = np.array([v.maximum for v in system.inputs])
    span = np.where(np.isfinite(hi - lo), hi - lo, 2.0)
    lo = np.where(np.isfinite(lo), lo, -1.0)
    x = lo - 0.1 * span + 1.2 * span * generator.random((n, len(system.inputs)))
    x[:3, 0] = [math.nan, math.inf, -math.inf]  # fuzzylite's behaviour at the edges too
    return torch.tensor(x, dtype=torch.float64)


def reference_files() -> list[Path]:
    return sorted(REFERENCE.rglob("*.fll")) if REFERENCE.is_dir() else []


@pytest.mark.skipif(not REFERENCE.is_dir(), reason=f"reference data not found at {REFERENCE}")
def test_stacked_plan_equals_the_engine_on_every_reference_system() -> None:
    stacked = 0
    for path in reference_files():
        system = load(path)
        module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
        stacked += module.stacked is not None
        x = points(system, 700)
        for rows in (x, x[3:]):  # with NaN and infinite inputs, and all finite (fewer checks)
            fast, slow = both(module, rows)
            torch.testing.assert_close(
                fast, slow, rtol=1e-13, atol=1e-13, equal_nan=True, msg=str(path)
            )
    # the chained systems (outputs read by rules or formulas) keep the term-by-term engine
    assert stacked == 57


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)
@given(system=random_system(), seed=st.integers(0, 2**16))
def test_stacked_plan_equals_the_engine_on_random_systems(
    system: ir.FuzzySystem, seed: int
) -> None:
    module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    x = points(system, 64, seed)
    for rows in (x, x[3:]):
        fast, slow = both(module, rows)
        torch.testing.assert_close(fast, slow, rtol=1e-12, atol=1e-12, equal_nan=True)


@pytest.mark.parametrize("aggregation", ["none", "Maximum", "AlgebraicSum"])
def test_takagi_sugeno_tsukamoto_functions_and_hedged_conclusions(aggregation: str) -> None:
    text = TSK.format(defuzzifier="WeightedSum TakagiSugeno", aggregation=aggregation)
    text = text.replace("then y is flat and z is up", "then y is very flat and z is up")
    module = compile_system(fll.read(text), "exact", torch.float64, nan_policy="propagate")
    assert module.stacked is not None
    x = torch.linspace(-0.2, 1.2, 57, dtype=torch.float64)[:, None]
    fast, slow = both(module, x)
    torch.testing.assert_close(fast, slow, rtol=1e-13, atol=1e-13, equal_nan=True)


def test_large_batches_go_in_row_blocks_with_the_same_values() -> None:
    text = BASE.format(
        aggregation="Maximum",
        defuzzifier="Centroid 100",
        conjunction="Minimum",
        disjunction="Maximum",
        implication="Minimum",
        activation="General",
    )
    module = compile_system(fll.read(text), "exact", torch.float64)
    x = torch.rand(20_000, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    fast, slow = both(module, x)
    torch.testing.assert_close(fast, slow, rtol=1e-13, atol=1e-13)


def test_the_cached_plan_follows_parameter_changes() -> None:
    system = fll.read(TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none"))
    module = compile_system(system, "exact", torch.float64)
    x = torch.linspace(0, 1, 11, dtype=torch.float64)[:, None]
    with torch.no_grad():
        before = module(x).clone()
        state = module.state_dict()
        key = next(k for k in state if k.endswith("flat.value"))
        state[key] = torch.tensor(0.7, dtype=torch.float64)
        module.load_state_dict(state)  # copies in place: the buffer's version moves on
        after = module(x)
    assert not torch.equal(before, after)
    fast, slow = both(module, x)
    torch.testing.assert_close(fast, slow, rtol=0, atol=0, equal_nan=True)
    single = module.float()  # new buffers: the plan is rebuilt in float32
    with torch.no_grad():
        y = single(x.float())
    assert y.dtype == torch.float32
    torch.testing.assert_close(y.double(), slow, rtol=1e-5, atol=1e-5, equal_nan=True)


def test_gradients_take_the_engine_and_still_flow() -> None:
    system = fll.read(TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none"))
    module = compile_system(replace(system, learn=ir.Learn()), "exact", torch.float64)
    assert sum(p.numel() for p in module.parameters()) > 0
    x = torch.linspace(0.05, 0.95, 5, dtype=torch.float64)[:, None]
    y = module(x)
    assert y.requires_grad
    y[:, 0].sum().backward()
    grads = [p.grad for p in module.parameters()]
    assert any(g is not None and bool((g != 0).any()) for g in grads)
    with torch.no_grad():  # and without gradients, the stacked plan gives the same values
        torch.testing.assert_close(module(x), y.detach(), rtol=1e-13, atol=1e-13)


def test_lock_previous_is_carried_across_calls_and_row_blocks() -> None:
    text = TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none").replace(
        "  default: 0.25\n", "  default: nan\n  lock-previous: true\n"
    )
    system = fll.read(text)
    fast_module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    slow_module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    assert fast_module.stacked is not None
    x = torch.tensor([[0.3], [math.nan], [0.9], [math.nan]], dtype=torch.float64)
    for chunk in (x[:2], x[2:], x):
        with torch.no_grad():
            fast = fast_module(chunk)
        slow, _ = slow_module(chunk, trace=True)
        torch.testing.assert_close(fast, slow.detach(), rtol=0, atol=0, equal_nan=True)
    torch.testing.assert_close(
        fast_module.previous_outputs, slow_module.previous_outputs, equal_nan=True
    )


@pytest.mark.parametrize(
    "kind",
    [
        "triangle",
        "trapezoid",
        "gaussian",
        "ramp",
        "sigmoid",
        "bell",
        "s_shape",
        "z_shape",
        "pi_shape",
    ],
)
def test_fused_memberships_are_fuzzylites_bit_for_bit(kind: str) -> None:
    from fuzzc.compiler.membership import membership
    from fuzzc.compiler.stacked import _fusable, _fused, _fused_parameters
    from fuzzc.terms import TERM_KINDS

    generator = np.random.default_rng(len(kind))
    count = len(TERM_KINDS[kind].params)
    checked = 0
    forms: set[str] = set()
    for _ in range(200):
        params = np.round(generator.uniform(-1, 2, count), int(generator.integers(1, 4))).tolist()
        if kind in ("triangle", "trapezoid", "s_shape", "z_shape", "pi_shape"):
            params.sort()
            if kind in ("triangle", "trapezoid") and generator.random() < 0.4:  # vertical sides
                side = int(generator.integers(0, 2))
                params[side * (count - 2) + 1 - side] = params[side * (count - 2) + side]
        form = _fusable(kind, params)
        if not form:
            continue
        forms.add(form)
        x = torch.tensor(
            [*generator.uniform(-1.5, 2.5, 40), *params, math.nan, math.inf, -math.inf],
            dtype=torch.float64,
        )[None]
        form, columns = _fused_parameters(kind, [(p,) for p in params], form)
        height = float(generator.choice([1.0, 0.7]))
        fused = _fused(
            kind,
            form,
            x,
            [torch.tensor(c, dtype=torch.float64)[:, None] for c in columns],
            torch.tensor([[height]], dtype=torch.float64) if height != 1.0 else None,
        )
        tensors = [torch.tensor(p, dtype=torch.float64) for p in params]
        expected = membership(kind, x, tensors, torch.tensor(height, dtype=torch.float64))
        assert torch.equal(torch.isnan(fused), torch.isnan(expected)), (kind, params)
        same = (fused == expected) | torch.isnan(expected)
        assert bool(same.all()), (kind, params, x[~same], fused[~same], expected[~same])
        checked += 1
    assert checked > 100
    if kind in ("triangle", "trapezoid"):
        assert forms == {"fused", "fused_left", "fused_right"}


@pytest.mark.parametrize("resolution", [1000, 37])
def test_level_set_centroid_of_overlapping_terms_equals_the_grid(resolution: int) -> None:
    from fuzzc.compiler.inference import PreparedIntegral

    text = BASE.format(
        aggregation="Maximum",
        defuzzifier=f"Centroid {resolution}",
        conjunction="AlgebraicProduct",
        disjunction="Maximum",
        implication="Minimum",
        activation="General",
    )
    module = compile_system(fll.read(text), "exact", torch.float64)
    generator = torch.Generator().manual_seed(3)
    x = torch.cat([torch.rand(3000, 2, generator=generator, dtype=torch.float64),
                   torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.5, 0.5], [0.2, 0.9]],
                                dtype=torch.float64)])  # fmt: skip
    fast, slow = both(module, x)
    (integral,) = module._prepared()[0].outputs
    assert isinstance(integral, PreparedIntegral) and integral.levels is not None
    torch.testing.assert_close(fast, slow, rtol=1e-12, atol=1e-12)


def test_sorted_lookup_is_searchsorted() -> None:
    from fuzzc.compiler.inference import SortedLookup

    generator = torch.Generator().manual_seed(5)
    cases = [
        torch.sort(torch.rand(333, generator=generator, dtype=torch.float64)).values,
        torch.linspace(0, 1, 500, dtype=torch.float64).repeat_interleave(3),  # ties
        torch.sort(torch.rand(200, generator=generator, dtype=torch.float64) ** 8).values,
        torch.tensor([0.0] * 50 + [0.5] * 50 + [1.0] * 50, dtype=torch.float64),  # plateaus
        torch.sort(torch.rand(64, generator=generator)).values,  # float32
    ]
    used = 0
    for values in cases:
        lookup = SortedLookup(values)
        used += lookup.buckets is not None
        queries = torch.cat(
            [
                torch.rand(5000, generator=generator, dtype=torch.float64) * 1.2 - 0.1,
                values.double(),
                values.double().nextafter(torch.tensor(2.0, dtype=torch.float64)),
                values.double().nextafter(torch.tensor(-2.0, dtype=torch.float64)),
                torch.tensor([0.0, 1.0, -1.0, 2.0, math.inf, -math.inf], dtype=torch.float64),
            ]
        ).to(values.dtype)
        expected = torch.searchsorted(values, queries, side="left")
        assert torch.equal(lookup(queries), expected)
    assert used >= 3  # the crowded ones fall back to searchsorted itself


ROW_DEPENDENT = """\
Engine: row_dependent
InputVariable: a
  range: 0 1
  term: low Triangle 0 0 1
  term: high Triangle 0 1 1
OutputVariable: y
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  default: nan
  term: f Function a * x
  term: g Linear 0.5 0.1
RuleBlock: rules
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if a is low then y is f
  rule: if a is high then y is g
"""


def test_output_terms_that_read_inputs_integrate_row_by_row() -> None:
    # A function of an input (or a linear term) on the output grid differs from row to row: the
    # stacked plan leaves such systems to the engine, whose no-gradient integral takes each row
    # block's own memberships (3000 rows: many blocks), as the differentiable path does.
    system = fll.read(ROW_DEPENDENT)
    assert compile_system(system, "exact", torch.float64).stacked is None
    module = compile_system(replace(system, learn=ir.Learn()), "exact", torch.float64)
    x = torch.rand(3000, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        fast = module(x)
    dense = module(x)
    assert dense.requires_grad
    torch.testing.assert_close(fast, dense.detach(), rtol=1e-12, atol=1e-12)
    assert bool(torch.isfinite(fast).all())


NOTHING_ACTIVATES = """\
Engine: idle
InputVariable: a
  range: 0 1
  term: low Triangle 0 0 1
OutputVariable: y
  range: 0 1
  aggregation: none
  defuzzifier: Centroid 100
  default: nan
  term: t Triangle 0 0.5 1
OutputVariable: z
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  default: nan
  term: t Triangle 0 0.5 1
RuleBlock: rules
  conjunction: Minimum
  implication: Minimum
  activation: General
  rule: if a is low then z is t
"""


def test_an_integral_output_nothing_activates_is_nan_on_every_path() -> None:
    # No aggregation is legal where no rule concludes the output; its empty set's centroid is
    # NaN in fuzzylite (it was a KeyError on the engine's paths).
    module = compile_system(fll.read(NOTHING_ACTIVATES), "exact", torch.float64)
    x = torch.tensor([[0.2], [0.7]], dtype=torch.float64)
    with torch.no_grad():
        stacked, one_row = module(x), module(x[:1])
    traced, _ = module(x, trace=True)
    for y in (stacked, one_row, traced):
        assert torch.isnan(y[:, 0]).all() and y[0, 1].item() == pytest.approx(0.5)


def test_einstein_sweep_is_the_two_division_formula_within_ulps() -> None:
    from fuzzc.compiler.inference import _einstein_in_unit_range, _einstein_sweep
    from fuzzc.compiler.norms import SNORMS, TNORMS

    g = torch.Generator().manual_seed(3)
    rows, resolution, k = 64, 200, 6
    mus = [torch.rand(1, resolution, generator=g, dtype=torch.float64) for _ in range(k)]
    mus[0][0, :20], mus[1][0, :20] = 0.0, 1.0  # memberships and degrees exactly 0 and 1 too
    degrees = [torch.rand(rows, generator=g, dtype=torch.float64) for _ in range(k)]
    degrees[2][:5], degrees[1][:5] = 0.0, 1.0  # rows :5 saturate at 1 on mus[1]'s ones
    expected = TNORMS["einstein_product"](degrees[0][:, None], mus[0])
    for d, mu in zip(degrees[1:], mus[1:], strict=True):
        expected = SNORMS["einstein_sum"](expected, TNORMS["einstein_product"](d[:, None], mu))
    y = torch.empty(rows, resolution, dtype=torch.float64)
    grid = [(2.0 - mu, 1.0 - mu, mu) for mu in mus]
    sweep = [torch.empty_like(y) for _ in range(3)]
    _einstein_sweep(y, grid, degrees, [d.neg()[:, None] for d in degrees], 0, rows, sweep)
    assert float(((y - expected).abs() / expected.clamp_min(1e-300)).max()) < 4e-15
    saturated = expected == 1.0  # S(y, 1) is exactly 1 both ways
    assert bool(saturated.any()) and bool((y[saturated] == 1.0).all())

    output = ir.OutputVariable("y", 0.0, 1.0, (), aggregation="einstein_sum")
    parts = [(mu, TNORMS["einstein_product"]) for mu in mus]
    assert _einstein_in_unit_range(output, parts, degrees, [None] * k, resolution)
    # a degree above 1 (a rule weight or height above 1): q may reach 0, the two divisions stay
    assert not _einstein_in_unit_range(output, parts, [d * 1.5 for d in degrees], [None] * k,
                                       resolution)  # fmt: skip
    assert not _einstein_in_unit_range(
        replace(output, aggregation="maximum"), parts, degrees, [None] * k, resolution
    )


CONSTANT_TSK = """\
Engine: constant_tsk
InputVariable: a
  range: 0.000 1.000
  term: low Triangle -1.000 0.000 1.000
  term: high Triangle 0.000 1.000 2.000
InputVariable: b
  range: 0.000 1.000
  term: low Gaussian 0.000 0.400
  term: high Gaussian 1.000 0.400
OutputVariable: y
  range: -100.000 100.000
  aggregation: {aggregation}
  defuzzifier: {defuzzifier} TakagiSugeno
  default: nan
  term: down Constant -70.250
  term: middle Linear 0.000 0.000 3.500
  term: up Constant 90.125
RuleBlock:
  conjunction: AlgebraicProduct
  activation: General
  rule: if a is low and b is low then y is down
  rule: if a is low and b is high then y is middle
  rule: if a is high and b is low then y is middle
  rule: if a is high and b is high then y is up
"""


@pytest.mark.parametrize(
    ("aggregation", "defuzzifier", "dense"),
    [("none", "WeightedAverage", True), ("none", "WeightedSum", True),
     ("Maximum", "WeightedAverage", False)],
)  # fmt: skip
def test_constant_consequents_by_one_matrix_product(
    aggregation: str, defuzzifier: str, dense: bool
) -> None:
    text = CONSTANT_TSK.format(aggregation=aggregation, defuzzifier=defuzzifier)
    module = compile_system(fll.read(text), "exact", torch.float64, nan_policy="propagate")
    x = torch.rand(5000, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(4))
    fast, slow = both(module, x * 1.4 - 0.2)
    prepared, _ = module._prepared()
    # the grouped "middle" sums two rules' degrees; a maximum of them is no plain sum
    assert (prepared.dense is not None) == dense
    torch.testing.assert_close(fast, slow, rtol=1e-13, atol=1e-13)
    edges, edges_slow = both(module, torch.tensor([[math.nan, 0.5], [math.inf, 0.5]]))
    torch.testing.assert_close(edges, edges_slow, equal_nan=True)  # not finite: the careful path


def test_linear_consequents_of_inputs_keep_the_grouped_sum() -> None:
    text = TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none")
    module = compile_system(fll.read(text), "exact", torch.float64)
    with torch.no_grad():
        module(torch.zeros(2, 1, dtype=torch.float64))
    assert module._prepared()[0].dense is None

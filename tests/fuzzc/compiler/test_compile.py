"""The compiled module: shapes, dtypes, parameters and their constraints, IR round trip,
artifacts, and smooth mode (agreement with exact where they coincide, no underflow)."""

from __future__ import annotations

import math
import pickle
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import pytest
import torch

from fuzzc import ir
from fuzzc.compiler.compile import (
    FuzzyModule,
    compile_system,
    count_parameters,
    load_artifact,
    save_artifact,
)
from fuzzc.errors import FuzzcError
from fuzzc.interop import fll

NAV = """\
Engine: nav
InputVariable: distance
  range: 0 10
  lock-range: true
  term: close Triangle 0 0 4
  term: moderate Gaussian 5 1.5
  term: far Trapezoid 6 8 10 10 0.9
InputVariable: heading
  range: -3 3
  lock-range: true
  term: left Sigmoid -0.5 -6
  term: ahead Bell 0 0.6 2
  term: right SShape 0.2 2
  term: wiggly Discrete -1 0 0 1 1 0
OutputVariable: speed
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 200
  default: 0.2
  term: slow Triangle 0 0 0.5
  term: fast Triangle 0.5 1 1
OutputVariable: turn
  range: -1 1
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: 0
  term: left Constant -0.5
  term: straight Constant 0
  term: right Linear 0.1 -0.4 0
RuleBlock: cruise
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if distance is far and heading is ahead then speed is fast
  rule: if distance is very close or heading is not ahead then speed is slow and turn is straight
  rule: if distance is somewhat moderate and heading is extremely left then turn is left with 0.8
  rule: if heading is right or heading is wiggly then turn is right
"""


@pytest.fixture
def nav() -> ir.FuzzySystem:
    return fll.read(NAV, "nav.fll")


def learnable(system: ir.FuzzySystem) -> ir.FuzzySystem:
    return replace(system, learn=ir.Learn())


def points(n: int = 64, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.stack([torch.rand(n, generator=g) * 10, torch.rand(n, generator=g) * 6 - 3], 1)


def test_shapes_and_dtypes(nav: ir.FuzzySystem) -> None:
    for dtype in (torch.float32, torch.float64):
        module = compile_system(nav, "exact", dtype)
        y = module(points())
        assert y.shape == (64, 2) and y.dtype == dtype
        assert torch.isfinite(y).all()
    assert module.input_names == ("distance", "heading")
    assert module.output_names == ("speed", "turn")
    with pytest.raises(FuzzcError, match=r"shape \(N, 2\)"):
        module(torch.zeros(3, 3))


def test_a_fixed_system_has_buffers_only_and_round_trips(nav: ir.FuzzySystem) -> None:
    module = compile_system(nav)
    assert list(module.parameters()) == []
    assert module.to_ir() == nav
    learn, fixed = count_parameters(module)
    assert learn == 0 and fixed > 0


@pytest.mark.parametrize("layout", ["named", "packed"])
def test_parameter_names_read_like_the_system(nav: ir.FuzzySystem, layout: str) -> None:
    module = compile_system(learnable(nav), layout=layout)
    names = module.learnable_names()
    assert "inputs.distance.close.a" in names
    assert "inputs.heading.ahead.width" in names
    assert "outputs.turn.right.distance" in names  # linear: one coefficient per input
    assert "inputs.heading.wiggly.x1" in names
    assert "rules.cruise.2.weight" in names
    assert all(p.requires_grad for p in module.parameters())
    if layout == "named":  # one tensor under each name
        assert names == [name for name, _ in module.named_parameters()]
    else:  # every learnable scalar has exactly one name
        assert len(names) == sum(p.numel() for p in module.parameters())
    assert set(module.named_stored()) >= set(names)


def test_packed_is_the_default_and_named_access_reads_the_packed_tensors(
    nav: ir.FuzzySystem,
) -> None:
    module = compile_system(learnable(nav), "smooth", torch.float64)
    assert module.layout == "packed"
    named = compile_system(learnable(nav), "smooth", torch.float64, layout="named")
    # 12 groups: a shoulder's tied knots map unlike a triangle's three free ones (slow and fast
    # tie different knots), so they pack apart.
    assert (len(list(module.parameters())), len(list(named.parameters()))) == (12, 37)
    mean = module.stored("inputs.distance.moderate.mean")
    assert mean.item() == named.stored("inputs.distance.moderate.mean").item()
    # a view: writing through it under no_grad moves the term (and the cached plans follow)
    x = points().double()
    before = module(x)
    with torch.no_grad():
        mean += 0.5
    moved = module.term_parameters()[("distance", "moderate")][0].item()
    assert moved != pytest.approx(named.term_parameters()[("distance", "moderate")][0].item())
    assert not torch.allclose(module(x), before)
    with pytest.raises(
        FuzzcError, match="no stored parameter named 'inputs.distance.moderat.mean'"
    ):
        module.stored("inputs.distance.moderat.mean")


def test_every_learnable_parameter_gets_a_gradient(nav: ir.FuzzySystem) -> None:
    module = compile_system(learnable(nav), "exact", torch.float64)
    module(points(256).double()).sum().backward()
    missing = [n for n, p in module.named_parameters() if p.grad is None]
    assert missing == []
    moving = [n for n, p in module.named_parameters() if p.grad.abs().sum() > 0]
    assert len(moving) > 0.7 * len(list(module.parameters()))


def test_fixed_parts_stay_buffers(nav: ir.FuzzySystem) -> None:
    distance = nav.inputs[0]
    fixed_far = replace(distance.terms[2], learn=ir.Learn(enabled=False))
    system = replace(
        learnable(nav),
        inputs=(replace(distance, terms=(*distance.terms[:2], fixed_far)), nav.inputs[1]),
    )
    module = compile_system(system)
    names = {n for n, _ in module.named_parameters()}
    assert "inputs.distance.far.a" not in names
    assert "inputs.distance.far.a" in module.state_dict()


def test_constraints_hold_under_arbitrary_updates(nav: ir.FuzzySystem) -> None:
    module = compile_system(learnable(nav), "exact", torch.float64)
    torch.manual_seed(1)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn_like(p) * 5)
    values = module.term_parameters()
    a, b, c = values[("distance", "close")].tolist()
    assert a <= b <= c
    assert values[("distance", "moderate")][1] > 0  # sigma
    assert values[("heading", "ahead")][1] > 0  # bell width
    xs = values[("heading", "wiggly")][0::2].tolist()
    assert xs == sorted(xs)
    lo, hi = -3 - 0.06, 3 + 0.06  # the universe with its 1% slack
    assert all(lo <= v <= hi for v in values[("heading", "right")].tolist())
    weights = module.rule_weights()
    assert ((weights >= 0) & (weights <= 1.01)).all()
    assert torch.isfinite(module(points().double())).all()


def test_declared_bounds_are_respected(nav: ir.FuzzySystem) -> None:
    distance = nav.inputs[0]
    bounded = replace(distance.terms[1], learn=ir.Learn(bounds=(4.0, 6.0)))
    system = replace(
        nav,
        inputs=(
            replace(distance, terms=(distance.terms[0], bounded, distance.terms[2])),
            nav.inputs[1],
        ),
    )
    module = compile_system(system, "exact", torch.float64)
    with torch.no_grad():
        for p in module.parameters():
            p.fill_(50.0)
    mean, sigma = module.term_parameters()[("distance", "moderate")].tolist()
    assert 4.0 <= mean <= 6.0 and sigma > 0


def test_term_parameters_are_differentiable(nav: ir.FuzzySystem) -> None:
    # close is triangle(0, 0, 4): a and b are tied (see the next test), c - b is a real gap.
    module = compile_system(learnable(nav), layout="named")
    values = module.term_parameters()
    (values[("distance", "close")][2] - values[("distance", "close")][1]).backward()
    raw = dict(module.named_parameters())["inputs.distance.close.c"]
    packed = compile_system(learnable(nav))
    values = packed.term_parameters()
    (values[("distance", "close")][2] - values[("distance", "close")][1]).backward()
    assert torch.allclose(packed.named_grads()["inputs.distance.close.c"], raw.grad)
    # The same derivative by central differences of the raw parameter.
    h = 1e-3
    with torch.no_grad():
        raw += h
        up = module.term_parameters()[("distance", "close")]
        raw -= 2 * h
        down = module.term_parameters()[("distance", "close")]
        raw += h
    difference = float(((up[2] - up[1]) - (down[2] - down[1])) / (2 * h))
    assert raw.grad.item() == pytest.approx(difference, rel=1e-3)
    assert raw.grad.item() > 0.0  # c's raw parameter moves c, and with it the gap c - b


def test_coinciding_knots_stay_tied_and_exact(nav: ir.FuzzySystem) -> None:
    """A learnable shoulder triangle(0, 0, 4) starts as written (no gap opened at compile), its
    tied gap has no gradient, finite gradients everywhere, and it stays a shoulder when moved."""
    module = compile_system(learnable(nav), "exact", torch.float64, layout="named")
    assert module.term_parameters()[("distance", "close")].tolist() == [0.0, 0.0, 4.0]
    assert module.term_parameters()[("speed", "fast")].tolist() == [0.5, 1.0, 1.0]
    module(points(256).double()).sum().backward()
    grads = dict(module.named_parameters())
    assert grads["inputs.distance.close.b"].grad.item() == 0.0  # the tied gap: never read
    assert grads["inputs.distance.close.a"].grad.item() != 0.0
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in module.parameters())
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.3)
    a, b, c = module.term_parameters()[("distance", "close")].tolist()
    assert a == b < c and a != 0.0


def test_to_ir_carries_learned_values(nav: ir.FuzzySystem) -> None:
    module = compile_system(learnable(nav), "exact", torch.float64)
    optimizer = torch.optim.SGD(module.parameters(), lr=0.5)
    for _ in range(3):
        optimizer.zero_grad()
        module(points().double()).pow(2).sum().backward()
        optimizer.step()
    learned = module.to_ir()
    assert [t.name for t in learned.inputs[0].terms] == [t.name for t in nav.inputs[0].terms]
    assert learned.inputs[0].terms[1].params != nav.inputs[0].terms[1].params
    again = compile_system(replace(learned, learn=None), "exact", torch.float64)
    x = points().double()
    assert torch.allclose(again(x), module(x), atol=1e-12)


def test_module_moves_between_dtypes(nav: ir.FuzzySystem) -> None:
    module = compile_system(learnable(nav))
    single = module(points())
    y = module.to(torch.float64)(points())
    assert single.dtype == torch.float32 and y.dtype == torch.float64
    torch.testing.assert_close(y.float(), single, rtol=1e-5, atol=1e-5)  # the same function


def test_artifact_round_trip(nav: ir.FuzzySystem, tmp_path: Path) -> None:
    module = compile_system(learnable(nav), "exact", torch.float64)
    with torch.no_grad():
        next(module.parameters()).add_(0.3)
    path = tmp_path / "nav.pt"
    save_artifact(module, path)
    data = torch.load(path, weights_only=True)
    assert data["format"] == "fuzzc-module" and data["version"] == 1 and data["mode"] == "exact"
    loaded = load_artifact(path)
    x = points().double()
    assert torch.equal(loaded(x), module(x))


@dataclass
class Payload:
    """Anything that is not plain data: torch.load(weights_only=True) refuses it."""

    code: str = "print('hello')"


def test_artifact_with_pickled_code_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "evil.pt"
    with path.open("wb") as handle:
        pickle.dump({"format": "fuzzc-module", "payload": Payload()}, handle)
    with pytest.raises(FuzzcError, match="pickled code"):
        load_artifact(path)
    (tmp_path / "other.pt").write_bytes(b"not torch at all")
    with pytest.raises(FuzzcError):
        load_artifact(tmp_path / "other.pt")


def test_lock_previous_state_is_a_buffer(nav: ir.FuzzySystem) -> None:
    module = compile_system(nav)
    assert "previous_outputs" in dict(module.named_buffers())
    assert "previous_outputs" not in module.state_dict()


# ------------------------------------------------------------------------------- smooth mode

PRODUCT_TSK = """\
Engine: tsk
InputVariable: a
  range: 0 1
  lock-range: true
  term: low Gaussian 0.2 {sigma}
  term: high Gaussian 0.8 {sigma}
InputVariable: b
  range: 0 1
  lock-range: true
  term: low Bell 0.2 0.3 2
  term: high Sigmoid 0.6 9
OutputVariable: y
  range: -5 5
  aggregation: none
  defuzzifier: WeightedAverage TakagiSugeno
  default: 0
  term: c Constant 0.5
  term: l Linear 1 -2 0.3
  term: m Linear -1 1 0
RuleBlock: rules
  conjunction: AlgebraicProduct
  implication: none
  activation: General
  rule: if a is low and b is low then y is c
  rule: if a is high and b is very high then y is l with 0.7
  rule: if a is somewhat low and b is high then y is m
  rule: if a is high and b is low then y is m with 0.4
"""


def test_smooth_equals_exact_for_a_product_tsk_system() -> None:
    system = fll.read(PRODUCT_TSK.format(sigma=0.2))
    x = torch.rand(200, 2, dtype=torch.float64)
    exact = compile_system(system, "exact", torch.float64)(x)
    smooth = compile_system(system, "smooth", torch.float64)(x)
    assert torch.allclose(exact, smooth, atol=1e-12)


def test_smooth_mamdani_is_the_sum_product_centroid() -> None:
    text = NAV.replace("Minimum", "AlgebraicProduct").replace("Maximum", "UnboundedSum")
    text = text.replace("disjunction: UnboundedSum", "disjunction: AlgebraicSum")
    system = fll.read(text)
    x = points().double()
    exact = compile_system(system, "exact", torch.float64)(x)[:, 0]
    smooth = compile_system(system, "smooth", torch.float64)(x)[:, 0]
    assert torch.allclose(exact, smooth, atol=1e-9)


def test_smooth_does_not_underflow_with_narrow_sets() -> None:
    system = fll.read(PRODUCT_TSK.format(sigma=0.01))
    x = torch.rand(4096, 2)  # float32: the product of two narrow gaussians underflows to 0
    y, trace = compile_system(system, "smooth", torch.float32)(x, trace=True)
    assert not trace.fell_back.any()
    assert torch.isfinite(y).all()
    # The same system in exact mode (plain product, float32) fires no rule on many rows.
    _, naive = compile_system(system, "exact", torch.float32)(x, trace=True)
    assert naive.fell_back.float().mean() > 0.25


def test_smooth_rows_where_nothing_fires_take_the_default() -> None:
    text = PRODUCT_TSK.format(sigma=0.1).replace("Gaussian 0.2 0.1", "Triangle 0 0.2 0.4")
    text = text.replace("Gaussian 0.8 0.1", "Triangle 0.6 0.8 1")
    system = fll.read(text)
    y, trace = compile_system(system, "smooth")(torch.tensor([[0.5, 0.5], [0.2, 0.2]]), trace=True)
    assert y[0, 0].item() == 0.0 and trace.fell_back[0, 0]
    assert not trace.fell_back[1, 0]


def test_smooth_or_and_not_take_the_slow_path_correctly() -> None:
    text = PRODUCT_TSK.format(sigma=0.2).replace(
        "if a is high and b is low then y is m with 0.4",
        "if a is high or b is not low then y is m with 0.4",
    )
    system = fll.read(
        text.replace(
            "conjunction: AlgebraicProduct",
            "conjunction: AlgebraicProduct\n  disjunction: AlgebraicSum",
        )
    )
    x = torch.rand(100, 2, dtype=torch.float64)
    exact = compile_system(system, "exact", torch.float64)(x)
    smooth = compile_system(system, "smooth", torch.float64)(x)
    assert torch.allclose(exact, smooth, atol=1e-12)


def test_smooth_gradients_and_trace(nav: ir.FuzzySystem) -> None:
    module = compile_system(learnable(nav), "smooth")
    y, trace = module(points(), trace=True)
    y.sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in module.parameters())
    assert trace.firing.shape == (64, 4)
    assert set(trace.memberships) == {"distance", "heading"}


def gradient_errors(module: FuzzyModule, x: torch.Tensor) -> dict[str, tuple[float, float]]:
    """(autograd, central difference) of sum(module(x)) for every learnable value that
    disagrees, each reached by its per-term name (a view into a packed tensor, or the tensor)."""
    module.zero_grad()
    module(x).sum().backward()
    h = 1e-6
    errors = {}
    stored, grads = module.named_stored(), module.named_grads()
    for name in module.learnable_names():
        value = stored[name]
        with torch.no_grad():  # in place, so the stored tensor's version counter moves
            value += h
            up = module(x).sum().item()
            value -= 2 * h
            down = module(x).sum().item()
            value += h
        analytic, numeric = grads[name].item(), (up - down) / (2 * h)
        if abs(analytic - numeric) > 1e-4 * abs(numeric) + 1e-6:
            errors[name] = (analytic, numeric)
    return errors


# Where a discrete term's y-value is 0 its membership is exactly 0 there, which smooth mode maps
# to a constant log floor (LOG_ZERO) with no gradient, although the membership moves with y.
ZERO_DISCRETE_VALUES = ("inputs.heading.wiggly.y0", "inputs.heading.wiggly.y2")


@pytest.mark.parametrize("layout", ["named", "packed"])
@pytest.mark.parametrize("mode", ["exact", "smooth"])
def test_gradients_match_finite_differences(nav: ir.FuzzySystem, mode: str, layout: str) -> None:
    module = compile_system(learnable(nav), mode, torch.float64, layout=layout)
    assert len(module.learnable_names()) > 30
    errors = gradient_errors(module, points().double())
    if mode == "smooth":
        for name in ZERO_DISCRETE_VALUES:
            errors.pop(name, None)
    assert errors == {}


@pytest.mark.xfail(strict=True, reason="smooth mode: no gradient through an exact-zero membership")
def test_smooth_gradient_reaches_a_zero_discrete_value(nav: ir.FuzzySystem) -> None:
    # Measured: wiggly.y0 gets 2.0119 from autograd against 14.5239 by central differences.
    module = compile_system(learnable(nav), "smooth", torch.float64)
    errors = gradient_errors(module, points().double())
    assert not set(ZERO_DISCRETE_VALUES) & set(errors), errors


def test_smooth_refuses_chained_outputs() -> None:
    text = NAV.replace(
        "if heading is right or heading is wiggly then turn is right",
        "if speed is fast then turn is right",
    )
    with pytest.raises(FuzzcError, match="cannot read the output 'speed'"):
        compile_system(fll.read(text), "smooth")


def test_unknown_mode(nav: ir.FuzzySystem) -> None:
    with pytest.raises(FuzzcError, match="unknown mode"):
        compile_system(nav, "fast")


def test_nan_in_smooth_mode_gives_default_and_warns(nav: ir.FuzzySystem) -> None:
    module = compile_system(nav, "smooth")
    with pytest.warns(RuntimeWarning):
        y = module(torch.tensor([[math.nan, 0.0]]))
    assert y[0].tolist() == pytest.approx([0.2, 0.0])


REFERENCE = Path(__file__).resolve().parents[3].parent / "shared" / "reference" / "fuzzylite"


@pytest.mark.skipif(not REFERENCE.is_dir(), reason=f"reference data not found at {REFERENCE}")
def test_smooth_stays_close_to_exact_on_the_reference_set() -> None:
    # Measured on all rows (docs/compiler.md): mean |smooth - exact| / output span is at most
    # 0.05 per system, median 0.0024; chained systems are refused.
    import numpy as np

    compared = refused = 0
    for path in sorted(REFERENCE.rglob("*.fll")):
        system = fll.read(path.read_text(), str(path))
        try:
            smooth = compile_system(system, "smooth", torch.float64)
        except FuzzcError:
            refused += 1
            continue
        exact = compile_system(system, "exact", torch.float64, nan_policy="propagate")
        data = np.atleast_2d(np.genfromtxt(path.with_suffix(".fld"), skip_header=1))[::32]
        x = torch.tensor(data[:, : len(system.inputs)])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ys, ye = smooth(x), exact(x)
        span = torch.tensor([max(o.maximum - o.minimum, 1e-9) for o in system.outputs])
        finite = torch.isfinite(ys) & torch.isfinite(ye)
        gap = ((ys - ye).abs() / span)[finite]
        assert gap.numel() == 0 or gap.mean() < 0.06, path.name
        compared += 1
    assert compared == 57 and refused == 4


def test_smooth_with_unit_weights_equals_exact() -> None:
    system = fll.read(
        PRODUCT_TSK.format(sigma=0.2).replace(" with 0.7", "").replace(" with 0.4", "")
    )
    assert all(rule.weight == 1.0 for _, rule in system.rules())
    x = torch.rand(50, 2, dtype=torch.float64)
    exact = compile_system(system, "exact", torch.float64)(x)
    assert torch.allclose(compile_system(system, "smooth", torch.float64)(x), exact, atol=1e-12)


def test_fixed_values_follow_load_state_dict(nav: ir.FuzzySystem) -> None:
    module = compile_system(nav, "exact", torch.float64)
    x = points().double()
    before = module(x)
    state = module.state_dict()
    state["inputs.distance.moderate.mean"] = torch.tensor(2.0, dtype=torch.float64)
    module.load_state_dict(state)
    after = module(x)
    assert not torch.allclose(before, after)
    moved = replace(
        nav.inputs[0],
        terms=(
            nav.inputs[0].terms[0],
            replace(nav.inputs[0].terms[1], params=(2.0, 1.5)),
            nav.inputs[0].terms[2],
        ),
    )
    expected = compile_system(replace(nav, inputs=(moved, nav.inputs[1])), "exact", torch.float64)(
        x
    )
    assert torch.equal(after, expected)


@pytest.mark.parametrize("mode", ["exact", "smooth"])
def test_packed_layout_computes_and_learns_like_the_named_one(
    nav: ir.FuzzySystem, mode: str, tmp_path: Path
) -> None:
    system = learnable(nav)
    named = compile_system(system, mode, torch.float64, layout="named")
    packed = compile_system(system, mode, torch.float64, layout="packed")
    names = [name for name, _ in packed.named_parameters()]
    # eleven groups of terms that map alike (a group of one under its term; slow and fast tie
    # different knots), one tensor of learned weights for the one rule block
    assert len(names) == 11 + 1, names
    assert "inputs.distance.close.packed.weight" in names and "rules.cruise.learned" in names
    x = points().double()
    assert torch.allclose(named(x), packed(x), atol=1e-12)
    named(x).pow(2).sum().backward()
    packed(x).pow(2).sum().backward()
    for key, values in named.term_parameters().items():
        assert torch.allclose(values, packed.term_parameters()[key])
    # the same gradient, wherever it is stored
    by_name = {n: p.grad for n, p in named.named_parameters()}
    grads = packed.named_grads()
    assert set(by_name) == set(packed.learnable_names())
    for name, grad in by_name.items():
        assert torch.allclose(grads[name], grad), name
    assert packed.to_ir() == named.to_ir()
    save_artifact(packed, tmp_path / "p.pt")
    assert torch.equal(load_artifact(tmp_path / "p.pt")(x), packed(x))
    # either layout's state dict loads into the other
    for source, target in ((named, packed), (packed, named)):
        fresh = compile_system(system, mode, torch.float64, layout=target.layout)
        with torch.no_grad():
            for p in source.parameters():
                p.add_(0.01)
        fresh.load_state_dict(source.state_dict())
        assert torch.allclose(fresh(x), source(x), atol=1e-12)
        assert fresh.to_ir() == source.to_ir()


def test_tsukamoto_with_a_non_monotonic_term_is_a_located_error() -> None:
    from fuzzc.errors import FuzzcError

    span = ir.Span("t.fz", 7, 5)
    system = ir.FuzzySystem(
        "t",
        inputs=(ir.InputVariable("x", 0, 1, (ir.Term("lo", "ramp", (1, 0)),)),),
        outputs=(
            ir.OutputVariable(
                "y",
                0,
                1,
                (ir.Term("peak", "triangle", (0, 0.5, 1), span=span),),
                defuzzifier=ir.Defuzzifier("weighted_average", ts_type="tsukamoto"),
                default=0.0,
            ),
        ),
        rule_blocks=(
            ir.RuleBlock(
                "r",
                (ir.Rule(ir.Proposition("x", "lo"), (ir.Proposition("y", "peak"),)),),
            ),
        ),
    )
    for mode in ("exact", "smooth"):
        with pytest.raises(FuzzcError, match="needs monotonic terms") as err:
            compile_system(system, mode=mode)
        assert err.value.span == span

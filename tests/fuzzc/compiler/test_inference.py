"""Exact inference against pyfuzzylite 8.0.6: activation methods, hedges, chaining, state, NaN,
MATLAB sampling, and hypothesis-generated random systems (the differential test)."""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.compiler.compile import compile_system, with_sampling
from fuzzc.compiler.inference import engine_type
from fuzzc.interop import fll

fl = pytest.importorskip("fuzzylite")

REFERENCE = Path(__file__).resolve().parents[3].parent / "shared" / "reference" / "fuzzylite"


def fuzzylite_outputs(system: ir.FuzzySystem, x: np.ndarray, row_by_row: bool) -> np.ndarray:
    """pyfuzzylite's outputs for the system, built through our FLL writer."""
    engine = fl.FllImporter().from_string(fll.write(system))
    engine.restart()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if not row_by_row:
            engine.input_values = x
            engine.process()
            # An output no input reaches (`any` and constants) stays a scalar: broadcast it.
            columns = [np.broadcast_to(v.value, (len(x),)) for v in engine.output_variables]
            return np.stack(columns, axis=1)
        rows = []
        for point in x:  # activation methods other than General only take scalars
            for variable, value in zip(engine.input_variables, point, strict=True):
                variable.value = value
            engine.process()
            rows.append([float(np.take(v.value, -1)) for v in engine.output_variables])
        return np.array(rows)


def ours(system: ir.FuzzySystem, x: np.ndarray) -> np.ndarray:
    module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return module(torch.tensor(x, dtype=torch.float64)).detach().numpy()


BASE = """\
Engine: test
InputVariable: a
  range: 0 1
  term: low Triangle 0 0 0.6
  term: mid Gaussian 0.5 0.15
  term: high Ramp 0.4 1
InputVariable: b
  range: 0 1
  term: low ZShape 0 0.7
  term: high SShape 0.3 1
OutputVariable: y
  range: 0 1
  aggregation: {aggregation}
  defuzzifier: {defuzzifier}
  default: nan
  term: small Triangle 0 0.25 0.5
  term: medium Bell 0.5 0.2 2
  term: large Trapezoid 0.5 0.75 1 1
RuleBlock: rules
  conjunction: {conjunction}
  disjunction: {disjunction}
  implication: {implication}
  activation: {activation}
  rule: if a is low and b is low then y is small
  rule: if a is very mid or b is somewhat high then y is medium with 0.8
  rule: if a is high and b is not low then y is large
  rule: if a is extremely mid and b is seldom high then y is large with 0.6
  rule: if a is any and b is high then y is medium with 0.3
"""

GRID = np.array([[a, b] for a in np.linspace(0, 1, 9) for b in np.linspace(0, 1, 7)])


@pytest.mark.parametrize(
    "activation",
    [
        "General",
        "Proportional",
        "Threshold >= 0.3",
        "Threshold < 0.5",
        "First 2 0.1",
        "Last 2 0.1",
        "Highest 2",
        "Lowest 2",
    ],
)
@pytest.mark.parametrize("defuzzifier", ["Centroid 300", "Bisector 300", "MeanOfMaximum 300"])
def test_activation_methods_match_fuzzylite(activation: str, defuzzifier: str) -> None:
    text = BASE.format(
        aggregation="Maximum",
        defuzzifier=defuzzifier,
        conjunction="Minimum",
        disjunction="Maximum",
        implication="Minimum",
        activation=activation,
    )
    system = fll.read(text)
    expected = fuzzylite_outputs(system, GRID, row_by_row=activation != "General")
    np.testing.assert_allclose(ours(system, GRID), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    ("conjunction", "disjunction", "implication", "aggregation"),
    [
        ("AlgebraicProduct", "AlgebraicSum", "AlgebraicProduct", "AlgebraicSum"),
        ("BoundedDifference", "BoundedSum", "EinsteinProduct", "BoundedSum"),
        ("DrasticProduct", "DrasticSum", "HamacherProduct", "EinsteinSum"),
        ("EinsteinProduct", "EinsteinSum", "NilpotentMinimum", "HamacherSum"),
        ("HamacherProduct", "HamacherSum", "BoundedDifference", "NilpotentMaximum"),
        ("NilpotentMinimum", "NilpotentMaximum", "DrasticProduct", "NormalizedSum"),
        ("Minimum", "NormalizedSum", "Minimum", "UnboundedSum"),
        ("Minimum", "UnboundedSum", "AlgebraicProduct", "DrasticSum"),
    ],
)
def test_every_norm_matches_fuzzylite(conjunction, disjunction, implication, aggregation) -> None:
    text = BASE.format(
        aggregation=aggregation,
        defuzzifier="Centroid 200",
        conjunction=conjunction,
        disjunction=disjunction,
        implication=implication,
        activation="General",
    )
    system = fll.read(text)
    expected = fuzzylite_outputs(system, GRID, row_by_row=False)
    np.testing.assert_allclose(ours(system, GRID), expected, rtol=1e-12, atol=1e-12)


TSK = """\
Engine: tsk
InputVariable: a
  range: 0 1
  term: low Triangle 0 0 1
  term: high Triangle 0 1 1
OutputVariable: y
  range: -1 2
  aggregation: {aggregation}
  defuzzifier: {defuzzifier}
  default: 0.25
  lock-range: true
  term: flat Constant 0.1
  term: slope Linear 2 -0.5
  term: curve Function a * a + sin(x)
OutputVariable: z
  range: 0 1
  aggregation: none
  defuzzifier: WeightedAverage Tsukamoto
  default: nan
  term: up Ramp 0 1
  term: down Sigmoid 0.5 -8
  term: s SShape 0.2 0.8
  term: c Concave 0.4 0.9
RuleBlock: rules
  conjunction: AlgebraicProduct
  disjunction: Maximum
  implication: none
  activation: General
  rule: if a is low then y is flat and z is up
  rule: if a is high then y is slope and z is very down
  rule: if a is somewhat high then y is curve and z is s with 0.5
  rule: if a is extremely low then z is c
"""


@pytest.mark.parametrize(
    "defuzzifier", ["WeightedAverage TakagiSugeno", "WeightedSum TakagiSugeno", "WeightedAverage"]
)
@pytest.mark.parametrize("aggregation", ["none", "Maximum", "AlgebraicSum"])
def test_takagi_sugeno_and_tsukamoto_match_fuzzylite(defuzzifier: str, aggregation: str) -> None:
    system = fll.read(TSK.format(defuzzifier=defuzzifier, aggregation=aggregation))
    x = np.linspace(-0.2, 1.2, 29)[:, None]  # outside the range too: lock-range is false
    got, expected = ours(system, x), fuzzylite_outputs(system, x, row_by_row=False)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_consequent_hedges_carry_over_like_fuzzylite() -> None:
    # fuzzylite applies a conclusion's hedge to the rule's degree itself, so `very` on y also
    # reaches z: reproduce it.
    text = TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none")
    text = text.replace("then y is flat and z is up", "then y is very flat and z is up")
    system = fll.read(text)
    x = np.linspace(0, 1, 11)[:, None]
    np.testing.assert_allclose(ours(system, x), fuzzylite_outputs(system, x, False), rtol=1e-12)


def test_lock_previous_across_calls_matches_fuzzylite() -> None:
    text = BASE.format(
        aggregation="Maximum",
        defuzzifier="Centroid 100",
        conjunction="Minimum",
        disjunction="Maximum",
        implication="Minimum",
        activation="Threshold > 0.9",  # most rows fire nothing: lock-previous fills them
    ).replace("  default: nan\n", "  default: nan\n  lock-previous: true\n")
    system = fll.read(text)
    engine = fl.FllImporter().from_string(fll.write(system))
    module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    points = [[0.0, 0.0], [0.5, 0.5], [1.0, 1.0], [0.5, 0.5], [0.3, 0.9]]
    for point in points:
        for variable, value in zip(engine.input_variables, point, strict=True):
            variable.value = value
        engine.process()
        got = module(torch.tensor([point], dtype=torch.float64))
        assert got.item() == pytest.approx(
            float(np.take(engine.output_variables[0].value, -1)), abs=1e-12
        )
    module.reset()
    assert math.isnan(module.previous_outputs.item())


def test_nan_inputs_give_the_default_and_a_warning() -> None:
    system = fll.read(TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none"))
    module = compile_system(system, "exact", torch.float64)
    x = torch.tensor([[0.5], [math.nan]], dtype=torch.float64)
    with pytest.warns(RuntimeWarning, match="1 input row"):
        y, trace = module(x, trace=True)
    assert y[1, 0].item() == 0.25  # the declared default
    assert trace.fell_back[1].tolist() == [True, True]
    assert trace.fell_back[0].tolist() == [False, False]
    propagate = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(propagate(x)[1, 1].item())


def test_matlab_sampling_reproduces_evalfis_tipper() -> None:
    if not REFERENCE.is_dir():
        pytest.skip(f"reference data not found at {REFERENCE}")
    tipper = fll.read((REFERENCE / "mamdani/matlab/tipper.fll").read_text())
    x = torch.tensor([[1.0, 2.0], [7.0, 8.0]], dtype=torch.float64)
    fuzzylite = compile_system(tipper, "exact", torch.float64)(x)
    matlab = compile_system(with_sampling(tipper, 101), "exact", torch.float64)(x)
    assert fuzzylite[:, 0].tolist() == pytest.approx([5.5539, 20.3445], abs=5e-5)
    assert matlab[:, 0].tolist() == pytest.approx([5.5586, 20.3414], abs=5e-5)


def test_clamp_overrides_lock_range() -> None:
    system = fll.read(TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none"))
    x = torch.tensor([[1.5]], dtype=torch.float64)
    free = compile_system(system, "exact", torch.float64)(x)
    clamped = compile_system(system, "exact", torch.float64, clamp=True)(x)
    at_edge = compile_system(system, "exact", torch.float64)(torch.tensor([[1.0]]))
    assert not torch.allclose(free, clamped, equal_nan=True)
    assert torch.allclose(clamped, at_edge.double(), equal_nan=True)


def test_trace_reports_memberships_and_firing() -> None:
    system = fll.read(TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none"))
    module = compile_system(system, "exact", torch.float64)
    _, trace = module(torch.tensor([[0.25]], dtype=torch.float64), trace=True)
    assert trace.memberships["a"].tolist() == [[0.75, 0.25]]
    assert trace.rules == ("rules.0", "rules.1", "rules.2", "rules.3")
    assert trace.firing[0, 0].item() == pytest.approx(0.75)
    assert trace.firing[0, 2].item() == pytest.approx(0.5 * math.sqrt(0.25))


def test_disabled_parts_are_skipped() -> None:
    system = fll.read(TSK.format(defuzzifier="WeightedAverage TakagiSugeno", aggregation="none"))
    block = system.rule_blocks[0]
    off = replace(system, rule_blocks=(replace(block, enabled=False),))
    y = compile_system(off, "exact", torch.float64)(torch.tensor([[0.5]], dtype=torch.float64))
    assert y[0, 0].item() == 0.25 and math.isnan(y[0, 1].item())


@pytest.mark.skipif(not REFERENCE.is_dir(), reason="reference data not found")
def test_engine_type_matches_fuzzylite_on_the_reference() -> None:
    for path in sorted(REFERENCE.rglob("*.fll")):
        system = fll.read(path.read_text(), str(path))
        expected = fl.FllImporter().from_file(str(path)).infer_type().name
        assert engine_type(system) == expected, path.name


# ------------------------------------------------------------------- the differential test

SHAPED = {
    "triangle": 3,
    "trapezoid": 4,
    "rectangle": 2,
    "gaussian": 2,
    "gaussian_product": 4,
    "bell": 3,
    "sigmoid": 2,
    "sigmoid_difference": 4,
    "sigmoid_product": 4,
    "s_shape": 2,
    "z_shape": 2,
    "pi_shape": 4,
    "ramp": 2,
    "cosine": 2,
    "concave": 2,
    "spike": 2,
    "binary": 2,
    "arc": 2,
    "semi_ellipse": 2,
    "discrete": 6,
}
MONOTONIC = ("ramp", "sigmoid", "s_shape", "z_shape", "concave")
KNOTS = ("triangle", "trapezoid", "rectangle", "s_shape", "z_shape", "pi_shape", "discrete")


@st.composite
def shaped_term(draw, name: str, kinds=tuple(SHAPED)):  # type: ignore[no-untyped-def]
    kind = draw(st.sampled_from(kinds))
    unit = st.floats(-0.2, 1.2, allow_nan=False).map(lambda v: round(v, 3))
    width = st.floats(0.05, 0.6).map(lambda v: round(v, 3))
    if kind in KNOTS:
        n = SHAPED[kind] if kind != "discrete" else 3
        knots = sorted(draw(st.lists(unit, min_size=n, max_size=n)))
        if kind == "discrete":
            ys = draw(st.lists(st.floats(0, 1).map(lambda v: round(v, 3)), min_size=3, max_size=3))
            params = tuple(v for pair in zip(knots, ys, strict=True) for v in pair)
        else:
            params = tuple(knots)
        if kind in ("s_shape", "z_shape") and params[0] == params[1]:
            params = (params[0], params[0] + 0.1)
    elif kind in ("gaussian", "cosine", "spike"):
        params = (draw(unit), draw(width))
    elif kind == "gaussian_product":
        params = (draw(unit), draw(width), draw(unit), draw(width))
    elif kind == "bell":
        params = (draw(unit), draw(width), draw(st.sampled_from([0.5, 1.0, 2.0, 3.0])))
    elif kind == "sigmoid":
        params = (draw(unit), draw(st.sampled_from([-20.0, -5.0, 5.0, 12.0])))
    elif kind in ("sigmoid_difference", "sigmoid_product"):
        left, right = sorted((draw(unit), draw(unit)))
        params = (
            left,
            draw(st.sampled_from([5.0, 15.0])),
            draw(st.sampled_from([-15.0, 8.0])),
            right,
        )
    elif kind == "binary":
        params = (draw(unit), draw(st.sampled_from([math.inf, -math.inf])))
    else:  # ramp, concave, arc, semi_ellipse: two distinct ends, either direction
        a, b = draw(unit), draw(unit)
        params = (a, b if b != a else a + 0.25)
    height = draw(st.sampled_from([1.0, 1.0, 0.8]))
    return ir.Term(name, kind, params, height=height)


HEDGES = ("not", "very", "somewhat", "extremely", "seldom")


@st.composite
def antecedent(draw, inputs, depth: int = 0, hedges=HEDGES):  # type: ignore[no-untyped-def]
    if depth >= 2 or draw(st.booleans()):
        variable = draw(st.sampled_from(inputs))
        hedges = tuple(draw(st.lists(st.sampled_from(hedges), max_size=2)))
        if draw(st.integers(0, 9)) == 0:
            return ir.Proposition(variable.name, None, (*hedges, "any"))
        return ir.Proposition(variable.name, draw(st.sampled_from(variable.terms)).name, hedges)
    cls = draw(st.sampled_from([ir.And, ir.Or]))
    return cls(
        draw(antecedent(inputs, depth + 1, hedges)), draw(antecedent(inputs, depth + 1, hedges))
    )


@st.composite
def random_system(draw):  # type: ignore[no-untyped-def]
    inputs = []
    for i in range(draw(st.integers(1, 3))):
        terms = [draw(shaped_term(f"t{j}")) for j in range(draw(st.integers(1, 3)))]
        inputs.append(
            ir.InputVariable(f"in{i}", 0.0, 1.0, tuple(terms), lock_range=draw(st.booleans()))
        )
    style = draw(st.sampled_from(["mamdani", "takagi_sugeno", "tsukamoto"]))
    if style == "mamdani":
        terms = [draw(shaped_term(f"o{j}")) for j in range(draw(st.integers(1, 3)))]
        defuzzifier = ir.Defuzzifier(
            draw(st.sampled_from(ir.INTEGRAL_DEFUZZIFIERS)), draw(st.integers(20, 200))
        )
    elif style == "takagi_sugeno":
        terms = [ir.Term("c0", "constant", (draw(st.floats(-1, 2).map(lambda v: round(v, 3))),))]
        coefficients = tuple(round(draw(st.floats(-2, 2)), 3) for _ in range(len(inputs) + 1))
        terms.append(ir.Term("l0", "linear", coefficients))
        defuzzifier = ir.Defuzzifier(
            draw(st.sampled_from(ir.WEIGHTED_DEFUZZIFIERS)), ts_type="takagi_sugeno"
        )
    else:
        terms = [draw(shaped_term(f"m{j}", MONOTONIC)) for j in range(draw(st.integers(1, 3)))]
        terms = [replace(t, height=1.0) for t in terms]
        defuzzifier = ir.Defuzzifier(
            draw(st.sampled_from(ir.WEIGHTED_DEFUZZIFIERS)), ts_type="tsukamoto"
        )
    activation = draw(
        st.sampled_from(
            [ir.Activation("general")] * 3
            + [
                ir.Activation("proportional"),
                ir.Activation("first", 2, threshold=0.1),
                ir.Activation("last", 1, threshold=0.0),
                ir.Activation("highest", 2),
                ir.Activation("lowest", 2),
                ir.Activation("threshold", comparison=">=", threshold=0.2),
            ]
        )
    )
    # Highest/lowest trigger rules in degree order in fuzzylite; only an order-free aggregation
    # gives bit-identical sets, so pair them with the maximum.
    # They also rank degrees: torch's sqrt may differ from numpy's by an ulp, which can reorder
    # degrees that tie mathematically (`very somewhat x` against `x`), so no sqrt-based hedges.
    hedges = HEDGES
    if activation.kind in ("highest", "lowest"):
        aggregation = "maximum"
        hedges = ("not", "very", "extremely")
    elif style == "mamdani":
        aggregation = draw(
            st.sampled_from(
                ["maximum", "algebraic_sum", "bounded_sum", "einstein_sum", "normalized_sum"]
            )
        )
    else:
        aggregation = draw(st.sampled_from([None, "maximum", "algebraic_sum"]))
    output = ir.OutputVariable(
        "out",
        -0.5,
        1.5,
        tuple(terms),
        aggregation=aggregation,
        defuzzifier=defuzzifier,
        lock_range=draw(st.booleans()),
    )
    rules = []
    for _ in range(draw(st.integers(1, 5))):
        consequent = ir.Proposition("out", draw(st.sampled_from(terms)).name)
        weight = draw(st.sampled_from([1.0, 1.0, 0.5, 0.75]))
        rules.append(ir.Rule(draw(antecedent(inputs, hedges=hedges)), (consequent,), weight))
    block = ir.RuleBlock(
        "rules",
        tuple(rules),
        conjunction=draw(st.sampled_from(ir.TNORMS)),
        disjunction=draw(st.sampled_from(ir.SNORMS)),
        implication=draw(
            st.sampled_from(
                ["minimum", "algebraic_product", "bounded_difference", "einstein_product"]
            )
        ),
        activation=activation,
    )
    return ir.FuzzySystem("random", tuple(inputs), (output,), (block,))


# Tsukamoto inverses whose slope is unbounded where the degree reaches the term's height:
# sigmoid's log(h / y - 1) is -inf or +inf there, s- and z-shape's sqrt((h - y) / 2h) moves by
# 1e-8 for a 1-ulp change of y.
SINGULAR_AT_HEIGHT = ("sigmoid", "s_shape", "z_shape")


def tsukamoto_singular_rows(system: ir.FuzzySystem, x: np.ndarray) -> np.ndarray:
    """Rows where a Tsukamoto term's aggregated degree is within 1e-9 of its height.

    There the output hangs on the last bit of the degree, and numpy's exp (which pyfuzzylite
    uses) is not correctly rounded: e.g. exp(-0.032490974729241874) is 0.9680311865354413 in
    numpy, 0.9680311865354412 (correctly rounded) in torch and libm, so the algebraic sum
    1 + s - 1 * s is 0.9999999999999999 in fuzzylite and exactly 1 here; the inverse
    0 + log(1 / y - 1) / 20 of sigmoid(0, -20) is then -1.80218 in fuzzylite and -inf here.
    """
    singular = np.zeros(len(x), dtype=bool)
    out = system.outputs[0]
    if out.defuzzifier is None or out.defuzzifier.ts_type != "tsukamoto":
        return singular
    module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, trace = module(torch.tensor(x, dtype=torch.float64), trace=True)
    firing = trace.firing.detach().numpy()
    for term in out.terms:
        if term.kind not in SINGULAR_AT_HEIGHT:
            continue
        columns = [
            i
            for i, (_, rule) in enumerate(system.rules())
            if any(c.variable == out.name and c.term == term.name for c in rule.consequents)
        ]
        degrees = firing[:, columns]
        if out.aggregation is None:  # every activation on its own
            near = np.abs(degrees - term.height) <= 1e-9 * term.height
            singular |= near.any(axis=1)
            continue
        if out.aggregation == "maximum":
            aggregated = degrees.max(axis=1, initial=0.0)
        else:  # algebraic sum
            aggregated = 1.0 - np.prod(1.0 - degrees, axis=1)
        singular |= np.abs(aggregated - term.height) <= 1e-9 * term.height
    return singular


def _any() -> ir.Proposition:
    return ir.Proposition("in0", None, ("any",))


# Found by the randomised run (see tsukamoto_singular_rows): at in0 = 0.0018 the algebraic sum of
# the degrees 1 and spike(0.0018) is 1 exactly here and 1 - 2^-53 in pyfuzzylite.
SIGMOID_AT_FULL_DEGREE = ir.FuzzySystem(
    "random",
    (
        ir.InputVariable(
            "in0",
            0.0,
            1.0,
            (
                ir.Term("t0", "rectangle", (0.0, 0.0)),
                ir.Term("t1", "spike", (0.0, 0.554)),
                ir.Term("t2", "rectangle", (0.0, 0.0)),
            ),
            lock_range=False,
        ),
    ),
    (
        ir.OutputVariable(
            "out",
            -0.5,
            1.5,
            (ir.Term("m0", "sigmoid", (0.0, -20.0)),),
            aggregation="algebraic_sum",
            defuzzifier=ir.Defuzzifier("weighted_average", ts_type="tsukamoto"),
            lock_range=False,
        ),
    ),
    (
        ir.RuleBlock(
            "rules",
            (
                ir.Rule(_any(), (ir.Proposition("out", "m0"),)),
                ir.Rule(
                    ir.And(ir.And(_any(), _any()), ir.And(_any(), ir.Proposition("in0", "t1"))),
                    (ir.Proposition("out", "m0"),),
                ),
            ),
            conjunction="minimum",
            disjunction="maximum",
            implication="minimum",
            activation=ir.Activation("general"),
        ),
    ),
)


def test_a_degree_at_a_sigmoids_height_is_singular_not_a_disagreement() -> None:
    x = np.array([[0.0018], [0.5694], [0.5]])
    got, expected = (
        ours(SIGMOID_AT_FULL_DEGREE, x),
        fuzzylite_outputs(SIGMOID_AT_FULL_DEGREE, x, False),
    )
    # Exactly: degree 1 + s - s = 1 on every row, so the inverse is -inf. Both engines round
    # 1 + s - s to 1 - 2^-53 on some rows (-1.80218); numpy's exp adds 0.0018 to them.
    assert got[:, 0].tolist() == [-math.inf, pytest.approx(-1.8021826694558576), -math.inf]
    assert expected[:, 0].tolist() == [
        pytest.approx(-1.8021826694558576),
        pytest.approx(-1.8021826694558576),
        -math.inf,
    ]
    assert tsukamoto_singular_rows(SIGMOID_AT_FULL_DEGREE, x).tolist() == [True, True, True]


# FUZZC_DIFF_EXAMPLES=2000 runs a longer hunt for disagreements.
@settings(
    max_examples=int(os.environ.get("FUZZC_DIFF_EXAMPLES", "120")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(system=random_system(), seed=st.integers(0, 2**16))
@example(system=SIGMOID_AT_FULL_DEGREE, seed=1)
def test_random_systems_agree_with_fuzzylite(system: ir.FuzzySystem, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.2, 1.2, size=(12, len(system.inputs))).round(4)
    x[0] = 0.5  # on knots and centres too
    general = system.rule_blocks[0].activation.kind == "general"
    expected = fuzzylite_outputs(system, x, row_by_row=not general)
    got = ours(system, x)
    # Rows that hang on the last bit of a degree compare nothing but the two engines' rounding.
    regular = ~tsukamoto_singular_rows(system, x)
    x, got, expected = x[regular], got[regular], expected[regular]
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    out = system.outputs[0]
    d = out.defuzzifier
    assert d is not None
    # Maxima-based defuzzifiers compare memberships for equality: a 1-ulp difference between
    # numpy's and torch's exp/pow may move the maximum by a sample.
    cell = (out.maximum - out.minimum) / d.resolution if d.kind in ir.INTEGRAL_DEFUZZIFIERS else 0
    slack = 2 * cell if d.kind not in ("centroid", "weighted_average", "weighted_sum") else 0.0
    close = np.isclose(got, expected, rtol=1e-9, atol=1e-9 + slack, equal_nan=True)
    assert close.all(), (fll.write(system), x[~close.all(axis=1)], got, expected)


@pytest.mark.parametrize(
    ("implication", "aggregation"),
    [
        ("Minimum", "Maximum"),
        ("AlgebraicProduct", "Maximum"),
        ("EinsteinProduct", "Maximum"),
        ("Minimum", "EinsteinSum"),
    ],
)
@pytest.mark.parametrize(
    "defuzzifier", ["Centroid 500", "Bisector 500", "MeanOfMaximum 500", "LargestOfMaximum 500"]
)
def test_fast_aggregation_path_equals_the_differentiable_one(
    implication: str, aggregation: str, defuzzifier: str
) -> None:
    # Under no_grad the integral runs in cache-sized row blocks, and max aggregation with min or
    # product implication per term on its support only, in place; with gradients the plain
    # rule-by-rule path over the whole batch runs. Both must give the same numbers. 2000 rows:
    # several blocks and a partial last one.
    text = BASE.format(
        aggregation=aggregation,
        defuzzifier=defuzzifier,
        conjunction="Minimum",
        disjunction="Maximum",
        implication=implication,
        activation="General",
    )
    system = replace(fll.read(text), learn=ir.Learn())
    module = compile_system(system, "exact", torch.float64)
    x = torch.cat(
        [torch.tensor(GRID), torch.rand(2000, 2, generator=torch.Generator().manual_seed(0))]
    )
    with torch.no_grad():
        fast = module(x)
    dense = module(x)  # the differentiable path: the learnable parameters require gradients
    assert dense.requires_grad or not defuzzifier.startswith("Centroid")  # maxima: piecewise
    torch.testing.assert_close(fast, dense.detach(), rtol=1e-13, atol=1e-13, equal_nan=True)


@pytest.mark.parametrize("implication", ["Minimum", "AlgebraicProduct"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_centroid_over_disjoint_supports_equals_the_grid_sum(
    implication: str, dtype: torch.dtype
) -> None:
    # Output terms whose supports share no grid column: under no_grad the centroid is summed per
    # term from sorted memberships (binary search), never building the grid; the differentiable
    # path sums the grid. Degrees on knots (0, 1, equal to a membership) included.
    text = BASE.replace(
        "  term: small Triangle 0 0.25 0.5\n  term: medium Bell 0.5 0.2 2\n"
        "  term: large Trapezoid 0.5 0.75 1 1\n",
        "  term: small Triangle 0 0.15 0.3\n  term: medium Triangle 0.3 0.45 0.6\n"
        "  term: large Trapezoid 0.6 0.8 1 1\n",
    ).format(
        aggregation="Maximum",
        defuzzifier="Centroid 200",
        conjunction="Minimum",
        disjunction="Maximum",
        implication=implication,
        activation="General",
    )
    system = replace(fll.read(text), learn=ir.Learn())
    module = compile_system(system, "exact", dtype)
    generator = torch.Generator().manual_seed(1)
    x = torch.cat([torch.tensor(GRID), torch.rand(3000, 2, generator=generator)]).to(dtype)
    with torch.no_grad():
        fast = module(x)
    dense = module(x)
    assert dense.requires_grad
    tolerance = 1e-12 if dtype == torch.float64 else 1e-5
    torch.testing.assert_close(fast, dense.detach(), rtol=tolerance, atol=tolerance, equal_nan=True)


def differentiable(
    system: ir.FuzzySystem, mode: str, x: np.ndarray
) -> tuple[np.ndarray, ir.FuzzySystem]:
    """Outputs of the training path (every parameter learnable, gradients on), and the system
    the module computes: learnable knots keep a minimum gap and weights stay inside (0, 1), so
    `to_ir()` (not `system`) is what fuzzylite must evaluate to agree."""
    module = compile_system(replace(system, learn=ir.Learn()), mode, torch.float64)
    assert torch.is_grad_enabled() and any(p.requires_grad for p in module.parameters())
    y = module(torch.tensor(x, dtype=torch.float64))
    assert y.requires_grad  # so the grid integral ran, not the no-gradient fast path
    return y.detach().numpy(), module.to_ir()


@pytest.mark.parametrize(
    ("implication", "aggregation"),
    [
        ("Minimum", "Maximum"),
        ("AlgebraicProduct", "AlgebraicSum"),
        ("EinsteinProduct", "BoundedSum"),
        ("Minimum", "NormalizedSum"),
    ],
)
@pytest.mark.parametrize("defuzzifier", ["Centroid 300", "Centroid 57"])
def test_differentiable_integral_matches_fuzzylite(
    implication: str, aggregation: str, defuzzifier: str
) -> None:
    # The conformance tests above run without learnable parameters, so the no-gradient path;
    # training runs the differentiable grid integral: it must match fuzzylite as well, not only
    # the fast path.
    text = BASE.format(
        aggregation=aggregation,
        defuzzifier=defuzzifier,
        conjunction="Minimum",
        disjunction="Maximum",
        implication=implication,
        activation="General",
    )
    got, learned = differentiable(fll.read(text), "exact", GRID)
    expected = fuzzylite_outputs(learned, GRID, row_by_row=False)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


SUM_PRODUCT = """\
Engine: sum_product
InputVariable: a
  range: 0 1
  term: low Triangle 0 0 0.6
  term: mid Gaussian 0.5 0.15
  term: high Ramp 0.4 1
InputVariable: b
  range: 0 1
  term: low ZShape 0 0.7
  term: high SShape 0.3 1
OutputVariable: y
  range: -0.5 1.5
  aggregation: UnboundedSum
  defuzzifier: Centroid {resolution}
  default: nan
  term: small Triangle -0.5 0.25 0.5
  term: medium Bell 0.5 0.2 2
  term: large Trapezoid 0.5 0.75 1.3 1.5
RuleBlock: rules
  conjunction: AlgebraicProduct
  implication: AlgebraicProduct
  activation: General
  rule: if a is low and b is low then y is small
  rule: if a is very mid and b is somewhat high then y is medium with 0.8
  rule: if a is high and b is high then y is large
  rule: if a is extremely mid and b is low then y is large with 0.6
"""


@pytest.mark.parametrize("resolution", [1000, 200, 33])
def test_smooth_centroid_matches_fuzzylite_on_a_sum_product_system(resolution: int) -> None:
    # Smooth mode's Mamdani output is a softmax over rules at each term's centroid, weighted by
    # the term's area: on the same grid that is exactly fuzzylite's centroid of the
    # product-implication, sum-aggregation set. (Smooth mode samples at most 1000 points.)
    system = fll.read(SUM_PRODUCT.format(resolution=resolution))
    x = np.concatenate([GRID, np.random.default_rng(0).uniform(0, 1, size=(50, 2))])
    got, learned = differentiable(system, "smooth", x)
    expected = fuzzylite_outputs(learned, x, row_by_row=False)
    assert np.isfinite(expected).all()
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)

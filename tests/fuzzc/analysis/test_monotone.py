"""Monotonicity: slope bounds that contain every difference quotient exact mode computes, and
`Verifier.monotone` verdicts that hold on samples (proved) or at their pair (refuted)."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzzc import ir
from fuzzc.analysis.intervals import Interval, Unsupported
from fuzzc.analysis.monotone import SlopeSystem, derivative_range
from fuzzc.analysis.verify import Limits, Verifier
from fuzzc.compiler.compile import compile_system
from fuzzc.compiler.membership import membership
from fuzzc.language.parser import parse
from tests.fuzzc.strategies import shaped_terms

REPO = Path(__file__).resolve().parents[3]
COVERED: dict[str, int] = {"yes": 0, "no": 0}
VERDICTS: dict[str, int] = {"proved": 0, "refuted": 0, "unknown": 0}

SPEED = """\
system speed "slower when close, slower when drifting"
input distance [0, 10]
    term close triangle(0, 0, 5)
    term mid   triangle(0, 5, 10)
    term far   triangle(5, 10, 10)
end
input drift [-1, 1]
    term low  ramp(1, -1)
    term high ramp(-1, 1)
end
output speed [0, 1]
    term slow   constant(0)
    term medium constant(0.5)
    term fast   constant(1)
    defuzzifier weighted_average
    default 0
    monotone increasing in distance
    monotone decreasing in drift
end
rules r
    if distance is close then speed is slow
    if distance is mid then speed is medium
    if distance is far and drift is low then speed is fast
    if drift is high then speed is slow
end
"""


def _exact(system: ir.FuzzySystem, x: torch.Tensor) -> torch.Tensor:
    module = compile_system(system, "exact", torch.float64)
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        return module(x)


# ----------------------------------------------------------------------- term derivatives


@settings(max_examples=200)
@given(st.data())
def test_derivative_ranges_contain_every_difference_quotient(data) -> None:  # type: ignore[no-untyped-def]
    term = replace(data.draw(shaped_terms("t", 0.0, 10.0)), learn=None)
    a, b = sorted(data.draw(st.lists(st.floats(0, 10), min_size=2, max_size=2)))
    if b - a < 1e-6:
        return
    try:
        bound = derivative_range(term, Interval(a, b))
    except Unsupported:
        COVERED["no"] += 1
        return
    COVERED["yes"] += 1
    x = torch.linspace(a, b, 401, dtype=torch.float64)
    params = [torch.tensor(p, dtype=torch.float64) for p in term.params]
    mu = membership(term.kind, x[None, :], params, torch.tensor(term.height, dtype=torch.float64))
    quotients = torch.diff(mu[0]) / torch.diff(x)
    slack = 1e-6 * max(1.0, abs(bound.lo), abs(bound.hi))
    assert bound.lo - slack <= float(quotients.min()), (term, bound, float(quotients.min()))
    assert float(quotients.max()) <= bound.hi + slack, (term, bound, float(quotients.max()))


def test_a_jump_inside_the_interval_gives_no_slope() -> None:
    step = ir.Term("step", "rectangle", (2.0, 4.0))
    with pytest.raises(Unsupported):
        derivative_range(step, Interval(1.0, 3.0))
    # at the universe's edge a triangle(0, 0, 5) is continuous from the inside
    assert derivative_range(ir.Term("t", "triangle", (0.0, 0.0, 5.0)), Interval(0.0, 1.0)) == (
        -0.2,
        -0.2,
    )


# ------------------------------------------------------------------------------- systems


@st.composite
def _sugeno(draw: st.DrawFn) -> ir.FuzzySystem:
    """Takagi-Sugeno systems of one or two inputs: the class the slope model covers, and the
    shaped kinds it does not (they must raise Unsupported, never give a wrong slope)."""
    inputs = []
    for i in range(draw(st.integers(1, 2))):
        count = draw(st.integers(1, 3))
        # fixed terms: the compiler moves coinciding learnable knots apart (see verify.fixed)
        terms = tuple(
            replace(draw(shaped_terms(f"t{j}", 0.0, 10.0)), learn=None) for j in range(count)
        )
        inputs.append(ir.InputVariable(f"x{i}", 0.0, 10.0, terms))
    n = len(inputs)
    consequents = []
    for j in range(draw(st.integers(1, 3))):
        if draw(st.booleans()):
            consequents.append(ir.Term(f"c{j}", "constant", (draw(st.floats(-5, 5)),)))
        else:
            coefficients = draw(st.lists(st.floats(-2, 2), min_size=n + 1, max_size=n + 1))
            consequents.append(ir.Term(f"c{j}", "linear", tuple(coefficients)))
    kind = draw(st.sampled_from(["weighted_average", "weighted_sum"]))
    output = ir.OutputVariable(
        "y",
        -100.0,
        100.0,
        tuple(consequents),
        aggregation=draw(st.sampled_from([None, "maximum", "algebraic_sum"])),
        defuzzifier=ir.Defuzzifier(kind, ts_type="takagi_sugeno"),
        default=draw(st.floats(-1, 1)),
    )
    rules = []
    for _ in range(draw(st.integers(1, 4))):
        parts: list[ir.Expression] = []
        for v in draw(st.lists(st.sampled_from(inputs), min_size=1, max_size=2)):
            term = draw(st.sampled_from(v.terms)).name
            hedges = tuple(
                draw(st.lists(st.sampled_from(["not", "very", "extremely"]), max_size=1))
            )
            parts.append(ir.Proposition(v.name, term, hedges))
        antecedent = parts[0]
        for p in parts[1:]:
            antecedent = draw(st.sampled_from([ir.And, ir.Or]))(antecedent, p)
        if draw(st.booleans()) and isinstance(antecedent, ir.Proposition):
            antecedent = ir.Not(antecedent)
        consequent = ir.Proposition("y", draw(st.sampled_from(consequents)).name)
        rules.append(ir.Rule(antecedent, (consequent,), draw(st.floats(0.1, 1))))
    block = ir.RuleBlock(
        "r",
        tuple(rules),
        conjunction=draw(st.sampled_from(["minimum", "algebraic_product"])),
        disjunction=draw(st.sampled_from(["maximum", "algebraic_sum"])),
    )
    return ir.FuzzySystem("s", tuple(inputs), (output,), (block,))


def _box(data, system: ir.FuzzySystem) -> tuple[Interval, ...]:  # type: ignore[no-untyped-def]
    box = []
    for _ in system.inputs:
        a, b = sorted(data.draw(st.lists(st.floats(0, 10), min_size=2, max_size=2)))
        box.append(Interval(a, b))
    return tuple(box)


@settings(max_examples=150)
@given(_sugeno(), st.data())
def test_slopes_bound_every_difference_quotient_along_the_input(system, data) -> None:  # type: ignore[no-untyped-def]
    """Where `slope` answers, the output is continuous along x_k on the box and every
    difference quotient along it lies within the bound (the mean-value theorem's consequence)."""
    box = _box(data, system)
    k = data.draw(st.integers(0, len(system.inputs) - 1))
    if box[k].width < 1e-6:
        return
    try:
        bound = SlopeSystem(system, "y", system.inputs[k].name).slope(box)
    except Unsupported:
        COVERED["no"] += 1
        return
    COVERED["yes"] += 1
    g = torch.Generator().manual_seed(data.draw(st.integers(0, 2**31 - 1)))
    rest = [i.lo + (i.hi - i.lo) * float(torch.rand(1, generator=g)) for i in box]
    line = torch.tensor([rest] * 201, dtype=torch.float64)
    line[:, k] = torch.linspace(box[k].lo, box[k].hi, 201, dtype=torch.float64)
    y = _exact(system, line)[:, 0]
    quotients = torch.diff(y) / torch.diff(line[:, k])
    slack = 1e-6 * max(1.0, abs(bound.lo), abs(bound.hi), float(y.abs().max()))
    assert bound.lo - slack <= float(quotients.min()), (bound, float(quotients.min()))
    assert float(quotients.max()) <= bound.hi + slack, (bound, float(quotients.max()))


@settings(max_examples=40)
@given(_sugeno(), st.sampled_from(["increasing", "decreasing"]), st.integers(0, 2**31 - 1))
def test_proved_monotonicity_holds_on_samples_and_refutations_are_real(
    system: ir.FuzzySystem, direction: str, seed: int
) -> None:
    verifier = Verifier(system, limits=Limits(time=0.5, boxes=400))
    along = system.inputs[0].name
    result = verifier.monotone("y", along, direction)
    VERDICTS[result.verdict] += 1
    sign = 1.0 if direction == "increasing" else -1.0
    if result.verdict == "refuted":
        assert result.counterexample is not None
        point = [[result.counterexample[v.name] for v in system.inputs]]
        first = torch.tensor(point, dtype=torch.float64)
        second = first.clone()
        second[0, 0] = result.witness[f"with {along}"]
        y = _exact(system, torch.cat([first, second]))[:, 0]
        assert torch.isnan(y).any() or sign * float(y[1] - y[0]) < 0
        assert float(second[0, 0]) > float(first[0, 0])
    if result.verdict == "proved":
        g = torch.Generator().manual_seed(seed)
        x = 10 * torch.rand(300, len(system.inputs), generator=g, dtype=torch.float64)
        x[:, 0] = x[:, 0].sort().values  # rows ordered along the input ...
        x[:, 1:] = x[0, 1:]  # ... on one line
        y = _exact(system, x)[:, 0]
        steps = sign * torch.diff(y)
        assert float(steps.min()) >= -1e-9 * max(1.0, float(y.abs().max())), result


def test_the_properties_met_both_verdicts_and_covered_most_cases() -> None:
    """Run after the properties above: they met proofs, refutations and supported cases."""
    if sum(VERDICTS.values()) == 0:
        pytest.skip("runs after the properties above")
    assert VERDICTS["proved"] > 0 and VERDICTS["refuted"] > 0, VERDICTS
    # the generated terms include every kind; the slope model covers the common ones
    assert COVERED["yes"] > 0.3 * (COVERED["yes"] + COVERED["no"]), COVERED


# ------------------------------------------------------------------------------ verdicts


def test_a_broken_declaration_is_refuted_with_a_pair_plain_evaluation_confirms() -> None:
    system = parse(SPEED, "speed.fz")
    verifier = Verifier(system)
    result = verifier.monotone("speed", "distance", "increasing")
    assert result.verdict == "refuted"
    assert result.counterexample == {"distance": 5.0, "drift": 1.0}
    # at drift 1 only `drift is high` and `distance is mid` fire at 5: (0.5 + 0) / 2; at 10 only
    # `drift is high`: 0
    assert result.witness == {"speed there": 0.25, "with distance": 10.0, "speed then": 0.0}
    y = _exact(system, torch.tensor([[5.0, 1.0], [10.0, 1.0]], dtype=torch.float64))[:, 0]
    assert y.tolist() == [0.25, 0.0]


def test_a_true_declaration_is_proved() -> None:
    system = parse(SPEED, "speed.fz")
    result = Verifier(system).monotone("speed", "drift", "decreasing")
    assert result.verdict == "proved", result
    assert result.boxes < 100


@pytest.mark.parametrize(
    ("file", "output", "along", "direction"),
    [("steer.fz", "steering", "yaw", "decreasing"), ("steer.fz", "steering", "bend", "increasing")],
)
def test_the_shipped_declarations_are_proved(
    file: str, output: str, along: str, direction: str
) -> None:
    from fuzzc.api import load_system

    system = load_system(REPO / "rules" / file)
    declared = [(m.input, m.direction) for m in system.output(output).monotone]
    assert (along, direction) in declared
    result = Verifier(system, limits=Limits(time=20)).monotone(output, along, direction)
    assert result.verdict == "proved", result


def test_the_example_declarations_are_proved() -> None:
    from fuzzc.api import load_system

    system = load_system(REPO / "examples" / "monotone.fz")
    verifier = Verifier(system, limits=Limits(time=20))
    results = [
        verifier.monotone(o.name, m.input, m.direction) for o in system.outputs for m in o.monotone
    ]
    assert len(results) == 3
    assert [r.verdict for r in results] == ["proved"] * 3, results


def test_what_the_slope_model_lacks_is_unknown_with_the_reason() -> None:
    from fuzzc.api import load_system

    system = load_system(REPO / "rules" / "tipper.fz")
    result = Verifier(system, limits=Limits(time=0.5)).monotone("tip", "service", "increasing")
    assert result.verdict == "unknown"
    assert "centroid" in result.detail


def test_where_no_rule_fires_the_verdict_is_unknown_and_says_so() -> None:
    text = SPEED.replace(
        "    term far   triangle(5, 10, 10)\n", "    term far   triangle(9, 10, 10)\n"
    )
    text = text.replace("    term mid   triangle(0, 5, 10)\n", "    term mid   triangle(0, 5, 6)\n")
    text = text.replace("    if drift is high then speed is slow\n", "")
    system = parse(text, "gap.fz")
    result = Verifier(system, limits=Limits(time=0.5)).monotone("speed", "drift", "decreasing")
    # true (the default, 0, rules where no rule fires), but not provable where firing stops
    assert result.verdict == "unknown"
    assert "no rule fires" in result.detail

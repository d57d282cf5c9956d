"""FLL reader and writer: every reference system, fuzzylite's defaults and precedence, errors."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from fuzzc import ir
from fuzzc.compiler.compile import compile_system
from fuzzc.errors import FuzzcError
from fuzzc.interop import fll

REFERENCE = Path(__file__).resolve().parents[3].parent / "shared" / "reference" / "fuzzylite"
needs_reference = pytest.mark.skipif(
    not REFERENCE.is_dir(), reason=f"reference data not found at {REFERENCE}"
)

TIPPER = """\
Engine: tipper
  description: the classic # a comment
InputVariable: service
  enabled: true
  range: 0.000 10.000
  lock-range: true
  term: poor Gaussian 0.000 1.500
  term: good Gaussian 5.000 1.500 0.5
InputVariable: food
  range: 0.000 10.000
  term: rancid Trapezoid 0.000 0.000 1.000 3.000
  term: delicious Trapezoid 7.000 9.000 10.000 10.000
OutputVariable: tip
  range: 0.000 30.000
  aggregation: Maximum
  defuzzifier: Centroid 200
  default: 15
  lock-previous: true
  term: cheap Triangle 0.000 5.000 10.000
  term: generous Triangle 20.000 25.000 30.000
RuleBlock: mamdani
  conjunction: Minimum
  disjunction: AlgebraicSum
  implication: AlgebraicProduct
  activation: Highest 2
  rule: if service is poor or food is rancid then tip is cheap
"""
TIPPER += (  # the longest line: fuzzylite reads one rule per line
    "  rule: if service is very good and (food is delicious or service is any) "
    "then tip is generous with 0.5\n"
)


def reference_files() -> list[Path]:
    return sorted(REFERENCE.rglob("*.fll")) if REFERENCE.is_dir() else []


def test_reads_properties_and_fuzzylite_defaults() -> None:
    system = fll.read(TIPPER, "tipper.fll")
    assert system.name == "tipper" and system.description == "the classic"
    service, food = system.inputs
    assert service.lock_range is True and food.lock_range is False  # fuzzylite's default: false
    assert service.terms[1] == ir.Term("good", "gaussian", (5.0, 1.5), height=0.5)
    tip = system.outputs[0]
    assert tip.defuzzifier == ir.Defuzzifier("centroid", 200)
    assert (tip.default, tip.lock_previous, tip.aggregation) == (15.0, True, "maximum")
    block = system.rule_blocks[0]
    assert block.activation == ir.Activation("highest", count=2)
    assert (block.conjunction, block.disjunction, block.implication) == (
        "minimum",
        "algebraic_sum",
        "algebraic_product",
    )
    second = block.rules[1]
    assert second.weight == 0.5
    assert second.antecedent == ir.And(
        ir.Proposition("service", "good", ("very",)),
        ir.Or(ir.Proposition("food", "delicious"), ir.Proposition("service", None, ("any",))),
    )


def test_missing_properties_take_fuzzylite_defaults() -> None:
    system = fll.read("Engine: e\nInputVariable: a\nOutputVariable: b\nRuleBlock: r\n")
    out = system.outputs[0]
    assert math.isnan(out.default) and out.aggregation is None and out.defuzzifier is None
    assert (out.minimum, out.maximum) == (-math.inf, math.inf)
    assert system.rule_blocks[0].conjunction is None


def test_and_binds_tighter_than_or_and_both_associate_left() -> None:
    text = TIPPER.replace(
        "rule: if service is poor or food is rancid then tip is cheap",
        "rule: if service is poor or food is rancid and service is good or food is delicious "
        "then tip is cheap",
    )
    rule = fll.read(text).rule_blocks[0].rules[0]
    p = ir.Proposition
    assert rule.antecedent == ir.Or(
        ir.Or(p("service", "poor"), ir.And(p("food", "rancid"), p("service", "good"))),
        p("food", "delicious"),
    )


def test_repeated_term_names_are_kept() -> None:
    text = TIPPER.replace("  term: generous", "  term: cheap Triangle 1 2 3\n  term: generous")
    tip = fll.read(text).outputs[0]
    assert [t.name for t in tip.terms] == ["cheap", "cheap", "generous"]


def test_linear_gets_its_constant() -> None:
    text = (
        "Engine: e\nInputVariable: a\n  range: 0 1\nInputVariable: b\n  range: 0 1\n"
        "OutputVariable: y\n  term: l Linear 1 2\n  term: m Linear 1 2 3\n"
    )
    y = fll.read(text).outputs[0]
    assert y.terms[0].params == (1.0, 2.0, 0.0) and y.terms[1].params == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(
    ("old", "new", "line", "column", "message"),
    [
        ("Gaussian 0.000 1.500\n", "Gausian 0.000 1.500\n", 7, 14, "unknown term type 'Gausian'"),
        ("Gaussian 0.000 1.500\n", "Gaussian 0.000 x\n", 7, 29, "expected a number"),
        ("Gaussian 0.000 1.500\n", "Gaussian 0.000\n", 7, 23, "takes 2 or 3 parameters"),
        ("is poor or food", "is pour or food", 26, 23, "unknown term 'pour'"),
        ("service is very good", "servce is very good", 27, 12, "unknown variable 'servce'"),
        ("(food is delicious", "food is delicious", 27, 72, "unbalanced ')'"),
        ("then tip is cheap", "tip is cheap", 26, 53, "expected 'then'"),
        ("  lock-range: true", "  lock-range: yes", 6, 15, "expected true or false"),
        ("  aggregation: Maximum", "  aggregation: Maximun", 15, 16, "unknown s-norm"),
        ("Centroid 200", "Centroid many", 16, 25, "expected a resolution"),
        ("  enabled: true\n", "  colour: red\n", 4, 3, "'colour' is not a property"),
    ],
)
def test_errors_are_located(old: str, new: str, line: int, column: int, message: str) -> None:
    assert old in TIPPER
    with pytest.raises(FuzzcError) as info:
        fll.read(TIPPER.replace(old, new, 1), "tipper.fll")
    error = info.value
    assert message in error.message
    assert error.span is not None and error.span.file == "tipper.fll"
    assert (error.span.line, error.span.column) == (line, column)
    assert "^" in error.render()


def test_writer_round_trip_on_a_rich_system() -> None:
    system = fll.read(TIPPER)
    again = fll.read(fll.write(system))
    assert again == system


def test_writer_refuses_what_fll_cannot_say() -> None:
    system = fll.read(TIPPER)
    block = system.rule_blocks[0]
    rule = block.rules[0]
    negated = ir.Rule(ir.Not(rule.antecedent), rule.consequents)
    bad = replace(system, rule_blocks=(replace(block, rules=(negated,)),))
    with pytest.raises(FuzzcError, match="NOT around"):
        fll.write(bad)
    sampled = replace(
        system,
        outputs=(
            replace(system.outputs[0], defuzzifier=ir.Defuzzifier("centroid", 101, "linspace")),
        ),
    )
    with pytest.raises(FuzzcError, match="linspace sampling"):
        fll.write(sampled)


@needs_reference
@pytest.mark.parametrize("path", reference_files(), ids=lambda p: p.stem)
def test_reference_round_trip(path: Path) -> None:
    system = fll.read(path.read_text(), str(path))
    assert fll.read(fll.write(system)) == system


@needs_reference
def test_fuzzylite_reads_our_fll_and_computes_the_same() -> None:
    fl = pytest.importorskip("fuzzylite")
    checked = 0
    for path in reference_files()[::4]:
        system = fll.read(path.read_text(), str(path))
        engine = fl.FllImporter().from_string(fll.write(system))
        x = np.atleast_2d(np.genfromtxt(path.with_suffix(".fld"), skip_header=1))
        x = x[:: max(1, len(x) // 64), : len(system.inputs)]
        engine.restart()
        engine.input_values = x
        engine.process()
        module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
        ours = module(torch.tensor(x)).numpy()
        np.testing.assert_allclose(ours, engine.output_values, rtol=1e-12, atol=1e-12)
        checked += 1
    assert checked >= 10


def test_rule_names_travel_in_a_comment_fuzzylite_ignores() -> None:
    system = fll.read(TIPPER)
    block = system.rule_blocks[0]
    named = replace(block, rules=(replace(block.rules[0], name="cheap_when_poor"), block.rules[1]))
    system = replace(system, rule_blocks=(named,))
    text = fll.write(system)
    assert "# name: cheap_when_poor" in text
    assert fll.read(text) == system
    fl = pytest.importorskip("fuzzylite")
    assert len(fl.FllImporter().from_string(text).rule_blocks[0].rules) == 2


def test_writer_refuses_safety_constraints_instead_of_dropping_them() -> None:
    from fuzzc.api import load_system

    system = load_system(Path(__file__).resolve().parents[3] / "rules" / "pendulum.fz")
    assert system.safety, "pendulum.fz declares hard limits"
    with pytest.raises(FuzzcError, match="FLL cannot express safety constraints") as err:
        fll.write(system)
    assert err.value.span is not None and err.value.span.line > 1

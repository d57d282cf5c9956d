"""`fuzzc verify`: proofs for the shipped safety sections, refutations with confirmed
counterexamples for a deliberately broken file, and the command line."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from fuzzc import ir
from fuzzc.analysis.verify import Concrete, Constraint, Limits, Verifier
from fuzzc.cli import app
from fuzzc.commands.verify import action_bounds, parse_property
from fuzzc.compiler.compile import compile_system
from fuzzc.errors import FuzzcError
from fuzzc.language.parser import parse

REPO = Path(__file__).resolve().parents[3]
RULES = sorted(p for p in (REPO / "rules").glob("*.fz") if "\nsafety\n" in p.read_text())
FAST = Limits(time=3.0, boxes=4000)

BROKEN = """\
system broken "accelerates when close, and a later clip undoes the braking limit"

input gap [0, 10]
    term close z_shape(1, 4)
    term far   s_shape(3, 8)
end

output accel [-1, 1]
    term brake constant(-1)
    term go    constant(1)
    defuzzifier weighted_average takagi_sugeno
    default 0
end

rules drive
    if gap is far then accel is go
    if gap is close then accel is go with 0.5
end

safety
    keep_distance: if gap is close then accel <= -0.5
    accel in [0, 1]
end
"""

FIXED = (
    BROKEN.replace("accel is go with 0.5", "accel is brake")
    .replace("    keep_distance: if gap is close then accel <= -0.5\n", "")
    .replace(
        "    accel in [0, 1]\n",
        "    accel in [-1, 1]\n    keep_distance: if gap is close then accel <= -0.5\n",
    )
)


def _system(text: str) -> ir.FuzzySystem:
    return parse(text, "broken.fz")


def _row(system: ir.FuzzySystem, point: dict[str, float]) -> torch.Tensor:
    return torch.tensor([[point[v.name] for v in system.inputs]], dtype=torch.float32)


# ------------------------------------------------------------------------------- refutations


def test_a_broken_property_is_refuted_with_a_counterexample_plain_evaluation_confirms() -> None:
    system = _system(BROKEN)
    verifier = Verifier(system, limits=FAST)
    result = verifier.bound(Constraint.of(parse_property("if gap is close then accel <= 0")), "p")
    assert result.verdict == "refuted"
    assert result.counterexample is not None
    # Plain evaluation, in the default float32 exact mode, at the reported input.
    x = _row(system, result.counterexample)
    accel = float(compile_system(system, "exact")(x)[0, 0])
    # The condition's degree, by the construction the controller uses, at the same input.
    z = Concrete(system).degrees(
        [ir.Proposition("gap", "close")], ("minimum", "maximum"), x.double()
    )
    assert float(z[0, 0]) >= 0.5
    assert accel > 0.0
    assert result.witness["accel"] == pytest.approx(accel, abs=1e-6)


def test_a_safety_section_whose_later_clip_undoes_a_limit_is_refuted_and_confirmed() -> None:
    from fuzzc.agents.controller import Limit, apply_safety, with_conditions

    system = _system(BROKEN)
    verifier = Verifier(system, limits=FAST)
    keep, clip = verifier.safety()
    assert clip.verdict == "proved"
    assert keep.verdict == "refuted" and keep.counterexample is not None
    # Confirmed by the controller's own safety code on the controller's own module.
    module = compile_system(with_conditions(system), "exact")
    full = module(_row(system, keep.counterexample))
    limits = [Limit(0, -math.inf, -0.5, 0), Limit(0, 0.0, 1.0, None)]
    executed = apply_safety(full[:, :1], full[:, 1:], limits)
    assert float(full[0, 1]) >= 0.5  # keep_distance applies here
    assert float(executed[0, 0]) > -0.5  # and the executed value breaks it
    assert keep.witness["executed accel"] == pytest.approx(float(executed[0, 0]), abs=1e-6)


def test_the_supervisory_guarantee_is_refuted_for_any_actor_action_in_bounds() -> None:
    system = _system(BROKEN)
    results = Verifier(system, limits=FAST).supervisory({"accel": (-1.0, 1.0)})
    keep = results[0]
    assert keep.verdict == "refuted" and keep.counterexample is not None
    actor = keep.witness["actor accel"]
    assert -1.0 <= actor <= 1.0
    assert keep.witness["executed accel"] > -0.5


def test_a_broken_supervisory_guarantee_is_confirmed_by_the_agents_shield() -> None:
    from fuzzc.commands.verify import confirm_with_shield

    # A later clip into [0.2, 1] undoes edge_left (steering <= 0 where offset is far_left).
    text = (REPO / "rules" / "steer.fz").read_text()
    rule = "    edge_right: if offset is far_right then steering >= 0\n"
    system = parse(text.replace(rule, rule + "    steering in [0.2, 1]\n"), "steer.fz")
    bounds, discrete, _ = action_bounds(system)
    results = Verifier(system, limits=FAST).supervisory(bounds, discrete)
    verdicts = {r.name: r.verdict for r in results}
    assert verdicts["edge_left (supervisory guarantee)"] == "refuted"
    assert verdicts["edge_right (supervisory guarantee)"] == "proved"
    confirm_with_shield(system, results)
    edge_left = next(r for r in results if r.name.startswith("edge_left"))
    assert edge_left.verdict == "refuted", edge_left.detail
    assert edge_left.detail == "confirmed by FuzzyLayer.shield"
    assert edge_left.witness["executed steering"] == pytest.approx(0.2)


NO_DEFAULT = """\
system gaps
input x [0, 1]
    term mid triangle(0, 0.5, 1)
end
output y [0, 1]
    term one constant(1)
    defuzzifier weighted_average
    default nan
end
rules r
    if x is mid then y is one
end
safety
    y <= 1
end
"""


def test_an_output_that_may_be_nan_refutes_a_limit_at_the_universes_edge() -> None:
    system = _system(NO_DEFAULT)
    verifier = Verifier(system, limits=FAST)
    (limit,) = verifier.safety()
    assert limit.verdict == "refuted"
    assert limit.counterexample in ({"x": 0.0}, {"x": 1.0})  # where no rule fires
    y = compile_system(system, "exact")(_row(system, limit.counterexample))
    assert math.isnan(float(y[0, 0])) and math.isnan(limit.witness["executed y"])
    ranges = verifier.output_range("y")
    assert ranges.may_be_nan and ranges.bounds is not None
    assert ranges.bounds.lo == pytest.approx(1.0) and ranges.bounds.hi == pytest.approx(1.0)


def test_the_fixed_file_is_proved_throughout() -> None:
    system = _system(FIXED)
    verifier = Verifier(system, limits=FAST)
    results = verifier.safety() + verifier.supervisory({"accel": (-1.0, 1.0)})
    assert [r.verdict for r in results] == ["proved"] * 4
    bound = verifier.bound(Constraint.of(parse_property("if gap is close then accel <= 0")), "p")
    assert bound.verdict == "proved", bound.detail
    assert bound.boxes > 1  # near the condition's 0.5 boundary the box had to be split


# ------------------------------------------------------------------------------ shipped rules


@pytest.mark.parametrize("path", RULES, ids=[p.stem for p in RULES])
def test_every_shipped_safety_section_is_proved(path: Path) -> None:
    system = parse(path.read_text(), str(path))
    verifier = Verifier(system, limits=FAST)
    bounds, discrete, _ = action_bounds(system)
    own = verifier.safety()
    assert len(own) == len(system.safety)
    results = own + verifier.supervisory(bounds, discrete)
    assert bounds is not None  # every shipped file names an environment that gives bounds
    assert all(r.verdict == "proved" for r in results), [(r.name, r.detail) for r in results]


def test_nav_output_ranges_are_proved_and_match_the_samples() -> None:
    system = parse((REPO / "rules" / "nav.fz").read_text(), "nav.fz")
    result = Verifier(system, limits=FAST).output_range("acceleration")
    assert result.verdict == "proved" and result.bounds is not None and result.sampled is not None
    assert result.bounds.lo == pytest.approx(-1.0, abs=1e-6)
    assert result.bounds.hi == pytest.approx(1.0, abs=1e-6)
    assert result.sampled.lo == -1.0 and result.sampled.hi == 1.0


def test_condition_degrees_are_the_controllers_and_the_shields() -> None:
    from fuzzc.agents.controller import with_conditions

    system = parse((REPO / "rules" / "nav.fz").read_text(), "nav.fz")
    conditions = [c.condition for c in system.safety if c.condition is not None]
    g = torch.Generator().manual_seed(3)
    lo = torch.tensor([v.minimum for v in system.inputs], dtype=torch.float64)
    hi = torch.tensor([v.maximum for v in system.inputs], dtype=torch.float64)
    x = lo + (hi - lo) * torch.rand(500, len(lo), generator=g, dtype=torch.float64)
    concrete = Concrete(system)
    controller = compile_system(with_conditions(system), "exact", torch.float64)
    first = system.rule_blocks[0]
    ours = concrete.degrees(conditions, (first.conjunction, first.disjunction), x)
    theirs = controller(x)[:, len(system.outputs) :]
    # the controller compiles learnable sets in their stored (reparametrised) form, a few ulps
    # off the file's numbers, which verify evaluates (verify.fixed)
    learnable = system.learn is not None or any(
        v.learn is not None or any(t.learn is not None for t in v.terms) for v in system.inputs
    )
    atol = 1e-12 if learnable else 0.0
    torch.testing.assert_close(ours, theirs, rtol=0, atol=atol)
    bare = with_conditions(
        ir.FuzzySystem(system.name, system.inputs, system.outputs, (), safety=system.safety)
    )
    shield = compile_system(bare, "exact", torch.float64)(x)[:, len(system.outputs) :]
    torch.testing.assert_close(concrete.degrees(conditions, ("minimum", "maximum"), x), shield)


# ------------------------------------------------------------------------------ command line

runner = CliRunner()


def test_cli_reports_every_property_as_json(tmp_path: Path) -> None:
    broken = tmp_path / "broken.fz"
    broken.write_text(BROKEN)
    result = runner.invoke(
        app,
        [
            "verify",
            str(broken),
            "--json",
            "--time-limit",
            "2",
            "--property",
            "if gap is close then accel <= 0",
        ],
    )
    assert result.exit_code == 1, result.output
    data = json.loads(result.stdout)["files"][0]
    verdicts = {r["property"]: r["verdict"] for r in data["results"]}
    assert verdicts == {
        "range of accel": "proved",
        "keep_distance (rule file)": "refuted",
        "safety 2 (rule file)": "proved",
        "keep_distance (supervisory guarantee)": "refuted",
        "safety 2 (supervisory guarantee)": "proved",
        "if gap is close then accel <= 0": "refuted",
    }
    ranges = data["results"][0]
    assert (
        ranges["bounds"][0] <= ranges["sampled"][0] and ranges["sampled"][1] <= ranges["bounds"][1]
    )
    assert "refuted: keep_distance (rule file)" in result.stderr


def test_cli_box_narrows_the_inputs(tmp_path: Path) -> None:
    fixed = tmp_path / "fixed.fz"
    fixed.write_text(FIXED)
    result = runner.invoke(app, ["verify", str(fixed), "--json", "--box", "gap=6:10"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)["files"][0]
    assert data["box"] == {"gap": [6.0, 10.0]}
    low, high = data["results"][0]["bounds"]
    assert low > 0.0 and high <= 1.0 + 1e-6  # only `far` and a little `close` fire out there


def test_cli_run_shows_which_proofs_learning_lost(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "rules.fz").write_text(FIXED)
    (run / "learned.fz").write_text(BROKEN)  # as if learning had moved the rules this far
    result = runner.invoke(app, ["verify", "--run", str(run), "--json", "--time-limit", "2"])
    assert result.exit_code == 1, result.output
    data = json.loads(result.stdout)
    assert [Path(f["file"]).name for f in data["files"]] == ["rules.fz", "learned.fz"]
    assert data["lost_by_learning"] == [
        "keep_distance (rule file)",
        "keep_distance (supervisory guarantee)",
    ]
    missing = runner.invoke(app, ["verify", "--run", str(tmp_path / "missing")])
    assert missing.exit_code == 1 and "not a run directory" in missing.stderr


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--box", "speed=0:1"], "--box: 'speed' is not an input"),
        (["--box", "gap"], "--box 'gap': expected NAME=LO:HI"),
        (["--box", "gap=3:1"], "expected finite lo <= hi"),
        (["--property", "if gap is close then accel < 0"], "--property"),
        (["--property", "if gap is near then accel <= 0"], "has no term 'near'"),
        (["--property", "speed <= 0"], "'speed' is not an output"),
    ],
)
def test_cli_bad_flags_fail_with_one_line(tmp_path: Path, argv: list[str], message: str) -> None:
    fixed = tmp_path / "fixed.fz"
    fixed.write_text(FIXED)
    result = runner.invoke(app, ["verify", str(fixed), *argv])
    assert result.exit_code == 1
    assert message in result.stderr
    assert "Traceback" not in result.output


def test_a_condition_the_first_block_cannot_evaluate_is_refused_up_front() -> None:
    """Hypothesis found it: `or` in a condition, `disjunction none` in the first block. The
    verifier crashed halfway through its search; now it and the controller refuse it at once."""
    from fuzzc.agents.controller import with_conditions

    text = BROKEN.replace("rules drive\n", "rules drive\n    disjunction none\n").replace(
        "if gap is close then accel <= -0.5", "if gap is close or gap is far then accel <= -0.5"
    )
    system = parse(text, "broken.fz")
    for build in (Verifier, with_conditions):
        with pytest.raises(FuzzcError, match="uses 'or' but rule block 'drive'") as caught:
            build(system)
        assert caught.value.span is not None and caught.value.span.line == 22

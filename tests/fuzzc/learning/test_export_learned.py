"""export-learned: same printer, new numbers, exact round trip, rounding and simplify reports."""

from __future__ import annotations

from pathlib import Path

import torch
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from fuzzc.cli import app
from fuzzc.compiler.compile import compile_system
from fuzzc.language.parser import parse
from fuzzc.language.printer import to_text
from fuzzc.learning.export import export_checkpoint, export_text, learned_system, round_learned
from fuzzc.learning.fit import FitConfig, fit, make_dataset
from tests.fuzzc.strategies import systems

RULES = """# a comment the learned file keeps
system ramp "y = x^2 from three sets"
input x [0, 1] learn
    term low    gaussian(0, 0.2)
    term medium gaussian(0.5, 0.2)   # trailing comment
    term high   gaussian(1, 0.2) fixed
end
output y [0, 1] learn
    term small  constant(0.5)
    term middle constant(0.5)
    term large  constant(0.5)
    defuzzifier weighted_average takagi_sugeno
    default 0
end
rules shape
    if x is low then y is small with 0.9 learn
    if x is medium then y is middle
    if x is high then y is large
end
"""


def _points(system, n: int = 200, seed: int = 0) -> torch.Tensor:  # type: ignore[no-untyped-def]
    from fuzzc.learning.export import uniform_sample

    return uniform_sample(system, n, seed)


def _trained(tmp_path: Path, epochs: int = 40):  # type: ignore[no-untyped-def]
    system = parse(RULES)
    xs = [i / 39 for i in range(40)]
    data = make_dataset(system, ["x", "y"], [[x, x * x] for x in xs], ["y"])
    config = FitConfig(epochs=epochs, lr=0.05, patience=1000, val_fraction=0.0)
    return fit(system, data, config, run_dir=tmp_path / "run", source=RULES)


def _outputs(module, points: torch.Tensor) -> torch.Tensor:  # type: ignore[no-untyped-def]
    with torch.no_grad():
        return module(points.to(module.previous_outputs.dtype)).double()


def _starts_inside_its_bounds(system) -> bool:  # type: ignore[no-untyped-def]
    """Whether every learnable value starts inside its declared `learn within` bounds.

    The compiler widens bounds to take in a value that starts outside them, so such a value
    re-encodes differently once it has learned its way back inside; the checker's business.
    """
    for variable in (*system.inputs, *system.outputs):
        for term in variable.terms:
            learn = system.term_learn(variable, term)
            if learn.enabled and learn.bounds is not None:
                lo, hi = learn.bounds
                if any(not lo <= p <= hi for p in term.params):
                    return False
    for _, rule in system.rules():
        learn = system.weight_learn(rule)
        lo, hi = learn.bounds or (0.0, 1.0)
        if learn.enabled and not lo <= rule.weight <= hi:
            return False
    return True


@settings(max_examples=30, suppress_health_check=[HealthCheck.filter_too_much])
@given(system=systems(max_inputs=2, max_terms=3, max_rules=4), seed=st.integers(0, 2**16))
def test_exported_text_reproduces_the_perturbed_module(system, seed: int) -> None:  # type: ignore[no-untyped-def]
    points = _points(system)
    try:
        module = compile_system(system, mode="smooth", dtype=torch.float64)
        _outputs(module, points)
        parse(to_text(system))
    except Exception:
        # Compiling, evaluating and printing generated systems are tested in test_compile.py
        # and test_printer.py; this test is about exporting learned values, so it only takes
        # systems those steps already handle.
        assume(False)
    assume(_starts_inside_its_bounds(system))
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for parameter in module.parameters():
            parameter.add_(
                0.3 * torch.randn(parameter.shape, generator=generator, dtype=parameter.dtype)
            )
    learned = learned_system(module)
    text = export_text(system, learned).text
    recompiled = compile_system(parse(text), mode="smooth", dtype=torch.float64)
    before, after = _outputs(module, points), _outputs(recompiled, points)
    assert torch.allclose(before, after, atol=1e-6, rtol=0, equal_nan=True)


def test_checkpoint_export_keeps_structure_comments_and_outputs(tmp_path: Path) -> None:
    result = _trained(tmp_path)
    exported = export_checkpoint(tmp_path / "run")
    assert exported.text.startswith("# a comment the learned file keeps\n")
    assert "# trailing comment" in exported.text
    assert "gaussian(1, 0.2) fixed" in exported.text  # fixed numbers print as written
    learned = parse(exported.text)
    assert [t.name for t in learned.input("x").terms] == ["low", "medium", "high"]
    assert learned != parse(RULES)
    points = _points(learned)
    recompiled = compile_system(learned, mode="smooth", dtype=torch.float32)
    assert torch.allclose(_outputs(result.module, points), _outputs(recompiled, points), atol=1e-6)
    assert exported.warnings == []


def test_digits_round_and_report_the_largest_change(tmp_path: Path) -> None:
    _trained(tmp_path)
    full = export_checkpoint(tmp_path / "run")
    rounded = export_checkpoint(tmp_path / "run", digits=2)
    medium = parse(rounded.text).input("x").term("medium").params
    assert all(float(f"{p:.2g}") == p for p in medium)
    assert parse(full.text).input("x").term("medium").params != medium
    (line,) = [r for r in rounded.report if r.startswith("--digits 2")]
    largest = float(line.split("largest output change ")[1].split()[0])
    assert 0 < largest < 0.1


def test_round_learned_leaves_fixed_numbers_alone() -> None:
    system = parse(RULES.replace("gaussian(0, 0.2)", "gaussian(0.123456, 0.2)"))
    rounded = round_learned(system, 2)
    assert rounded.input("x").term("low").params == (0.12, 0.2)
    assert rounded.input("x").term("high") == system.input("x").term("high")


def test_swapped_sets_are_flagged_in_the_file() -> None:
    system = parse(RULES)
    swapped = parse(RULES.replace("gaussian(0, 0.2)", "gaussian(0.7, 0.2)"))
    exported = export_text(system, swapped)
    assert len(exported.warnings) == 1
    assert exported.text.startswith("# warning (fuzzc fit): x: sets 'low' and 'medium' swapped")
    assert parse(exported.text) == swapped  # the warning is a comment: the file still parses


def test_export_learned_command(tmp_path: Path) -> None:
    _trained(tmp_path)
    out = tmp_path / "learned.fz"
    runner = CliRunner()
    result = runner.invoke(
        app, ["export-learned", str(tmp_path / "run"), "-o", str(out), "--digits", "3"]
    )
    assert result.exit_code == 0, result.output
    assert "--digits 3: largest output change" in result.output
    assert parse(out.read_text()).name == "ramp"
    result = runner.invoke(app, ["export-learned", str(tmp_path / "nothing"), "-o", str(out)])
    assert result.exit_code == 1 and "no such checkpoint" in result.output


def test_simplify_on_export_reports_changes_and_cost(tmp_path: Path) -> None:
    _trained(tmp_path)
    from fuzzc.learning.simplify import SimplifyConfig

    exported = export_checkpoint(tmp_path / "run", simplify_config=SimplifyConfig(similarity=0.1))
    assert any(r.startswith("simplify: merged sets") for r in exported.report)
    assert any("output change" in r for r in exported.report)
    assert len(parse(exported.text).input("x").terms) < 3


def test_numbers_the_checker_refuses_are_flagged() -> None:
    system = parse(RULES)
    broken = parse(RULES.replace("gaussian(0.5, 0.2)", "gaussian(0.5, -0.2)"))
    exported = export_text(system, broken)
    assert any("do not pass `fuzzc check`: " in w and "sigma" in w for w in exported.warnings)
    assert "# warning (fuzzc fit): the learned rules do not pass" in exported.text


def test_comments_that_cannot_be_read_back_are_reported_not_dropped_silently() -> None:
    system = parse(RULES)
    kept = export_text(system, system, source=RULES)
    assert kept.text.startswith("# a comment the learned file keeps\n")
    assert not [line for line in kept.report if line.startswith("comments:")]
    broken = export_text(system, system, source=RULES + "\nthis is not fz (\n")
    assert "# a comment" not in broken.text
    (note,) = [line for line in broken.report if line.startswith("comments:")]
    assert note.startswith("comments: the source's comments were left out (") and "\n" not in note

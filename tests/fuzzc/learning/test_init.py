"""fuzzc init: a readable starting rule file from a CSV, for `fuzzc check` and `fuzzc fit`."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from fuzzc.api import load_system
from fuzzc.cli import app
from fuzzc.errors import FuzzcError
from fuzzc.learning.init import fuzzy_c_means, initial_rules, set_names


def _surface(n: int = 200, seed: int = 0) -> tuple[list[str], list[list[float]]]:
    rng = random.Random(seed)
    rows = []
    for _ in range(n):
        a, b = rng.uniform(-2, 2), rng.uniform(0, 5)
        rows.append([a, b, math.sin(a) * b + 0.1 * b * b])
    return ["a", "b", "y"], rows


def _csv(path: Path, header: list[str], rows: list[list[float]]) -> Path:
    lines = [",".join(header), *(",".join(repr(v) for v in row) for row in rows)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_grid_places_named_sets_evenly_over_the_data() -> None:
    system_text = initial_rules(*_surface(), target="y", terms=3)
    from fuzzc.language.parser import parse

    system = parse(system_text)
    a = system.input("a")
    assert [t.name for t in a.terms] == ["low", "medium", "high"]
    means = [t.params[0] for t in a.terms]
    assert means == sorted(means)
    assert means[1] - means[0] == pytest.approx(means[2] - means[1], rel=1e-5)
    header, rows = _surface()
    lo, hi = min(r[0] for r in rows), max(r[0] for r in rows)
    assert a.minimum == pytest.approx(lo - 0.05 * (hi - lo), rel=1e-5)
    assert len(system.rule_blocks[0].rules) == 9
    assert all(t.kind == "linear" for t in system.output("y").terms)


def test_cluster_gives_one_rule_per_cluster_with_sets_in_order() -> None:
    from fuzzc.language.parser import parse

    system = parse(initial_rules(*_surface(), target="y", terms=4, method="cluster"))
    assert len(system.rule_blocks[0].rules) == 4
    for variable in system.inputs:
        assert [t.name for t in variable.terms] == list(set_names(4))
        means = [t.params[0] for t in variable.terms]
        assert means == sorted(means)
        assert all(variable.minimum <= m <= variable.maximum for m in means)


def test_fuzzy_c_means_finds_two_separated_blobs() -> None:
    generator = torch.Generator().manual_seed(0)
    blob = torch.randn(50, 2, generator=generator, dtype=torch.float64) * 0.1
    points = torch.cat([blob + 3.0, blob - 3.0])
    centres, u = fuzzy_c_means(points, 2, seed=0)
    found = sorted(float(c[0]) for c in centres)
    assert found == pytest.approx([-3.0, 3.0], abs=0.05)
    assert torch.allclose(u.sum(dim=1), torch.ones(100, dtype=torch.float64))


def test_names_for_any_count() -> None:
    assert set_names(2) == ("low", "high")
    assert set_names(5) == ("very_low", "low", "medium", "high", "very_high")
    assert set_names(9)[0] == "lowest" and set_names(9)[-1] == "highest"
    assert len(set(set_names(9))) == 9


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"target": "z"}, "no column 'z'"),
        ({"target": "y", "inputs": ["a", "q"]}, "no column 'q'"),
        ({"target": "y", "terms": 0}, "--terms"),
        ({"target": "y", "method": "tree"}, "unknown method"),
        ({"target": "y", "terms": 20}, "rules"),
    ],
)
def test_bad_settings_name_the_flag(settings: dict, message: str) -> None:
    header, rows = _surface(20)
    if settings.get("terms") == 20:
        header, rows = ["a", "b", "c", "y"], [[*r[:2], r[0], r[2]] for r in rows]
    with pytest.raises(FuzzcError, match=message):
        initial_rules(header, rows, **settings)


def test_a_keyword_column_is_a_clear_error() -> None:
    header, rows = _surface(20)
    with pytest.raises(FuzzcError, match="not make a valid rule file"):
        initial_rules(["end", "b", "y"], rows, target="y")


def test_init_then_fit_end_to_end(tmp_path: Path) -> None:
    """A CSV the test makes; init, check, fit; the learned file predicts held-out rows well."""
    header, rows = _surface(200, seed=0)
    data = _csv(tmp_path / "train.csv", header, rows)
    start, learned = tmp_path / "start.fz", tmp_path / "learned.fz"
    runner = CliRunner()
    made = runner.invoke(app, ["init", str(data), "-t", "y", "--terms", "3", "-o", str(start)])
    assert made.exit_code == 0, made.output
    assert "init: 9 rules" in made.output
    assert runner.invoke(app, ["check", str(start)]).exit_code == 0
    args = ["fit", str(start), str(data), "-t", "y", "-o", str(learned), "--epochs", "60", "-q"]
    fitted = runner.invoke(app, args)
    assert fitted.exit_code == 0, fitted.output
    assert "fit (hybrid)" in fitted.output
    module = load_system(learned)
    from fuzzc.compiler.compile import compile_system

    _, test_rows = _surface(300, seed=1)
    x = torch.tensor([r[:2] for r in test_rows], dtype=torch.float32)
    y = torch.tensor([r[2] for r in test_rows])
    with torch.no_grad():
        prediction = compile_system(module, mode="smooth")(x)[:, 0]
    rmse = float(((prediction - y) ** 2).mean().sqrt())
    assert rmse < BAR, rmse
    # the flat start predicts the mean: the fit must be far better than that
    assert rmse < 0.05 * float(y.std())
    for variable in module.inputs:  # still readable: the names still describe the places
        means = [t.params[0] for t in variable.terms]
        assert means == sorted(means)
        assert all(variable.minimum <= m <= variable.maximum for m in means)
    moved = runner.invoke(app, ["diff", str(start), str(learned)])
    assert moved.exit_code == 0 and "moved" in moved.output


# Measured: test RMSE 0.0188 on this data (0.0217 and 0.0187 with training seeds 1 and 2), with
# the target's spread 2.40; the bar leaves room for float rounding across platforms.
BAR = 0.03

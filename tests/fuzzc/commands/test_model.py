"""CLI: fuzzc compile / eval / plot / conform."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from fuzzc.cli import app
from fuzzc.compiler.compile import load_artifact

REFERENCE = Path(__file__).resolve().parents[3].parent / "shared" / "reference" / "fuzzylite"

TIPPER = """\
Engine: tipper
InputVariable: service
  range: 0 10
  term: poor Gaussian 0 1.5
  term: good Gaussian 5 1.5
  term: excellent Gaussian 10 1.5
InputVariable: food
  range: 0 10
  term: rancid Trapezoid 0 0 1 3
  term: delicious Trapezoid 7 9 10 10
OutputVariable: tip
  range: 0 30
  aggregation: Maximum
  defuzzifier: Centroid 1000
  default: nan
  term: cheap Triangle 0 5 10
  term: average Triangle 10 15 20
  term: generous Triangle 20 25 30
RuleBlock: rules
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if service is poor or food is rancid then tip is cheap
  rule: if service is good then tip is average
  rule: if service is excellent or food is delicious then tip is generous
"""

runner = CliRunner()


@pytest.fixture
def tipper(tmp_path: Path) -> Path:
    path = tmp_path / "tipper.fll"
    path.write_text(TIPPER)
    return path


def test_compile_writes_an_artifact_and_a_summary(tipper: Path, tmp_path: Path) -> None:
    out = tmp_path / "out" / "tipper.pt"
    result = runner.invoke(app, ["compile", str(tipper), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "inputs" in result.output and "learnable" in result.output
    module = load_artifact(out)
    assert module.input_names == ("service", "food")


def test_eval_with_set_prints_full_precision_csv(tipper: Path) -> None:
    result = runner.invoke(app, ["eval", str(tipper), "--set", "service=1", "--set", "food=2"])
    assert result.exit_code == 0, result.output
    header, row = result.output.strip().splitlines()
    assert header == "service,food,tip"
    values = [float(v) for v in row.split(",")]
    assert values[:2] == [1.0, 2.0] and values[2] == pytest.approx(5.5539, abs=1e-4)
    assert len(row.split(",")[2]) > 10  # repr, not rounded


def test_eval_matlab_samples(tipper: Path) -> None:
    args = ["eval", str(tipper), "--set", "service=7", "--set", "food=8", "--samples", "101"]
    result = runner.invoke(app, args)
    assert float(result.output.strip().splitlines()[1].split(",")[2]) == pytest.approx(
        20.3414, abs=1e-4
    )


def test_eval_with_input_csv_and_output_file(tipper: Path, tmp_path: Path) -> None:
    points = tmp_path / "points.csv"
    points.write_text("food,service\n2,1\n8,7\n")
    out = tmp_path / "y.csv"
    args = ["eval", str(tipper), "--input", str(points), "-o", str(out), "--mode", "smooth"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    lines = out.read_text().splitlines()
    assert lines[0] == "service,food,tip" and lines[1].startswith("1.0,2.0,")
    assert len(lines) == 3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "servic=1", "--set", "food=2"], "--set servic: no input named 'servic'"),
        (["--set", "service=1"], "--set: missing a value for food"),
        (["--set", "service=x", "--set", "food=1"], "is not a number"),
        ([], "nothing to evaluate"),
    ],
)
def test_eval_errors_name_the_flag(tipper: Path, args: list[str], message: str) -> None:
    result = runner.invoke(app, ["eval", str(tipper), *args])
    assert result.exit_code == 1
    assert message in result.output
    assert "Traceback" not in result.output


def test_eval_input_with_unknown_column(tipper: Path, tmp_path: Path) -> None:
    points = tmp_path / "p.csv"
    points.write_text("service,drink\n1,2\n")
    result = runner.invoke(app, ["eval", str(tipper), "--input", str(points)])
    assert result.exit_code == 1 and "unknown column 'drink'" in result.output


def test_a_malformed_file_gives_one_located_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.fll"
    path.write_text(TIPPER.replace("Gaussian 5 1.5", "Gausian 5 1.5"))
    result = runner.invoke(app, ["eval", str(path), "--set", "service=1", "--set", "food=1"])
    assert result.exit_code == 1
    assert f"{path}:5:" in result.output and "unknown term type 'Gausian'" in result.output


def test_plot_writes_a_png(tipper: Path, tmp_path: Path) -> None:
    out = tmp_path / "mf.png"
    result = runner.invoke(app, ["plot", str(tipper), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_conform_passes_and_fails_with_exit_codes(tmp_path: Path) -> None:
    if not REFERENCE.is_dir():
        pytest.skip(f"reference data not found at {REFERENCE}")
    good = tmp_path / "good"
    good.mkdir()
    for name in ("triangle", "gaussian"):
        for suffix in (".fll", ".fld"):
            (good / f"{name}{suffix}").write_text(
                (REFERENCE / "terms" / f"{name}{suffix}").read_text()
            )
    result = runner.invoke(app, ["conform", str(good), "--rows", "50"])
    assert result.exit_code == 0, result.output
    assert "2/2 systems pass" in result.output
    (good / "gaussian.fld").write_text((REFERENCE / "terms" / "triangle.fld").read_text())
    result = runner.invoke(app, ["conform", str(good)])
    assert result.exit_code == 1 and "1/2 systems pass" in result.output
    assert torch.__version__  # torch stays importable after the CLI ran

"""`fuzzc bench FILE`: a table of batch rates and one-row latencies; bad input is one line."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc.cli import app

ROOT = Path(__file__).resolve().parents[3]
runner = CliRunner()


def test_bench_prints_rates_and_latencies_for_both_modes() -> None:
    result = runner.invoke(
        app,
        [
            "bench",
            str(ROOT / "rules" / "tipper.fz"),
            "--points",
            "3000",
            "--rows",
            "30",
            "--seconds",
            "0.5",
        ],  # fmt: skip
    )
    assert result.exit_code == 0, result.output
    for label in ("exact float64", "smooth float32", "smooth float64"):
        line = next(line for line in result.output.splitlines() if label in line)
        cells = [c.strip() for c in line.split("│") if c.strip()]
        rate, measured, median, p90 = cells[1:5]
        assert float(rate.replace(",", "")) > 0 and measured == "3,000"
        assert 0 < float(median) <= float(p90)


def test_bench_says_when_smooth_mode_cannot_compile_the_system(tmp_path: Path) -> None:
    chained = ROOT.parent / "shared" / "reference" / "fuzzylite" / "mamdani" / "laundry.fll"
    if not chained.exists():  # the reference set sits beside the repository
        pytest.skip(f"reference data not found at {chained}")
    result = runner.invoke(app, ["bench", str(chained), "--points", "500", "--rows", "5"])
    assert result.exit_code == 0, result.output
    assert "n/a (smooth mode cannot read the output" in result.output


def test_bench_refuses_bad_input_in_one_line(tmp_path: Path) -> None:
    missing = runner.invoke(app, ["bench", str(tmp_path / "none.fz")])
    assert missing.exit_code == 1
    assert "none.fz" in missing.output and "Traceback" not in missing.output
    zero = runner.invoke(app, ["bench", str(ROOT / "rules" / "tipper.fz"), "--points", "0"])
    assert zero.exit_code == 1 and "--points: need at least 1" in zero.output

"""`fuzzc experiment` on the tiny configuration: the report, resuming, half-written runs,
Ctrl-C, and the Ray backend giving the local backend's table."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc.cli import app

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "examples" / "experiments" / "tiny.toml"
VARIANTS = ("drl", "rules", "advisory-additive", "supervisory")
runner = CliRunner()


def run(out: Path, *extra: str) -> str:
    result = runner.invoke(app, ["experiment", str(TINY), "--out", str(out), "-q", *extra])
    assert result.exit_code == 0, result.output
    return result.output


def table(out: Path) -> str:
    text = (out / "RESULTS.md").read_text(encoding="utf-8")
    return "\n".join(line for line in text.splitlines() if line.startswith("|"))


def markers(out: Path) -> dict[str, float]:
    return {str(p.relative_to(out)): p.stat().st_mtime_ns for p in out.glob("runs/**/run.json")}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("experiment") / "tiny"
    output = run(out)
    assert "8 runs (8 run now, 0 already finished)" in output
    return out


def test_the_report_holds_the_table_and_the_plots(tiny: Path) -> None:
    text = (tiny / "RESULTS.md").read_text(encoding="utf-8")
    assert "| task / metric | drl | rules | advisory-additive | supervisory |" in text
    assert re.search(r"\| failure \| [\d.]+ \[[\d.]+, [\d.]+\] \|", text)
    for row in ("sample efficiency vs drl (failure)", "robustness (shift / no shift;", "rules /"):
        assert f"| {row}" in text
    assert "| P(better than drl) | (reference) |" in text
    assert "- command: `fuzzc experiment" in text and "wall time" in text and "torch" in text
    data = json.loads((tiny / "results.json").read_text(encoding="utf-8"))
    assert {(c["task"], c["variant"]) for c in data["cells"]} == {("cartpole", v) for v in VARIANTS}
    assert len(data["runs"]) == 8
    plots = {p.name for p in (tiny / "plots").iterdir()}
    assert {"curves_cartpole.png", "shift_cartpole.png", "profiles.png"} <= plots
    assert "mf_cartpole_advisory-additive.png" in plots
    assert all((tiny / "plots" / p).read_bytes()[:4] == b"\x89PNG" for p in plots)
    # The rules need no training: eight runs, each with its curve from step 0.
    curve = (tiny / "runs/cartpole/drl/seed1/evaluations.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in curve[1:]] == ["0", "128", "256"]


def test_a_second_run_trains_nothing(tiny: Path) -> None:
    before, table_before = markers(tiny), table(tiny)
    output = run(tiny)
    assert "8 runs (0 run now, 8 already finished)" in output
    assert markers(tiny) == before
    assert table(tiny) == table_before


def test_half_written_runs_are_resumed_or_completed(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy"
    shutil.copytree(tiny, out)
    # Trained but not yet evaluated with the shift: only that evaluation runs.
    evaluated = out / "runs/cartpole/drl/seed0"
    (evaluated / "run.json").unlink()
    (evaluated / "evaluation_shift.json").unlink()
    # Killed during training: no final evaluation yet, a checkpoint of the same settings.
    resumed = out / "runs/cartpole/advisory-additive/seed1"
    for name in ("run.json", "evaluation.json", "evaluation_shift.json"):
        (resumed / name).unlink()
    output = run(out)
    assert "8 runs (2 run now, 6 already finished)" in output
    assert json.loads((evaluated / "run.json").read_text())["done"] == "evaluated"
    assert json.loads((resumed / "run.json").read_text())["done"] == "resumed"
    assert table(out) == table(tiny)


def test_ctrl_c_stops_cleanly_and_the_rerun_resumes(tmp_path: Path) -> None:
    out = tmp_path / "stopped"
    command = [sys.executable, "-m", "fuzzc.cli", "experiment", str(TINY), "--out", str(out)]
    process = subprocess.Popen(
        [*command, "--workers", "2", "-q"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's Ctrl-C reaches it
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob("runs/**/run.json")):
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("interrupted: "), stderr
    finished = len(list(out.glob("runs/**/run.json")))
    assert 1 <= finished < 8
    result = runner.invoke(app, ["experiment", str(TINY), "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    assert f"({8 - finished} run now, {finished} already finished)" in result.output


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
def test_ray_gives_the_local_table(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "ray"
    run(out, "--backend", "ray", "--workers", "2")
    assert table(out) == table(tiny)


def test_an_out_that_cannot_be_made_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("keep me")
    result = runner.invoke(app, ["experiment", str(TINY), "--out", str(tmp_path / "file" / "x")])
    assert result.exit_code == 1, result.output
    assert "cannot write there" in result.output and "Traceback" not in result.output
    assert (tmp_path / "file").read_text() == "keep me"

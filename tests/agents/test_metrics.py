"""metrics.csv and, when tensorboard is installed, the same scalars in TensorBoard event files."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from fuzzc.agents.common import MetricsLog


def read_events(directory: Path) -> dict[str, list[tuple[int, float]]]:
    accumulator_module = pytest.importorskip(
        "tensorboard.backend.event_processing.event_accumulator",
        reason="tensorboard is not installed (pip install 'fuzzc[tensorboard]')",
    )
    accumulator = accumulator_module.EventAccumulator(str(directory))
    accumulator.Reload()
    return {
        tag: [(e.step, e.value) for e in accumulator.Scalars(tag)]
        for tag in accumulator.Tags()["scalars"]
    }


def test_the_csv_keeps_every_row_and_the_union_of_columns(tmp_path: Path) -> None:
    log = MetricsLog(tmp_path / "metrics.csv")
    log.append({"step": 10, "return_mean": 1.5})
    log.append({"step": 20, "return_mean": 2.5, "lambda": 0.75})
    log.close()
    with (tmp_path / "metrics.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["step"] for r in rows] == ["10", "20"]
    assert rows[0]["lambda"] == "" and rows[1]["lambda"] == "0.75"


def test_event_files_hold_the_csv_scalars(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard", reason="tensorboard is not installed")
    log = MetricsLog(tmp_path / "metrics.csv")
    log.append({"step": 512, "return_mean": 21.0, "policy_loss": -0.25, "note": "text"})
    log.append({"step": 1024, "return_mean": float("nan"), "policy_loss": 0.5})
    log.close()
    scalars = read_events(tmp_path / "tensorboard" / "metrics")
    assert set(scalars) == {"return_mean", "policy_loss"}  # numbers only; step is the axis
    assert scalars["policy_loss"] == [(512, -0.25), (1024, 0.5)]
    assert scalars["return_mean"][0] == (512, 21.0) and math.isnan(scalars["return_mean"][1][1])


def test_a_resumed_log_purges_the_events_past_its_checkpoint(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard", reason="tensorboard is not installed")
    path = tmp_path / "metrics.csv"
    killed = MetricsLog(path)
    for step, value in ((100, 1.0), (200, 2.0), (300, 3.0)):
        killed.append({"step": step, "value": value})
    killed.close()
    resumed = MetricsLog(path, resume_step=200)  # the checkpoint covered step 200
    resumed.append({"step": 300, "value": 30.0})
    resumed.close()
    assert read_events(tmp_path / "tensorboard" / "metrics")["value"] == [
        (100, 1.0),
        (200, 2.0),
        (300, 30.0),
    ]
    fresh = MetricsLog(path)  # a new run in the same directory starts its events afresh
    fresh.append({"step": 50, "value": 5.0})
    fresh.close()
    assert read_events(tmp_path / "tensorboard" / "metrics")["value"] == [(50, 5.0)]

"""`fuzzc run`: the metrics table, and one red message (exit 1) for every user error."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc.cli import app

pytest.importorskip("fuzzc.language.check")  # `fuzzc run` loads rules through the checker

RULES = Path(__file__).resolve().parents[3] / "rules"
runner = CliRunner()


def test_run_prints_the_metrics_table() -> None:
    result = runner.invoke(app, ["run", str(RULES / "control.fz"), "--episodes", "2"])
    assert result.exit_code == 0, result.output
    assert "fuzzc/DriftCartPole-v0" in result.output
    for metric in ("return", "failure", "length", "recovery_steps"):
        assert metric in result.output
    assert "500.000" in result.output


def test_run_with_a_shift_and_an_explicit_env() -> None:
    result = runner.invoke(
        app,
        [
            "run",
            str(RULES / "control.fz"),
            "--env",
            "fuzzc/DriftCartPole-v0",
            "-n",
            "1",
            "--shift",
            "abrupt",
            "--seed",
            "3",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "shift=abrupt" in result.output and "seeds 3..3" in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "fuzzc/NoSuchEnv-v0"], "unknown environment"),
        (["--env", "fuzzc/ClusterAlloc-v0"], "does not have"),
        (["--episodes", "0"], "--episodes"),
    ],
)
def test_user_errors_are_one_message_and_exit_1(args: list[str], message: str) -> None:
    result = runner.invoke(app, ["run", str(RULES / "control.fz"), *args])
    assert result.exit_code == 1
    assert message in result.output
    assert "Traceback" not in result.output


def test_missing_file_is_reported(tmp_path: Path) -> None:
    result = runner.invoke(app, ["run", str(tmp_path / "absent.fz")])
    assert result.exit_code == 1 and "cannot read" in result.output


def test_output_writes_every_episode_as_json(tmp_path: Path) -> None:
    import json

    out = tmp_path / "runs" / "cartpole.json"
    result = runner.invoke(app, ["run", str(RULES / "control.fz"), "-n", "2", "-o", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["env_id"] == "fuzzc/DriftCartPole-v0" and len(data["episodes"]) == 2
    assert data["episodes"][0]["recovery_steps"] is None  # NaN (no shift) is written as null
    assert data["summary"]["length"] == {"mean": 500.0, "std": 0.0, "episodes": 2}


def test_envs_lists_every_environment_with_its_features() -> None:
    from fuzzc.environments import FEATURES

    result = runner.invoke(app, ["envs"], env={"COLUMNS": "250"})
    assert result.exit_code == 0, result.output
    for env_id, features in FEATURES.items():
        assert env_id in result.output and features[0] in result.output
    assert "0: acceleration" in result.output

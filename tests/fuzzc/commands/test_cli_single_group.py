"""`fuzzc NAME` builds only NAME's group: a group of one command must still read NAME as the
command, not as its first argument (Typer runs a lone command as the app itself)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc import cli

TINY = Path(__file__).parents[3] / "examples" / "experiments" / "tiny.toml"


@pytest.mark.parametrize("command", ["experiment", "verify", "export-policy", "bench"])
def test_a_group_of_one_command_keeps_the_command_name(command: str) -> None:
    app = cli._app_for(["fuzzc", command])
    result = CliRunner().invoke(app, [command, "--help"])
    assert result.exit_code == 0, result.output
    usage = next(line.strip() for line in result.output.splitlines() if "Usage:" in line)
    assert usage.startswith(f"Usage: fuzzc {command} [OPTIONS]"), usage


def test_experiment_dry_run_through_its_own_group(tmp_path: Path) -> None:
    app = cli._app_for(["fuzzc", "experiment"])
    args = ["experiment", str(TINY), "--dry-run", "--out", str(tmp_path / "x")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "1 tasks x 4 variants x 2 seeds = 8 runs" in result.output

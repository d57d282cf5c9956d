"""`--help` on every command: exits 0, flags show no placeholder, lists name their values."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from fuzzc.cli import app

runner = CliRunner()
COMMANDS = sorted(c.name or c.callback.__name__ for c in app.registered_commands)


def test_every_command_is_listed() -> None:
    assert {"check", "compile", "eval", "fit", "run", "export-learned"} <= set(COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_help(command: str) -> None:
    result = runner.invoke(app, [command, "--help"], env={"COLUMNS": "160"})
    assert result.exit_code == 0, result.output
    assert "Usage:" in result.output
    rows = [line for line in result.output.splitlines() if "--" in line]
    # Typer draws its own --help row; every flag of ours shows no `<bool>`.
    flags = [row for row in rows if "<bool>" in row and "--help" not in row]
    assert not flags, flags
    # Repeatable options name their value (COLUMN, NAME=VALUE), not a Python type.
    assert not [row for row in rows if "list[" in row]


def test_fit_help_names_its_values() -> None:
    result = runner.invoke(app, ["fit", "--help"], env={"COLUMNS": "160"})
    target = next(line for line in result.output.splitlines() if "│" in line and "--target" in line)
    assert "COLUMN" in target and "<" not in target
    resume = next(line for line in result.output.splitlines() if "--resume" in line)
    assert "<" not in resume

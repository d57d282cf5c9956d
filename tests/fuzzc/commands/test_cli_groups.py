"""`fuzzc NAME` builds only NAME's group of commands; the table that says which group that is
stays in step with the groups' own `register`, and the command behaves as in the whole app."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc import cli

COMMANDS_DIR = Path(cli.__file__).parent / "commands"


def _names(app: object) -> list[str]:
    return [command.name for command in app.registered_commands]  # type: ignore[attr-defined]


def test_every_group_is_listed_once() -> None:
    modules = {p.stem for p in COMMANDS_DIR.glob("*.py")} - {"__init__", "common"}
    assert sorted(cli.GROUPS) == sorted(modules)
    assert len(set(cli.GROUPS)) == len(cli.GROUPS)


@pytest.mark.parametrize("group", cli.GROUPS)
def test_the_table_names_each_groups_commands(group: str) -> None:
    listed = [name for name, owner in cli.COMMANDS.items() if owner == group]
    assert _names(cli.build_app((group,))) == listed


def test_the_whole_app_has_every_command_in_the_table_order() -> None:
    assert _names(cli.app) == list(cli.COMMANDS)


@pytest.mark.parametrize("command", list(cli.COMMANDS))
def test_a_command_alone_reads_as_in_the_whole_app(command: str) -> None:
    runner = CliRunner()
    alone = cli.build_app((cli.COMMANDS[command],))
    for args in ([command, "--help"], [command], [command, "--nope", "x.fz"]):
        whole, single = runner.invoke(cli.app, args), runner.invoke(alone, args)
        assert (single.exit_code, single.output) == (whole.exit_code, whole.output)


def test_the_app_for_a_command_line() -> None:
    assert _app_names(["fuzzc", "compile", "x.fz"]) == ["compile", "eval", "plot", "conform"]
    assert _app_names(["fuzzc", "--help"]) == list(cli.COMMANDS)
    assert _app_names(["fuzzc", "compil"]) == list(cli.COMMANDS)  # a typo: suggestions from all
    assert _app_names(["fuzzc"]) == list(cli.COMMANDS)


def _app_names(argv: list[str]) -> list[str]:
    return _names(cli._app_for(argv))

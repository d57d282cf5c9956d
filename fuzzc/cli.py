"""The `fuzzc` command: a thin Typer layer over the Python API.

Each group of commands lives in `fuzzc/commands/` and registers itself here.
"""

from __future__ import annotations

import importlib
import os
import sys
from typing import Any

import typer

from fuzzc.commands.common import begin_main, quick_exit_requested

# The module of each group of commands, in the order `fuzzc --help` lists them.
GROUPS = (
    "language",
    "model",
    "interop",
    "learning",
    "runs",
    "train",
    "experiment",
    "explain",
    "verify",
    "export_policy",
    "bench",
)

# Which group registers each command. `fuzzc NAME ...` imports and builds only NAME's group: the
# other ten modules and Typer's conversion of their commands were 0.05 s of CPU per run. No
# command, `--help` or a typo gets the whole app (tests/fuzzc/commands/test_cli_groups.py keeps
# this table in step with the groups' own `register`).
COMMANDS = {
    "check": "language",
    "fmt": "language",
    "show": "language",
    "compile": "model",
    "eval": "model",
    "plot": "model",
    "conform": "model",
    "import": "interop",
    "export": "interop",
    "init": "learning",
    "fit": "learning",
    "export-learned": "learning",
    "diff": "learning",
    "run": "runs",
    "envs": "runs",
    "train": "train",
    "evaluate": "train",
    "experiment": "experiment",
    "explain": "explain",
    "record": "explain",
    "verify": "verify",
    "export-policy": "export_policy",
    "bench": "bench",
}


def build_app(groups: tuple[str, ...] = GROUPS) -> typer.Typer:
    """The Typer app with the commands of `groups` (modules of fuzzc.commands)."""
    built = typer.Typer(
        name="fuzzc",
        help="Fuzzy rules as a language: check, compile to PyTorch, learn, export, explain.",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
    )
    for group in groups:
        importlib.import_module(f"fuzzc.commands.{group}").register(built)
    # A callback keeps it a group even with one command (Typer runs a lone command as the app
    # itself, and `fuzzc experiment CONFIG` would read `experiment` as the CONFIG argument).
    built.callback()(_group)
    return built


def _group() -> None:
    """Fuzzy rules as a language: check, compile to PyTorch, learn, export, explain."""


def __getattr__(name: str) -> Any:
    if name == "app":  # the whole app, built on first use (`from fuzzc.cli import app`)
        globals()["app"] = whole = build_app()
        return whole
    raise AttributeError(f"module 'fuzzc.cli' has no attribute {name!r}")


def _app_for(argv: list[str]) -> typer.Typer:
    group = COMMANDS.get(argv[1]) if len(argv) > 1 else None
    return build_app((group,)) if group is not None else __getattr__("app")


def main() -> None:
    begin_main()
    try:
        _app_for(sys.argv)()
    except SystemExit as done:
        if not quick_exit_requested() or not isinstance(done.code, int | None):
            raise
        code = done.code or 0
    else:
        if not quick_exit_requested():
            return
        code = 0
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:  # a closed pipe: let Python's own exit report it as usual
        sys.exit(code)
    os._exit(code)  # see fuzzc.commands.common.short_lived


if __name__ == "__main__":
    main()

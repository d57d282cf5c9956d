"""The `fuzzc` command: a thin Typer layer over the Python API.

Each group of commands lives in `fuzzc/commands/` and registers itself here.
"""

from __future__ import annotations

import os
import sys

import typer

from fuzzc.commands import (
    bench,
    experiment,
    explain,
    export_policy,
    interop,
    language,
    learning,
    model,
    runs,
    train,
    verify,
)
from fuzzc.commands.common import begin_main, quick_exit_requested

app = typer.Typer(
    name="fuzzc",
    help="Fuzzy rules as a language: check, compile to PyTorch, learn, export, explain.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for commands in (
    language,
    model,
    interop,
    learning,
    runs,
    train,
    experiment,
    explain,
    verify,
    export_policy,
    bench,
):
    commands.register(app)


def main() -> None:
    begin_main()
    try:
        app()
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

"""The `fuzzc` command: a thin Typer layer over the Python API.

Each group of commands lives in `fuzzc/commands/` and registers itself here.
"""

from __future__ import annotations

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
    app()


if __name__ == "__main__":
    main()

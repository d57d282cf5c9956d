"""What every command shares: error reporting and atomic output files."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated, Any

import typer
from rich.console import Console

from fuzzc.files import write_atomic

__all__ = [
    "Debug",
    "console",
    "err_console",
    "flag",
    "reporting",
    "stdout_write",
    "write_atomic",
]


def flag(*names: str, **settings: Any) -> Any:
    """An on/off option, shown in --help without a value placeholder (Typer prints `<bool>`)."""
    return typer.Option(*names, metavar="", **settings)


Debug = Annotated[bool, flag("--debug", help="Show the traceback of an error.")]

# Piped output (CI logs, `| tee`) gets a wide console so tables are not cut to 80 columns.
_WIDTH = None if sys.stdout.isatty() else int(os.environ.get("COLUMNS", "160"))
console = Console(width=_WIDTH)
err_console = Console(stderr=True, highlight=False, width=_WIDTH)


@contextmanager
def reporting(debug: bool = False) -> Iterator[None]:
    """Turn a FuzzcError into one located red message and exit 1, with no traceback."""
    from fuzzc.errors import FuzzcError

    try:
        yield
    except FuzzcError as err:
        if debug:
            raise
        err_console.print(err.render(), style="red", markup=False)
        raise typer.Exit(1) from None


def stdout_write(text: str) -> None:
    sys.stdout.write(text)
    sys.stdout.flush()

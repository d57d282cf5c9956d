"""What every command shares: error reporting and atomic output files."""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import typer
from rich.console import Console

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


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write a file so that a crash never leaves it half-written: temp file, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data.encode() if isinstance(data, str) else data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def stdout_write(text: str) -> None:
    sys.stdout.write(text)
    sys.stdout.flush()

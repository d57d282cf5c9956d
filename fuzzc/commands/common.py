"""What every command shares: error reporting, input files of any format, atomic output files."""

from __future__ import annotations

import gc
import os
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console

from fuzzc.files import check_writable, write_atomic

if TYPE_CHECKING:
    from fuzzc.ir import FuzzySystem

__all__ = [
    "Debug",
    "EnvKwargs",
    "check_writable",
    "console",
    "begin_main",
    "err_console",
    "flag",
    "load_any",
    "notes_from_warnings",
    "parse_env_kwargs",
    "quick_exit_requested",
    "reporting",
    "short_lived",
    "stdout_write",
    "system_suffix",
    "write_atomic",
]

# What the commands that take "any system" read, by extension; .pt is a compiled artifact.
SYSTEM_SUFFIXES = (".fz", ".fll", ".fis", ".fcl")


def flag(*names: str, **settings: Any) -> Any:
    """An on/off option, shown in --help without a value placeholder (Typer prints `<bool>`)."""
    return typer.Option(*names, metavar="", **settings)


Debug = Annotated[bool, flag("--debug", help="Show the traceback of an error.")]

# Piped output (CI logs, `| tee`) gets a wide console so tables are not cut to 80 columns.
_WIDTH = None if sys.stdout.isatty() else int(os.environ.get("COLUMNS", "160"))
console = Console(width=_WIDTH)
# soft_wrap: a message is one line however long its path; a terminal wraps it, Rich must not.
err_console = Console(stderr=True, highlight=False, width=_WIDTH, soft_wrap=True)


# What `fuzzc.cli.main` knows of this process: it runs one command and ends ("main"), and that
# command asked to end without Python's teardown ("quick_exit").
_PROCESS = {"main": False, "quick_exit": False}


def begin_main() -> None:
    """Called by `fuzzc.cli.main` (the console script) before it runs the command."""
    _PROCESS.update(main=True, quick_exit=False)


def quick_exit_requested() -> bool:
    return _PROCESS["quick_exit"]


@contextmanager
def short_lived() -> Iterator[None]:
    """Run a command's body as the whole of a short process: without the cyclic garbage
    collector, and, under `fuzzc.cli.main`, ending without Python's teardown.

    At 10,000 rules `fuzzc compile` spent 0.3 s of CPU in the collector (importing torch and
    building 200,000 IR records and the module: long-lived objects, scanned again and again;
    the command's peak memory is 331 MB, 346 MB before) and 0.3 s more in tearing down an
    interpreter that imported torch, which nothing a finished command needs:
    its files are written and closed (atomically), and `main` flushes stdout and stderr before
    it ends the process. In-process callers (tests, `typer.testing.CliRunner`) never go through
    `main`: they get the collector back when the body ends, and a normal return.
    Only for commands that start no threads, processes or temporary files.
    """
    enabled = gc.isenabled()
    gc.disable()
    if _PROCESS["main"]:
        _PROCESS["quick_exit"] = True
    try:
        yield
    finally:
        # Under main the process ends next: turning the collector on would only buy one pass
        # over everything the command built.
        if enabled and not _PROCESS["main"]:
            gc.enable()


@contextmanager
def reporting(debug: bool = False) -> Iterator[None]:
    """Turn a FuzzcError into one located red message and exit 1, and Ctrl-C into one line and
    exit 130, with no traceback (commands write their outputs atomically, so an interrupted one
    leaves none half-written; train and experiment say how to resume before this)."""
    from fuzzc.errors import FuzzcError

    try:
        yield
    except FuzzcError as err:
        if debug:
            raise
        err_console.print(err.render(), style="red", markup=False)
        raise typer.Exit(1) from None
    except KeyboardInterrupt:
        if debug:
            raise
        err_console.print("interrupted: nothing more was written", style="red", markup=False)
        raise typer.Exit(130) from None


def stdout_write(text: str) -> None:
    sys.stdout.write(text)
    sys.stdout.flush()


def system_suffix(path: Path, *, artifacts: bool = False) -> str:
    """The extension of a file a command reads as a system, lower-case; an error for others."""
    from fuzzc.errors import FuzzcError

    suffix = path.suffix.lower() or ".fz"  # no extension (/dev/stdin, a pipe): fuzzc's own
    known = (*SYSTEM_SUFFIXES, *((".pt",) if artifacts else ()))
    if suffix not in known:
        raise FuzzcError(
            f"{path}: cannot tell the format from the extension {path.suffix!r}",
            hint=f"this command reads {', '.join(known)} files; rename it to one of those",
        )
    return suffix


def load_any(path: Path, *, artifacts: bool = True) -> FuzzySystem:
    """The IR of any file the CLI accepts (a compiled artifact gives its learned system)."""
    suffix = system_suffix(path, artifacts=artifacts)
    if suffix == ".pt":
        from fuzzc.compiler.compile import load_artifact

        return load_artifact(path).to_ir()
    from fuzzc.interop import load

    return load(path, suffix.lstrip("."))


@contextmanager
def notes_from_warnings() -> Iterator[None]:
    """Print the library's RuntimeWarnings (NaN inputs fall back to defaults) as one clean
    `note:` line each, not Python's warning with a source line."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        yield
    notes = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    others = [w for w in caught if not issubclass(w.category, RuntimeWarning)]
    for warning in others:  # not ours to reword: let Python's filters show them as usual
        warnings.warn_explicit(warning.message, warning.category, warning.filename, warning.lineno)
    for text in dict.fromkeys(" ".join(str(w.message).split()) for w in notes):
        err_console.print(f"note: {text}", style="yellow", markup=False)


EnvKwargs = Annotated[
    list[str] | None,
    typer.Option(
        "--env-kwarg",
        metavar="KEY=VALUE",
        help="KEY=VALUE for gymnasium.make (VALUE as JSON, else text); repeatable.",
    ),
]


def parse_env_kwargs(items: list[str]) -> dict[str, Any]:
    """--env-kwarg KEY=VALUE pairs: VALUE is read as JSON (numbers, lists, objects), else text."""
    import json

    from fuzzc.errors import FuzzcError

    kwargs: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip().isidentifier():
            raise FuzzcError(f"--env-kwarg {item!r}: expected KEY=VALUE")
        try:
            kwargs[key.strip()] = json.loads(text)
        except json.JSONDecodeError:
            kwargs[key.strip()] = text
    return kwargs

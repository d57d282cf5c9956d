"""Reading and writing other tools' formats: FuzzyLite FLL, MATLAB FIS, IEC 61131-7 FCL.

Each format module has `read(text, file) -> FuzzySystem` and `write(system) -> str`; `write`
raises FuzzcError naming the construct (and its line) that the target format cannot express.
normalize repairs what other tools write loosely, convert is import/export with its notes, and
conform evaluates reference systems against fuzzylite's recorded outputs. Imports the language
and (for conform) the compiler, never learning.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from fuzzc.errors import FuzzcError
from fuzzc.ir import FuzzySystem

FORMATS = {"fll": "fuzzc.interop.fll", "fis": "fuzzc.interop.fis", "fcl": "fuzzc.interop.fcl"}


def format_of(path: str | Path, declared: str | None = None) -> str:
    fmt = (declared or Path(path).suffix.lstrip(".")).lower()
    if fmt == "fz":
        return fmt
    if fmt not in FORMATS:
        raise FuzzcError(
            f"{path}: cannot tell the format from the extension {Path(path).suffix!r}",
            hint="name it with --from fll|fis|fcl",
        )
    return fmt


def _module(fmt: str):  # type: ignore[no-untyped-def]
    return importlib.import_module(FORMATS[fmt])


def read_text(
    text: str, fmt: str, file: str = "<string>", *, block: str | None = None
) -> FuzzySystem:
    """`text` in format `fmt` as IR; `block` names the FCL function block to read."""
    if block is None:
        return _module(fmt).read(text, file)
    if fmt != "fcl":
        raise FuzzcError(
            f"{file}: a block name applies to FCL files (several FUNCTION_BLOCKs), not .{fmt}"
        )
    return _module(fmt).read(text, file, block=block)


def write_text(system: FuzzySystem, fmt: str) -> str:
    return _module(fmt).write(system)


def load(path: str | Path, fmt: str | None = None, *, block: str | None = None) -> FuzzySystem:
    """Any supported file (.fz, .fll, .fis, .fcl) as IR; `block` picks an FCL function block."""
    fmt = format_of(path, fmt)
    if fmt == "fz":
        if block is not None:
            raise FuzzcError(f"{path}: a block name applies to FCL files, not .fz")
        from fuzzc.language.source import load_system

        return load_system(path)
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise FuzzcError(f"{path}: cannot read: {err.strerror}") from None
    return read_text(text, fmt, str(path), block=block)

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

from fuzzc.errors import Diagnostic, FuzzcError
from fuzzc.ir import FuzzySystem, Span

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
    text: str,
    fmt: str,
    file: str = "<string>",
    *,
    block: str | None = None,
    notes: list[Diagnostic] | None = None,
) -> FuzzySystem:
    """`text` in format `fmt` as IR; `block` names the FCL function block to read.

    `notes` collects warnings about what the file says loosely (a FIS file's NumInputs that
    disagrees with its sections, ...): the system is still read."""
    options: dict = {}
    if block is not None:
        if fmt != "fcl":
            raise FuzzcError(
                f"{file}: a block name applies to FCL files (several FUNCTION_BLOCKs), not .{fmt}"
            )
        options["block"] = block
    if fmt == "fis":
        options["notes"] = notes
    return _module(fmt).read(text, file, **options)


def decode(data: bytes, file: str, notes: list[Diagnostic] | None = None) -> str:
    """A file's text: UTF-8 (a byte-order mark is dropped), else Windows-1252 or Latin-1.

    MATLAB on Windows writes .fis files in the system's code page: `Posição` arrives as the
    bytes of cp1252, which UTF-8 cannot decode. Those files are read as cp1252 (Latin-1 when
    one of the five bytes cp1252 leaves undefined occurs), with a warning in `notes` saying
    where UTF-8 failed: a file in yet another encoding reads as some other text."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        first = err.start
    try:
        text, encoding = data.decode("cp1252"), "Windows-1252 (cp1252)"
    except UnicodeDecodeError:
        text, encoding = data.decode("latin-1"), "Latin-1"
    line = data.count(b"\n", 0, first) + 1
    column = len(data[data.rfind(b"\n", 0, first) + 1 : first].decode("utf-8", "replace")) + 1
    if notes is not None:
        notes.append(
            Diagnostic(
                "warning",
                f"not UTF-8 (byte 0x{data[first]:02x}); read as {encoding}",
                Span(file, line, column),
                "re-save the file as UTF-8 to be sure of its names",
            )
        )
    return text


def write_text(system: FuzzySystem, fmt: str) -> str:
    return _module(fmt).write(system)


def read_file(
    path: str | Path,
    fmt: str | None = None,
    *,
    block: str | None = None,
    notes: list[Diagnostic] | None = None,
) -> tuple[FuzzySystem, str]:
    """An FLL, FIS or FCL file as IR, and its decoded text (for excerpts in messages).

    The read is bounded (`fuzzc.language.source.MAX_SOURCE_BYTES`); text that is not UTF-8 is
    decoded as `decode` says, with a warning in `notes`."""
    from fuzzc.language.source import read_bytes

    fmt = format_of(path, fmt)
    if fmt not in FORMATS:
        raise FuzzcError(f"{path}: not an FLL, FIS or FCL file")
    text = decode(read_bytes(path), str(path), notes)
    try:
        return read_text(text, fmt, str(path), block=block, notes=notes), text
    except FuzzcError as err:
        if err.source is None:
            err.source = text
        raise


def load(
    path: str | Path,
    fmt: str | None = None,
    *,
    block: str | None = None,
    notes: list[Diagnostic] | None = None,
) -> FuzzySystem:
    """Any supported file (.fz, .fll, .fis, .fcl) as IR; `block` picks an FCL function block,
    `notes` collects warnings about the reading (an encoding guessed, counts that disagree)."""
    fmt = format_of(path, fmt)
    if fmt == "fz":
        if block is not None:
            raise FuzzcError(f"{path}: a block name applies to FCL files, not .fz")

        from fuzzc.language.source import load_system

        return load_system(path)
    return read_file(path, fmt, block=block, notes=notes)[0]

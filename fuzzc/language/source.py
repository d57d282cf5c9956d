"""Reading a `.fz` file from disk into a checked IR: read, decode, parse, check."""

from __future__ import annotations

from pathlib import Path

from fuzzc.errors import CheckFailed, Diagnostic, FuzzcError
from fuzzc.ir import FuzzySystem


def read_source(path: str | Path) -> str:
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise FuzzcError(f"{path}: cannot read: {err.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise FuzzcError(
            f"{path}:{line}: not a text file (invalid UTF-8 at byte {err.start})"
        ) from None


def parse_text(text: str, file: str = "<string>") -> FuzzySystem:
    from fuzzc.language.parser import parse

    return parse(text, file)


def check_system(system: FuzzySystem) -> list[Diagnostic]:
    from fuzzc.language.check import check

    return check(system)


def load_system(path: str | Path, *, allow_warnings: bool = True) -> FuzzySystem:
    """Parse and check a .fz file; raise CheckFailed (all errors, with locations) if it has any."""
    text = read_source(path)
    system = parse_text(text, str(path))
    diagnostics = check_system(system)
    if any(d.severity == "error" for d in diagnostics):
        raise CheckFailed(diagnostics, source=text)
    return system

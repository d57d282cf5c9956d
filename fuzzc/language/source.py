"""Reading a `.fz` file from disk into a checked IR: read, decode, parse, check."""

from __future__ import annotations

from pathlib import Path

from fuzzc.errors import CheckFailed, Diagnostic, FuzzcError
from fuzzc.ir import FuzzySystem

# Rule files and the interchange files beside them are kilobytes (10,000 rules are 0.5 MB):
# anything larger is refused while reading, before it is all in memory (`/dev/zero` never ends).
MAX_SOURCE_BYTES = 64 * 1024 * 1024


def read_bytes(path: str | Path, limit: int = MAX_SOURCE_BYTES) -> bytes:
    """The file's bytes, refusing (with a FuzzcError) any file longer than `limit`."""
    try:
        with open(path, "rb") as handle:
            data = handle.read(limit + 1)
    except OSError as err:
        raise FuzzcError(f"{path}: cannot read: {err.strerror or err}") from None
    if len(data) > limit:
        raise FuzzcError(
            f"{path}: too large to be a rule file (more than {limit // 2**20} MiB)",
            hint="rule files are text of a few kilobytes; is this the right file?",
        )
    return data


def read_source(path: str | Path) -> str:
    """A .fz file's text: at most MAX_SOURCE_BYTES, UTF-8 (a byte-order mark is allowed)."""
    data = read_bytes(path)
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

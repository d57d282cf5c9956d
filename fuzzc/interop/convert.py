"""`fuzzc import` and `fuzzc export` as functions: any supported file to .fz text, and back.

The CLI (fuzzc/commands/interop.py) only parses flags and prints what these return.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, replace
from pathlib import Path

from fuzzc import ir
from fuzzc.errors import Diagnostic, FuzzcError
from fuzzc.interop import FORMATS, fis, format_of, load, write_text
from fuzzc.interop.common import dropped_metadata


@dataclass(frozen=True)
class Imported:
    system: ir.FuzzySystem
    text: str  # canonical .fz
    diagnostics: tuple[Diagnostic, ...]  # what `fuzzc check` will say about it


@dataclass(frozen=True)
class Exported:
    text: str
    dropped: tuple[str, ...]  # fuzzc-only metadata the target format has no place for


def with_samples(system: ir.FuzzySystem, samples: int) -> ir.FuzzySystem:
    """Every integral defuzzifier sampling `samples` points, both ends included (MATLAB's
    evalfis, 101 by default there) instead of fuzzylite's midpoints."""
    if samples < 2:
        raise FuzzcError(f"--samples: need at least 2 points, got {samples}")
    outputs = []
    for output in system.outputs:
        d = output.defuzzifier
        if d is not None and d.kind in ir.INTEGRAL_DEFUZZIFIERS:
            output = replace(
                output, defuzzifier=replace(d, resolution=samples, sampling="linspace")
            )
        outputs.append(output)
    return replace(system, outputs=tuple(outputs))


def import_system(
    path: str | Path,
    fmt: str | None = None,
    samples: int | None = None,
    *,
    block: str | None = None,
) -> Imported:
    """Read an FLL, FIS or FCL file and print it as .fz; `block` names an FCL function block.

    The diagnostics start with the reader's warnings (an encoding guessed, FIS counts that
    disagree with what the file lists), then the checker's."""
    from fuzzc.language.check import check
    from fuzzc.language.printer import to_text

    if fmt is not None and fmt.lower() not in FORMATS:
        raise FuzzcError(f"--from {fmt!r}: not a format import reads", hint="use fll, fis or fcl")
    fmt = format_of(path, fmt)
    if fmt not in FORMATS:
        raise FuzzcError(f"{path}: import reads .fll, .fis or .fcl files, not .{fmt}")
    notes: list[Diagnostic] = []
    system = load(path, fmt, block=block, notes=notes)
    if samples is not None:
        system = with_samples(system, samples)
    return Imported(system, to_text(system), (*notes, *check(system)))


def export_system(
    path: str | Path, to: str, fmt: str | None = None, matlab: bool = False
) -> Exported:
    """Read a .fz (checked) or interchange file and write it in the format `to`.

    `matlab` writes FIS that MATLAB itself reads (no fuzzylite extensions; see fis.write)."""
    to = to.lower()
    if to not in FORMATS:
        raise FuzzcError(f"unknown target format {to!r}", hint="use --to fll, fis or fcl")
    if matlab and to != "fis":
        raise FuzzcError("--matlab applies to --to fis only")
    system = load(path, fmt)
    dropped = tuple(dropped_metadata(system, to))
    try:
        text = fis.write(system, "matlab") if matlab else write_text(system, to)
    except FuzzcError as refusal:
        if refusal.source is None and refusal.span is not None:
            # the writer saw only the IR: attach the source so the message shows the line
            with contextlib.suppress(OSError, UnicodeDecodeError):
                refusal.source = Path(refusal.span.file).read_text(encoding="utf-8")
        raise
    return Exported(text, dropped)

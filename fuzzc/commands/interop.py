"""CLI commands: `import` (FLL/FIS/FCL to .fz) and `export` (.fz or any format to FLL/FIS/FCL)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fuzzc.commands.common import (
    Debug,
    check_writable,
    err_console,
    flag,
    reporting,
    stdout_write,
    system_suffix,
    write_atomic,
)


def import_command(
    file: Annotated[Path, typer.Argument(help="A .fll, .fis or .fcl file.")],
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Write the .fz here (else stdout).")
    ] = None,
    source: Annotated[
        str | None,
        typer.Option("--from", help="fll, fis or fcl, when the extension does not say."),
    ] = None,
    samples: Annotated[
        int | None,
        typer.Option(
            "--samples",
            help="Integral defuzzifiers sample N points including both ends (MATLAB evalfis "
            "uses 101) instead of fuzzylite's 1000 midpoints.",
        ),
    ] = None,
    block: Annotated[
        str | None,
        typer.Option("--block", help="The FCL FUNCTION_BLOCK to read, when a file has several."),
    ] = None,
    force: Annotated[
        bool,
        flag("--force", help="Write the .fz even if `fuzzc check` finds errors (to fix by hand)."),
    ] = False,
    debug: Debug = False,
) -> None:
    """Read another tool's fuzzy system and print it as .fz.

    Exits 1 when the result does not pass `fuzzc check` (nothing written unless --force).

    Example: fuzzc import tipper.fis --samples 101 -o tipper.fz
    """
    from fuzzc.interop.convert import import_system

    with reporting(debug):
        if output is not None:
            check_writable(output)
        imported = import_system(file, source, samples, block=block)
        # The conversion succeeded; what `fuzzc check` says about the result is news too (e.g. a
        # Sugeno output whose MATLAB range is [0 0]), located in the file it came from.
        for diagnostic in imported.diagnostics:
            style = "red" if diagnostic.severity == "error" else "yellow"
            err_console.print(_located(diagnostic, file), style=style, markup=False)
        errors = sum(d.severity == "error" for d in imported.diagnostics)
        if errors and not force:
            err_console.print(
                f"{file}: imported, but the .fz does not pass `fuzzc check` ({errors} "
                f"error{'s' if errors > 1 else ''}); nothing written (--force writes it anyway)",
                style="red",
                markup=False,
            )
            raise typer.Exit(1)
        if output is not None:
            write_atomic(output, imported.text)
        else:
            stdout_write(imported.text)
        if errors:
            raise typer.Exit(1)


def _located(diagnostic, file: Path) -> str:  # type: ignore[no-untyped-def]
    """One line: FILE:LINE:COL: severity: message (the file when the IR kept no place)."""
    where = str(diagnostic.span) if diagnostic.span is not None else str(file)
    hint = f" (hint: {diagnostic.hint})" if diagnostic.hint else ""
    return f"{where}: fuzzc check: {diagnostic.severity}: {diagnostic.message}{hint}"


def export_command(
    file: Annotated[Path, typer.Argument(help="A .fz file, or .fll / .fis / .fcl.")],
    to: Annotated[str, typer.Option("--to", help="fll, fis or fcl.")],
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Write the file here (else stdout).")
    ] = None,
    matlab: Annotated[
        bool,
        flag(
            "--matlab",
            help="FIS that MATLAB itself reads: refuse fuzzylite's extensions (its shapes, "
            "heights, hedge codes, defaults, several rule blocks).",
        ),
    ] = False,
    debug: Debug = False,
) -> None:
    """Write a system as FuzzyLite FLL, MATLAB FIS or IEC 61131-7 FCL.

    What the target cannot express is refused with its location in the source file.

    Example: fuzzc export rules/tipper.fz --to fis --matlab -o tipper.fis
    """
    from fuzzc.interop.convert import export_system

    with reporting(debug):
        if output is not None:
            check_writable(output)
        exported = export_system(file, to, system_suffix(file).lstrip("."), matlab=matlab)
        for what in exported.dropped:
            err_console.print(f"note: {to.upper()} has no place for {what}; left out",
                              style="yellow", markup=False)  # fmt: skip
        if output is not None:
            write_atomic(output, exported.text)
        else:
            stdout_write(exported.text)


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("import")(import_command)
    app.command("export")(export_command)

"""CLI commands on rule files as text: check, fmt, show."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from fuzzc import ir
from fuzzc.commands.common import (
    Debug,
    check_writable,
    console,
    err_console,
    flag,
    reporting,
    system_suffix,
    write_atomic,
)
from fuzzc.errors import Diagnostic, FuzzcError

Files = Annotated[
    list[Path], typer.Argument(metavar="FILE", help="Rule files (.fz; .fll/.fis/.fcl for check).")
]
_STYLE = {"error": "red", "warning": "yellow", "note": "cyan"}


def _load(path: Path) -> tuple[ir.FuzzySystem, str, list[Diagnostic]]:
    """Parse any supported file; the source text comes back for excerpts in diagnostics, and
    what the reader noticed on the way (an encoding guessed, a count that does not match)."""
    suffix = system_suffix(path)
    if suffix == ".fz":
        from fuzzc.api import read_source
        from fuzzc.language.parser import parse

        text = read_source(path)
        return parse(text, str(path)), text, []
    from fuzzc.interop import read_file

    notes: list[Diagnostic] = []
    system, text = read_file(path, suffix.lstrip("."), notes=notes)
    return system, text, notes


def check_files(paths: list[Path]) -> tuple[int, int]:
    """Print every file's diagnostics; return (errors, warnings) over all files."""
    from fuzzc.language.check import check

    n_errors = n_warnings = 0
    for path in paths:
        try:
            system, text, notes = _load(path)
            diagnostics = [*notes, *check(system)]
        except FuzzcError as err:
            err_console.print(err.render(), style="red", markup=False)
            n_errors += 1
            continue
        for d in diagnostics:
            err_console.print(d.render(text), style=_STYLE.get(d.severity), markup=False)
        n_errors += sum(d.severity == "error" for d in diagnostics)
        n_warnings += sum(d.severity == "warning" for d in diagnostics)
    return n_errors, n_warnings


def _plural(count: int, word: str) -> str:
    return f"{count} {word}{'' if count == 1 else 's'}"


def check_command(
    files: Files,
    strict: Annotated[bool, flag("--strict", help="Fail on warnings too.")] = False,
    debug: Debug = False,
) -> None:
    """Check rule files like a compiler: located errors and warnings, exit 1 on errors.

    Example: fuzzc check rules/*.fz --strict
    """
    with reporting(debug):
        n_errors, n_warnings = check_files(files)
    summary = (
        f"{_plural(len(files), 'file')} checked: "
        f"{_plural(n_errors, 'error')}, {_plural(n_warnings, 'warning')}"
    )
    failed = n_errors > 0 or (strict and n_warnings > 0)
    style = "red" if failed else ("yellow" if n_warnings else "green")
    console.print(summary, style=style, highlight=False)
    if failed:
        raise typer.Exit(1)


def format_file(path: Path) -> tuple[str, str]:
    """(current text, canonical text) of a .fz file; comments are kept."""
    from fuzzc.api import read_source
    from fuzzc.language.parser import parse, parse_with_comments
    from fuzzc.language.printer import to_text

    text = read_source(path)
    system, comments = parse_with_comments(text, str(path))
    formatted = to_text(system, comments)
    # The printer's promise, checked before anything is written: same meaning after formatting.
    if parse(formatted, str(path)) != system:
        raise FuzzcError(
            f"{path}: formatting would change the meaning of this file; left it unchanged",
            hint="please report this as a bug in fuzzc's printer",
        )
    return text, formatted


def fmt_command(
    files: Files,
    check: Annotated[
        bool, flag("--check", help="Change nothing; exit 1 if a file would change.")
    ] = False,
    debug: Debug = False,
) -> None:
    """Rewrite .fz files in the one canonical layout (in place, atomically; comments kept).

    Example: fuzzc fmt rules/*.fz --check
    """
    changed: list[Path] = []
    with reporting(debug):
        if not check:  # every destination first: a refusal halfway would leave a mixed tree
            for path in files:
                check_writable(path)
        for path in files:
            text, formatted = format_file(path)
            if text == formatted:
                continue
            changed.append(path)
            if check:
                console.print(Text(f"would reformat {path}"))
            else:
                write_atomic(path, formatted)
                console.print(Text(f"reformatted {path}"))
    unchanged = len(files) - len(changed)
    verb = "would be reformatted" if check else "reformatted"
    console.print(f"{_plural(len(changed), 'file')} {verb}, {unchanged} unchanged", highlight=False)
    if check and changed:
        raise typer.Exit(1)


def _params(system: ir.FuzzySystem, term: ir.Term) -> str:
    from fuzzc.language.printer import format_number
    from fuzzc.terms import parameter_names

    if term.kind == "function":
        return term.formula or ""
    names = parameter_names(term.kind, len(term.params), tuple(v.name for v in system.inputs))
    if len(names) != len(term.params):
        return ", ".join(format_number(p) for p in term.params)
    return ", ".join(f"{n}={format_number(p)}" for n, p in zip(names, term.params, strict=True))


def _learn(learn: ir.Learn | None) -> str:
    if learn is None:
        return ""
    if not learn.enabled:
        return "fixed"
    return "learn" + (f" within {list(learn.bounds)}" if learn.bounds else "")


def _row(table: Table, *cells: str) -> None:
    # Text cells: names and universes like "[0, 10]" must not be read as rich markup.
    table.add_row(*(Text(cell) for cell in cells))


def system_tables(system: ir.FuzzySystem) -> list[Table]:
    """The system as rich tables: variables, terms, rule blocks, rules, safety."""
    from fuzzc.language.printer import format_constraint, format_number, format_rule

    variables = Table(title=f"{system.name}: variables", title_justify="left")
    for column in ("variable", "role", "universe", "unit", "binding", "terms", "settings"):
        variables.add_column(column)
    for v in (*system.inputs, *system.outputs):
        universe = f"[{format_number(v.minimum)}, {format_number(v.maximum)}]"
        if isinstance(v, ir.InputVariable):
            binding = f"from {v.feature}" if v.feature else ""
            settings = ["clamp" if v.lock_range else "no clamp"]
        else:
            binding = f"to action {v.action}" if v.action is not None else ""
            d = v.defuzzifier
            settings = [
                f"{d.kind} {d.resolution}" if d else "no defuzzifier",
                f"aggregation {v.aggregation or 'none'}",
                f"default {format_number(v.default)}",
            ]
            if v.lock_previous:
                settings.append("keep previous")
        if not v.enabled:
            settings.append("disabled")
        if v.learn is not None:
            settings.append(_learn(v.learn))
        role = "input" if isinstance(v, ir.InputVariable) else "output"
        _row(
            variables,
            v.name,
            role,
            universe,
            v.unit or "",
            binding,
            str(len(v.terms)),
            ", ".join(settings),
        )

    terms = Table(title="terms", title_justify="left")
    for column in ("variable", "term", "kind", "parameters", "height", "learn"):
        terms.add_column(column)
    for v in (*system.inputs, *system.outputs):
        for t in v.terms:
            height = format_number(t.height) if t.height != 1.0 else ""
            _row(terms, v.name, t.name, t.kind, _params(system, t), height, _learn(t.learn))

    blocks = Table(title="rule blocks", title_justify="left")
    for column in ("block", "role", "conjunction", "disjunction", "implication", "activation"):
        blocks.add_column(column)
    blocks.add_column("rules", justify="right")
    rules = Table(title="rules", title_justify="left")
    rules.add_column("block")
    rules.add_column("#", justify="right")
    rules.add_column("rule")
    for b in system.rule_blocks:
        role = " ".join(x for x in (b.role, b.fusion) if x)
        a = b.activation
        activation = " ".join(
            str(x) for x in (a.kind, a.count, a.comparison, a.threshold) if x is not None
        )
        _row(
            blocks,
            b.name,
            role,
            b.conjunction or "none",
            b.disjunction or "none",
            b.implication or "none",
            activation,
            str(len(b.rules)),
        )
        for index, rule in enumerate(b.rules, 1):
            _row(rules, b.name, str(index), format_rule(rule))
    tables = [variables, terms, blocks, rules]
    if system.safety:
        safety = Table(title="safety", title_justify="left")
        safety.add_column("constraint")
        for c in system.safety:
            _row(safety, format_constraint(c))
        tables.append(safety)
    return tables


def show_command(
    file: Annotated[Path, typer.Argument(help="A .fz, .fll, .fis or .fcl file.")],
    debug: Debug = False,
) -> None:
    """Show a system as tables: variables, terms with parameters, rule blocks and rules.

    Example: fuzzc show rules/tipper.fz
    """
    with reporting(debug):
        system, _, _ = _load(file)
        if system.description:
            console.print(Text(f"{system.name}: {system.description}", style="bold"))
        if system.environment:
            console.print(Text(f"environment {system.environment}"))
        for table in system_tables(system):
            console.print(table)


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("check")(check_command)
    app.command("fmt")(fmt_command)
    app.command("show")(show_command)

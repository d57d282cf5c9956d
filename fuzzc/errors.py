"""Diagnostics: located errors and warnings, rendered like a compiler's.

    rules/nav.fz:12:18: error: unknown term 'moderat' of variable 'distance'
       12 |     if distance is moderat then speed is low
          |                    ^^^^^^^
      hint: did you mean 'moderate'?

Every failure a user can cause surfaces as a `FuzzcError` (or a list of them in `CheckFailed`);
the CLI prints it as above and exits 1 without a traceback.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from dataclasses import dataclass

from fuzzc.ir import Span


@dataclass(frozen=True)
class Diagnostic:
    severity: str  # "error" | "warning" | "note"
    message: str
    span: Span | None = None
    hint: str | None = None

    def render(self, source: str | None = None) -> str:
        where = f"{self.span}: " if self.span else ""
        lines = [f"{where}{self.severity}: {self.message}"]
        if self.span is not None and source is not None:
            lines.extend(_excerpt(source, self.span))
        if self.hint:
            lines.append(f"  hint: {self.hint}")
        return "\n".join(lines)


class FuzzcError(Exception):
    """A user-facing error with an optional source location and hint."""

    def __init__(
        self,
        message: str,
        span: Span | None = None,
        hint: str | None = None,
        source: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.span = span
        self.hint = hint
        self.source = source

    @property
    def diagnostic(self) -> Diagnostic:
        return Diagnostic("error", self.message, self.span, self.hint)

    def render(self) -> str:
        return self.diagnostic.render(self.source)

    def __str__(self) -> str:
        where = f"{self.span}: " if self.span else ""
        return f"{where}{self.message}"


class CheckFailed(FuzzcError):
    """Several errors found by the checker at once."""

    def __init__(self, diagnostics: Iterable[Diagnostic], source: str | None = None) -> None:
        self.diagnostics = tuple(diagnostics)
        first = next(d for d in self.diagnostics if d.severity == "error")
        super().__init__(first.message, first.span, first.hint, source)

    def render(self) -> str:
        return "\n".join(d.render(self.source) for d in self.diagnostics)


def suggest(name: str, candidates: Iterable[str]) -> str | None:
    """A 'did you mean' hint, or None when nothing is close."""
    matches = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.6)
    return f"did you mean {matches[0]!r}?" if matches else None


def _excerpt(source: str, span: Span) -> list[str]:
    lines = source.splitlines()
    if not 1 <= span.line <= len(lines):
        return []
    text = lines[span.line - 1]
    if len(text) > 200:  # keep messages readable for minified or binary input
        text = text[:200] + "..."
    width = 1
    if span.end_line == span.line and span.end_column and span.end_column > span.column:
        width = span.end_column - span.column
    number = str(span.line)
    gutter = " " * len(number)
    caret = " " * max(span.column - 1, 0) + "^" * min(width, max(len(text) - span.column + 1, 1))
    return [f"  {number} | {text}", f"  {gutter} | {caret}"]

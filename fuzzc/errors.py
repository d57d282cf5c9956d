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
import functools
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


@functools.lru_cache(maxsize=4)
def _line_starts(source: str) -> list[int]:
    """Where each line of `source` starts. Cached: a file's thousands of diagnostics share one
    scan (splitting a 5 MB file again for each of 7,800 warnings took 54 s); the cache key is
    the string itself, whose hash Python keeps, and the same object compares by identity."""
    starts = [0]
    find = source.find
    position = find("\n")
    while position != -1:
        starts.append(position + 1)
        position = find("\n", position + 1)
    return starts


def source_line(source: str, number: int) -> str | None:
    """Line `number` (1-based) of `source`, lines ending at "\n" as the lexers count them."""
    starts = _line_starts(source)
    if not 1 <= number <= len(starts):
        return None
    start = starts[number - 1]
    if start == len(source):
        return None  # past the final newline: no line there
    end = starts[number] - 1 if number < len(starts) else len(source)
    return source[start:end].rstrip("\r")


def _excerpt(source: str, span: Span) -> list[str]:
    text = source_line(source, span.line)
    if text is None:
        return []
    column = max(span.column, 1)
    if len(text) > _EXCERPT_WIDTH:
        # keep messages readable for minified or binary input: a window around the column
        first = max(0, min(column - 1 - _EXCERPT_WIDTH // 2, len(text) - _EXCERPT_WIDTH))
        shown = text[first : first + _EXCERPT_WIDTH]
        prefix = "..." if first else ""
        text = prefix + shown + ("..." if first + _EXCERPT_WIDTH < len(text) else "")
        column = column - first + len(prefix)
    width = 1
    if span.end_line == span.line and span.end_column and span.end_column > span.column:
        width = span.end_column - span.column
    number = str(span.line)
    gutter = " " * len(number)
    caret = " " * (column - 1) + "^" * min(width, max(len(text) - column + 1, 1))
    return [f"  {number} | {text}", f"  {gutter} | {caret}"]


_EXCERPT_WIDTH = 200

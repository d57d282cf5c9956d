"""Explanations as one self-contained HTML page: tables, and membership plots embedded as PNG.

The page loads nothing from outside (no scripts, no style sheets, images as data: URIs), so it
can be mailed or archived as one file. Every text is HTML-escaped: rule files and environment
names reach the page as data, never as markup.
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from fuzzc import ir
from fuzzc.analysis.explain import Decision


@dataclass(frozen=True)
class Table:
    caption: str
    headers: tuple[str, ...]
    rows: tuple[tuple[object, ...], ...]


@dataclass(frozen=True)
class Image:
    caption: str
    png: bytes


@dataclass(frozen=True)
class Heading:
    text: str


Block = Table | Image | Heading

STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
caption { text-align: left; font-weight: bold; padding: 0.3em 0; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; }
th { background: #eee; }
td.number { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 0.5em 0 1.5em; }
"""


def _cell(value: object) -> str:
    if isinstance(value, float):
        text = "-" if math.isnan(value) else f"{value:.4g}"
        return f'<td class="number">{text}</td>'
    if isinstance(value, int) and not isinstance(value, bool):
        return f'<td class="number">{value}</td>'
    return f"<td>{html.escape('' if value is None else str(value))}</td>"


def render(title: str, blocks: Sequence[Block]) -> str:
    """The page: a title, then each block in order."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for block in blocks:
        if isinstance(block, Heading):
            parts.append(f"<h2>{html.escape(block.text)}</h2>")
        elif isinstance(block, Table):
            parts.append(f"<table><caption>{html.escape(block.caption)}</caption>")
            parts.append("<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in block.headers))
            for row in block.rows:
                parts.append("<tr>" + "".join(_cell(v) for v in row) + "</tr>")
            parts.append("</table>")
        else:
            data = base64.b64encode(block.png).decode("ascii")
            caption = html.escape(block.caption)
            parts.append(
                f'<figure><img src="data:image/png;base64,{data}" alt="{caption}">'
                f"<figcaption>{caption}</figcaption></figure>"
            )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def membership_png(
    system: ir.FuzzySystem, marks: Mapping[str, float] | None = None, dpi: int = 80
) -> bytes:
    """Every input's terms, one panel each; a dashed line at each input's value in `marks`."""
    import matplotlib

    matplotlib.use("Agg")
    import torch
    from matplotlib.figure import Figure

    from fuzzc.compiler.compile import compile_system
    from fuzzc.compiler.membership import membership

    module = compile_system(system, "exact", torch.float64)
    values = module._term_values()
    variables = list(system.inputs)
    figure = Figure(figsize=(6, 1.8 * max(len(variables), 1)))
    axes = figure.subplots(max(len(variables), 1), 1, squeeze=False)[:, 0]
    for axis, variable in zip(axes, variables, strict=False):
        lo, hi = _plot_range(variable)
        x = torch.linspace(lo, hi, 301, dtype=torch.float64)
        for k, term in enumerate(variable.terms):
            params, height = values[(variable.name, term.name)]
            color = f"C{k % 10}"
            if term.kind in ("constant", "linear", "function"):
                axis.plot([], [], color=color, label=f"{term.name} ({term.kind})")
                continue
            y = membership(term.kind, x, params, height)
            axis.plot(x.numpy(), y.detach().numpy(), color=color, label=term.name)
        if marks is not None and variable.name in marks:
            axis.axvline(marks[variable.name], color="black", linestyle="--", linewidth=1)
        axis.set_title(f"input {variable.name}", fontsize=9)
        axis.set_ylim(-0.05, 1.05)
        if variable.terms:
            axis.legend(fontsize=6, loc="upper right")
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()


def _plot_range(variable: ir.InputVariable) -> tuple[float, float]:
    lo, hi = variable.minimum, variable.maximum
    if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
        return lo, hi
    knots = [p for t in variable.terms for p in t.params if math.isfinite(p)] or [0.0, 1.0]
    lo = lo if math.isfinite(lo) else min(knots)
    hi = hi if math.isfinite(hi) else max(knots)
    return (lo, hi) if hi > lo else (lo - 1.0, lo + 1.0)


def decision_tables(decision: Decision) -> list[Block]:
    """The tables of one rule-file decision: inputs, rules fired, outputs, safety."""
    inputs = Table(
        "inputs: membership degrees, strongest first",
        ("input", "value", "unit", "terms"),
        tuple(
            (
                i.name,
                i.value,
                i.unit,
                ", ".join(f"{t} {d:.3f}" for t, d in i.memberships if d > 0) or "(none)",
            )
            for i in decision.inputs
        ),
    )
    rules = Table(
        "rules that fired, strongest first",
        ("rule", "line", "strength", "share of each output", "text"),
        tuple(
            (
                r.label,
                r.line,
                r.strength,
                ", ".join(f"{o} {s:.0%}" for o, s in r.shares.items()),
                r.text,
            )
            for r in decision.fired
        ),
    )
    outputs = Table(
        "outputs",
        ("output", "value", "default used"),
        tuple((o.name, o.value, "yes" if o.default_used else "") for o in decision.outputs),
    )
    blocks: list[Block] = [inputs, rules, outputs]
    if decision.safety:
        blocks.append(
            Table(
                "safety constraints",
                ("constraint", "line", "condition", "before", "after", "acted"),
                tuple(
                    (
                        s.label,
                        s.line,
                        "always" if s.condition is None else s.condition,
                        s.before,
                        s.after,
                        "yes" if s.acted else "",
                    )
                    for s in decision.safety
                ),
            )
        )
    return blocks

"""Membership functions before (dashed) and after (solid) learning, one panel per variable.

`fuzzc plot BEFORE.fz --compare AFTER.fz -o mf.png` draws this: each term keeps one colour in
both files, so a reader sees at a glance which set moved, widened or swapped places. Variables
whose terms have no shape on the universe (Takagi-Sugeno outputs) are listed in the title of the
figure instead of drawn as empty panels.
"""

from __future__ import annotations

import io
from pathlib import Path

from fuzzc.ir import FuzzySystem, Term, Variable
from fuzzc.learning.shapes import PLACELESS
from fuzzc.learning.similarity import degrees, grid

RESOLUTION = 501


def _drawable(term: Term) -> bool:
    return term.kind not in PLACELESS and term.kind != "constant"  # consequents, not shapes


def comparison_figure(before: FuzzySystem, after: FuzzySystem):  # type: ignore[no-untyped-def]
    """A matplotlib figure (Agg backend): one panel per variable with shaped terms."""
    import matplotlib

    matplotlib.use("Agg")  # files only: never open a window
    import matplotlib.pyplot as plt

    panels: list[tuple[Variable, Variable | None]] = []
    shapeless = []
    for old in (*before.inputs, *before.outputs):
        if not any(_drawable(t) for t in old.terms):
            shapeless.append(old.name)
            continue
        try:
            panels.append((old, after.variable(old.name)))
        except KeyError:
            panels.append((old, None))
    if not panels:
        from fuzzc.errors import FuzzcError

        raise FuzzcError(f"{before.name}: no variable has membership functions to draw")

    figure, axes = plt.subplots(len(panels), 1, figsize=(9.5, 2.6 * len(panels)), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for axis, (old, new) in zip(axes[:, 0], panels, strict=True):
        lo = min(old.minimum, new.minimum if new else old.minimum)
        hi = max(old.maximum, new.maximum if new else old.maximum)
        x = grid(lo, hi, RESOLUTION)
        new_terms = {t.name: t for t in new.terms} if new else {}
        old_names = [t.name for t in old.terms]
        names = old_names + [n for n in new_terms if n not in old_names]
        for index, name in enumerate(names):
            colour = colours[index % len(colours)]
            old_term = next((t for t in old.terms if t.name == name), None)
            if old_term is not None and _drawable(old_term):
                axis.plot(x, degrees(old_term, x), linestyle="--", color=colour, alpha=0.8)
            new_term = new_terms.get(name)
            if new_term is not None and _drawable(new_term):
                axis.plot(x, degrees(new_term, x), linestyle="-", color=colour, label=name)
            elif old_term is not None and _drawable(old_term):
                axis.plot([], [], linestyle="--", color=colour, label=f"{name} (removed)")
        axis.set_title(f"{old.name}  (dashed: before, solid: after)", fontsize=10)
        axis.set_xlim(lo, hi)
        axis.set_ylim(-0.02, 1.05)
        axis.set_ylabel("membership")
        axis.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    if shapeless:
        figure.suptitle(
            f"not drawn (no shapes on the universe): {', '.join(shapeless)}", fontsize=9
        )
        figure.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.25 / (2.6 * len(panels))))
    else:
        figure.tight_layout()
    return figure


def comparison_png(before: FuzzySystem, after: FuzzySystem) -> bytes:
    """The figure as PNG bytes (write it with `write_atomic`)."""
    import matplotlib.pyplot as plt

    figure = comparison_figure(before, after)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    plt.close(figure)
    return buffer.getvalue()


def write_comparison(before: FuzzySystem, after: FuzzySystem, path: str | Path) -> None:
    from fuzzc.files import write_atomic

    write_atomic(path, comparison_png(before, after))

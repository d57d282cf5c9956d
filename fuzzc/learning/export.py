"""Learned parameters back to a `.fz` file a person can read.

The printer is the one `fuzzc fmt` uses, so the learned file keeps the original structure, names
and comments, with new numbers at full precision. Before printing, the learned sets are checked
against the original order (`diff.order_warnings`): if training swapped two sets, the file
says so in a comment at the top rather than printing names that lie. Optional steps, each with
the error it costs measured on sample inputs: `--simplify` (`simplify`) and `--digits N`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
from torch import Tensor

from fuzzc.ir import FuzzySystem
from fuzzc.language.printer import to_text
from fuzzc.language.source import check_system
from fuzzc.learning.checkpoint import load_checkpoint
from fuzzc.learning.diff import order_warnings
from fuzzc.learning.simplify import SimplifyConfig, simplify

SAMPLE_POINTS = 1000  # uniform points over the input universes when no training inputs are known


@dataclass
class Exported:
    system: FuzzySystem
    text: str
    warnings: list[str] = field(default_factory=list)  # interpretability problems, also in `text`
    report: list[str] = field(default_factory=list)  # what simplify/rounding changed and cost


def export_text(
    original: FuzzySystem,
    learned: FuzzySystem,
    sample: Tensor | None = None,
    simplify_rules: bool | SimplifyConfig = False,
    digits: int | None = None,
    source: str = "",
) -> Exported:
    """The learned system as `.fz` text, checked, optionally simplified and rounded."""
    points = sample if sample is not None and len(sample) else uniform_sample(original)
    warnings = order_warnings(original, learned)
    report: list[str] = []
    final = learned

    if simplify_rules:
        config = simplify_rules if isinstance(simplify_rules, SimplifyConfig) else SimplifyConfig()
        result = simplify(final, config, firing=lambda system: average_firing(system, points))
        report += [f"simplify: {change}" for change in result.changes]
        if result.changes:
            largest, rms = output_change(final, result.system, points)
            report.append(
                f"simplify: output change on {len(points)} sample points: "
                f"largest {largest:.4g}, RMS {rms:.4g}"
            )
        else:
            report.append("simplify: nothing to simplify")
        final = result.system

    if digits is not None:
        if digits < 1:
            from fuzzc.errors import FuzzcError

            raise FuzzcError(f"--digits: need at least 1 significant digit, got {digits}")
        rounded = round_learned(final, digits)
        largest, rms = output_change(final, rounded, points)
        report.append(
            f"--digits {digits}: largest output change {largest:.4g} (RMS {rms:.4g}) "
            f"on {len(points)} sample points"
        )
        final = rounded

    # The last word on whether the numbers still make a valid file is the checker's.
    for problem in check_system(final):
        if problem.severity == "error":
            warnings.append(f"the learned rules do not pass `fuzzc check`: {problem.message}")
    comments, problem = _comments(source)
    if problem:
        report.append(f"comments: the source's comments were left out ({problem})")
    text = to_text(final, comments)
    if warnings:
        header = [f"# warning (fuzzc fit): {w}" for w in warnings]
        text = "\n".join(header) + "\n" + text
    return Exported(final, text, warnings, report)


def export_checkpoint(
    path: str | Path,
    digits: int | None = None,
    simplify_config: SimplifyConfig | None = None,
) -> Exported:
    """Export the best parameters of a fit's checkpoint (`run_dir/last.pt` or the directory)."""
    checkpoint = load_checkpoint(path)
    module = trained_module(checkpoint)
    return export_text(
        checkpoint.system,
        learned_system(module),
        sample=checkpoint.sample,
        simplify_rules=simplify_config or False,
        digits=digits,
        source=checkpoint.source,
    )


def trained_module(checkpoint):  # type: ignore[no-untyped-def]
    """The checkpoint's module with its best-so-far parameters."""
    from fuzzc.compiler.compile import compile_system

    dtype = getattr(torch, str(checkpoint.config.get("dtype", "float32")))
    module = compile_system(checkpoint.system, mode="smooth", dtype=dtype)
    module.load_state_dict(checkpoint.best_state)
    module.eval()
    return module


def learned_system(module) -> FuzzySystem:  # type: ignore[no-untyped-def]
    """`module.to_ir()`, with every fixed number exactly as written in the source.

    The module stores fixed values in its dtype (float32 turns 0.2 into 0.20000000298...);
    printing those would show changes that learning never made.
    """
    original: FuzzySystem = module.system
    learned: FuzzySystem = module.to_ir()

    def variable(old, new):  # type: ignore[no-untyped-def]
        terms = tuple(
            t_new if original.term_learn(old, t_old).enabled else t_old
            for t_old, t_new in zip(old.terms, new.terms, strict=True)
        )
        return replace(new, terms=terms)

    blocks = tuple(
        replace(
            b_new,
            rules=tuple(
                r_new if original.weight_learn(r_old).enabled else r_old
                for r_old, r_new in zip(b_old.rules, b_new.rules, strict=True)
            ),
        )
        for b_old, b_new in zip(original.rule_blocks, learned.rule_blocks, strict=True)
    )
    return replace(
        learned,
        inputs=tuple(variable(o, n) for o, n in zip(original.inputs, learned.inputs, strict=True)),
        outputs=tuple(
            variable(o, n) for o, n in zip(original.outputs, learned.outputs, strict=True)
        ),
        rule_blocks=blocks,
    )


# ----------------------------------------------------------------------------- measurements


def uniform_sample(system: FuzzySystem, n: int = SAMPLE_POINTS, seed: int = 0) -> Tensor:
    """n points spread uniformly over the input universes (a fixed seed: reports repeat)."""
    generator = torch.Generator().manual_seed(seed)
    lo = torch.tensor([v.minimum for v in system.inputs], dtype=torch.float64)
    hi = torch.tensor([v.maximum for v in system.inputs], dtype=torch.float64)
    return lo + (hi - lo) * torch.rand(
        n, len(system.inputs), generator=generator, dtype=torch.float64
    )


def evaluate(system: FuzzySystem, points: Tensor) -> Tensor:
    from fuzzc.compiler.compile import compile_system

    module = compile_system(system, mode="smooth", dtype=torch.float64)
    with torch.no_grad():
        return module(points.to(torch.float64))


def output_change(before: FuzzySystem, after: FuzzySystem, points: Tensor) -> tuple[float, float]:
    """Largest and RMS absolute difference of the two systems' outputs on `points`."""
    difference = (evaluate(before, points) - evaluate(after, points)).abs()
    if difference.numel() == 0:
        return 0.0, 0.0
    return float(difference.max()), math.sqrt(float((difference**2).mean()))


def average_firing(system: FuzzySystem, points: Tensor) -> dict[tuple[str, int], float]:
    """Mean firing strength of each rule over `points`, keyed by (block, rule index)."""
    from fuzzc.compiler.compile import compile_system

    module = compile_system(system, mode="smooth", dtype=torch.float64)
    with torch.no_grad():
        _, trace = module(points.to(torch.float64), trace=True)
    strengths = trace.firing  # (N, rules) in block order, then rule order
    keys = [(b.name, i) for b in system.rule_blocks for i in range(len(b.rules))]
    return {key: float(strengths[:, j].mean()) for j, key in enumerate(keys)}


# -------------------------------------------------------------------------------- rounding


def round_learned(system: FuzzySystem, digits: int) -> FuzzySystem:
    """Every learnable number rounded to `digits` significant digits; fixed numbers untouched."""

    def rnd(value: float) -> float:
        return float(f"{value:.{digits}g}") if math.isfinite(value) else value

    def variable(v):  # type: ignore[no-untyped-def]
        terms = tuple(
            replace(t, params=tuple(rnd(p) for p in t.params))
            if system.term_learn(v, t).enabled
            else t
            for t in v.terms
        )
        return replace(v, terms=terms)

    blocks = tuple(
        replace(
            b,
            rules=tuple(
                replace(r, weight=rnd(r.weight)) if system.weight_learn(r).enabled else r
                for r in b.rules
            ),
        )
        for b in system.rule_blocks
    )
    return replace(
        system,
        inputs=tuple(variable(v) for v in system.inputs),
        outputs=tuple(variable(v) for v in system.outputs),
        rule_blocks=blocks,
    )


def _comments(source: str) -> tuple[list, str]:  # type: ignore[type-arg]
    """The source's comments, or none and why: an export never fails on comments, but says when
    it could not keep them."""
    if not source:
        return [], ""
    from fuzzc.language.parser import parse_with_comments

    try:
        return parse_with_comments(source)[1], ""
    except Exception as err:  # the source parsed when the fit started: a bug, not bad input
        return [], f"{type(err).__name__}: {err}".splitlines()[0]

"""A starting rule file built from data (`fuzzc init`): what `fuzzc fit` takes next.

Two ways to place the sets, both Gaussian, both with a first-order Takagi-Sugeno output:

- `grid` (MATLAB's genfis1): `terms` sets per input, evenly spaced over the data's range, one
  rule per combination (terms ** inputs rules: fine for a few inputs, explosive for many);
- `cluster` (genfis3, pyFUME): fuzzy c-means with `terms` clusters in the standardised
  input-output space; each cluster is one rule, and projects onto every input as one Gaussian
  (centre: the cluster's centre; sigma: the membership-weighted spread of the data around it).

Universes are the data's range widened by `margin` on each side. Sets are named by their place
on the axis (low, medium, high; very_low ... very_high for more), so the names keep describing
them while `fit` moves them (the order regulariser keeps them in that order). Consequents start
flat at the target's mean; `fit --method hybrid` solves them by least squares in its first epoch.
Everything is marked `learn`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from fuzzc.errors import FuzzcError

METHODS = ("grid", "cluster")
MAX_GRID_RULES = 4096
_FWHM = 2 * math.sqrt(2 * math.log(2))  # a Gaussian's full width at half maximum, in sigmas
_NAMES = {
    1: ("medium",),
    2: ("low", "high"),
    3: ("low", "medium", "high"),
    4: ("low", "medium_low", "medium_high", "high"),
    5: ("very_low", "low", "medium", "high", "very_high"),
    6: ("very_low", "low", "medium_low", "medium_high", "high", "very_high"),
    7: ("very_low", "low", "medium_low", "medium", "medium_high", "high", "very_high"),
}


def set_names(count: int) -> tuple[str, ...]:
    """Readable names for `count` sets left to right."""
    if count in _NAMES:
        return _NAMES[count]
    return ("lowest", *(f"level_{i}" for i in range(2, count)), "highest")


def initial_rules(
    header: Sequence[str],
    rows: Sequence[Sequence[float]],
    target: str,
    inputs: Sequence[str] | None = None,
    terms: int = 3,
    method: str = "grid",
    margin: float = 0.05,
    name: str = "learned",
    source: str = "data",
    seed: int = 0,
) -> str:
    """The text of a `.fz` file for predicting column `target` from `inputs` (default: the rest)."""
    if method not in METHODS:
        raise FuzzcError(f"--method: unknown method {method!r}", hint="use grid or cluster")
    if terms < 1 or (method == "cluster" and terms < 2) or terms > 64:
        raise FuzzcError(f"--terms: invalid value {terms}", hint="use 2 to 64 (grid: 1 too)")
    if not 0 <= margin <= 1:
        raise FuzzcError(f"--margin: invalid value {margin}", hint="a fraction from 0 to 1")
    columns = {column: i for i, column in enumerate(header)}
    if target not in columns:
        raise FuzzcError(f"--target {target}: {source} has no column {target!r}")
    chosen = list(inputs) if inputs else [c for c in header if c != target]
    for column in chosen:
        if column not in columns:
            raise FuzzcError(f"--inputs: {source} has no column {column!r}")
        if column == target:
            raise FuzzcError(f"--inputs: {column!r} is the target")
    if not chosen:
        raise FuzzcError(f"{source}: no input columns besides the target {target!r}")
    if len(set(chosen)) != len(chosen):
        raise FuzzcError("--inputs: a column is named twice")
    for column in (*chosen, target):
        if not _is_name(column):
            raise FuzzcError(
                f"{source}: column {column!r} is not usable as a variable name",
                hint="rename it to letters, digits and underscores, starting with a letter",
            )
    if method == "grid" and terms ** len(chosen) > MAX_GRID_RULES:
        raise FuzzcError(
            f"--terms {terms}: a grid over {len(chosen)} inputs makes {terms ** len(chosen)} rules",
            hint="use --method cluster, or fewer --terms or --inputs",
        )
    table = torch.tensor([list(r) for r in rows], dtype=torch.float64)
    used = table[:, [columns[c] for c in (*chosen, target)]]
    if not bool(torch.isfinite(used).all()):
        raise FuzzcError(f"{source}: NaN or infinite values in the columns init reads")
    x, y = used[:, :-1], used[:, -1]
    if method == "grid":
        sets = [_grid_sets(x[:, i], terms) for i in range(x.shape[1])]
        rules = _grid_rules(terms, len(chosen))
    else:
        sets, rules = _cluster_sets(x, y, terms, seed)
    text = _render(name, source, method, terms, chosen, target, x, y, sets, rules, margin)
    _parses(text, source)
    return text


def _parses(text: str, source: str) -> None:
    """The written file must read back; a column named like a keyword would not."""
    from fuzzc.language.parser import parse

    try:
        parse(text)
    except FuzzcError as err:
        raise FuzzcError(
            f"{source}: the columns do not make a valid rule file ({err.message})",
            hint="rename columns that are keywords of the language (input, end, is, ...)",
        ) from None


# ------------------------------------------------------------------------------- placement


def _grid_sets(column: Tensor, terms: int) -> list[tuple[float, float]]:
    """(mean, sigma) of `terms` Gaussians evenly spread over the column's range, neighbours
    crossing at membership 0.5 (genfis1's spacing)."""
    lo, hi = float(column.min()), float(column.max())
    span = hi - lo if hi > lo else max(abs(lo), 1.0)
    if terms == 1:
        return [((lo + hi) / 2, span / _FWHM)]
    step = span / (terms - 1)
    # Two sets would each span the whole range at half height; the regulariser caps a set's
    # width at 75% of its universe, so start within that cap.
    sigma = min(step, 0.7 * span) / _FWHM
    return [(lo + k * step, sigma) for k in range(terms)]


def _grid_rules(terms: int, n_inputs: int) -> list[tuple[int, ...]]:
    """Every combination of one set per input, the first input varying slowest."""
    rules: list[tuple[int, ...]] = [()]
    for _ in range(n_inputs):
        rules = [(*r, k) for r in rules for k in range(terms)]
    return rules


def fuzzy_c_means(
    points: Tensor, clusters: int, seed: int = 0, m: float = 2.0, iterations: int = 200
) -> tuple[Tensor, Tensor]:
    """Bezdek's fuzzy c-means: (centres (clusters, dims), memberships (N, clusters)).

    Starts from `clusters` distinct rows drawn with `seed`; stops when the centres move less
    than 1e-9 or after `iterations`.
    """
    n = points.shape[0]
    if n < clusters:
        raise FuzzcError(f"--terms {clusters}: more clusters than data rows ({n})")
    start = torch.randperm(n, generator=torch.Generator().manual_seed(seed))[:clusters]
    centres = points[start].clone()
    u = points.new_full((n, clusters), 1.0 / clusters)
    for _ in range(iterations):
        distance = torch.cdist(points, centres).clamp_min(1e-12)
        inverse = distance ** (-2.0 / (m - 1.0))
        u = inverse / inverse.sum(dim=1, keepdim=True)
        weights = u**m
        moved = weights.T @ points / weights.sum(dim=0)[:, None]
        shift = float((moved - centres).abs().max())
        centres = moved
        if shift < 1e-9:
            break
    return centres, u


def _cluster_sets(
    x: Tensor, y: Tensor, clusters: int, seed: int
) -> tuple[list[list[tuple[float, float]]], list[tuple[int, ...]]]:
    data = torch.cat([x, y[:, None]], dim=1)
    mean, std = data.mean(dim=0), data.std(dim=0).clamp_min(1e-12)
    centres, u = fuzzy_c_means((data - mean) / std, clusters, seed)
    centres = centres * std + mean
    weights = u**2
    sets: list[list[tuple[float, float]]] = []
    rules = [[0] * x.shape[1] for _ in range(clusters)]
    for i in range(x.shape[1]):
        column = x[:, i]
        span = float(column.max() - column.min()) or max(abs(float(column[0])), 1.0)
        spread = (weights * (column[:, None] - centres[None, :, i]) ** 2).sum(0) / weights.sum(0)
        sigmas = spread.sqrt().clamp(min=0.02 * span, max=0.7 * span / _FWHM)
        order = sorted(range(clusters), key=lambda c: (float(centres[c, i]), c))
        sets.append([(float(centres[c, i]), float(sigmas[c])) for c in order])
        for rank, c in enumerate(order):
            rules[c][i] = rank
    return sets, [tuple(r) for r in rules]


# ------------------------------------------------------------------------------- rendering


def _render(
    name: str,
    source: str,
    method: str,
    terms: int,
    inputs: Sequence[str],
    target: str,
    x: Tensor,
    y: Tensor,
    sets: list[list[tuple[float, float]]],
    rules: list[tuple[int, ...]],
    margin: float,
) -> str:
    how = "evenly spaced (grid)" if method == "grid" else "fuzzy c-means clusters"
    mean_y = float(y.mean())
    lines = [
        f"# Starting rules from {source}: {len(inputs)} input(s), {len(rules)} first-order",
        f"# Takagi-Sugeno rules, Gaussian sets {how}; made by `fuzzc init --terms {terms} "
        f"--method {method}`.",
        "# Everything learns: next, `fuzzc fit` (its hybrid method solves the consequents).",
        "",
        f'system {name} "predict {target} from {", ".join(inputs)}" learn',
        "",
    ]
    names_of = []
    for i, column in enumerate(inputs):
        lo, hi = _universe(x[:, i], margin)
        placed = sets[i]
        names = set_names(len(placed))
        names_of.append(names)
        lines.append(f"input {column} [{_num(lo)}, {_num(hi)}]")
        width = max(len(n) for n in names)
        for set_name, (centre, sigma) in zip(names, placed, strict=True):
            lines.append(
                f"    term {set_name:<{width}} gaussian(mean={_num(centre)}, sigma={_num(sigma)})"
            )
        lines += ["end", ""]
    lo, hi = _universe(y, margin)
    lines.append(f"output {target} [{_num(lo)}, {_num(hi)}]")
    consequent_names = [
        _consequent_name(rule, names_of) if method == "grid" else f"cluster_{c + 1}"
        for c, rule in enumerate(rules)
    ]
    width = max(len(n) for n in consequent_names)
    slopes = ", ".join(f"{column}=0" for column in inputs)
    for consequent in consequent_names:
        lines.append(f"    term {consequent:<{width}} linear({slopes}, constant={_num(mean_y)})")
    lines += [
        "    defuzzifier weighted_average takagi_sugeno",
        f"    default {_num(mean_y)}",
        "end",
        "",
        "rules data",
        "    conjunction algebraic_product",
    ]
    for rule, consequent in zip(rules, consequent_names, strict=True):
        antecedent = " and ".join(
            f"{column} is {names_of[i][k]}"
            for i, (column, k) in enumerate(zip(inputs, rule, strict=True))
        )
        lines.append(f"    if {antecedent} then {target} is {consequent}")
    lines.append("end")
    return "\n".join(lines) + "\n"


def _consequent_name(rule: tuple[int, ...], names: list[tuple[str, ...]]) -> str:
    if len(rule) <= 3:
        return "_".join(names[i][k] for i, k in enumerate(rule))
    return "rule_" + "_".join(str(k + 1) for k in rule)


def _universe(column: Tensor, margin: float) -> tuple[float, float]:
    lo, hi = float(column.min()), float(column.max())
    span = hi - lo if hi > lo else max(abs(lo), 1.0)
    return lo - margin * span, hi + margin * span


def _num(value: float) -> str:
    text = f"{value:.6g}"
    return "0" if text == "-0" else text


def _is_name(text: str) -> bool:
    return bool(text) and (text[0].isalpha() or text[0] == "_") and text.replace("_", "a").isalnum()

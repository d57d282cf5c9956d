"""What learning changed: sets moved, rules added, removed or reweighted, consequents changed.

`diff_systems(before, after)` compares two systems with the same vocabulary (a `.fz` file and the
file `fuzzc fit` learned from it) and returns plain records; `fuzzc diff` renders them as tables.
`order_warnings(before, after)` is the interpretability check run before export: a learned set
that swapped places with a neighbour, collapsed, or left its universe no longer matches its name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fuzzc.ir import FuzzySystem, Rule, Term, Variable
from fuzzc.language.printer import format_expression, format_proposition
from fuzzc.learning import shapes
from fuzzc.learning.similarity import jaccard

# Relative changes below this are rounding noise, not learning.
TOLERANCE = 1e-9
# A set that starts on the edge of its universe may end a hair beyond it (the compiler leaves a
# little slack there); only a centre more than this fraction of the universe outside is reported.
EDGE_SLACK = 0.01


@dataclass(frozen=True)
class SetChange:
    """One term of one variable: where it sat before and after, and how much it still overlaps."""

    variable: str
    term: str
    status: str  # "moved" | "unchanged" | "added" | "removed" | "reshaped" (kind changed)
    kind: str
    centre_before: float | None = None
    centre_after: float | None = None
    width_before: float | None = None
    width_after: float | None = None
    jaccard: float | None = None  # similarity of the new set with its old self
    params_before: tuple[float, ...] = ()
    params_after: tuple[float, ...] = ()


@dataclass(frozen=True)
class RuleChange:
    block: str
    rule: str  # a readable label: the rule's name or its antecedent
    status: str  # "added" | "removed" | "reweighted" | "consequent changed"
    weight_before: float | None = None
    weight_after: float | None = None
    consequents_before: str = ""
    consequents_after: str = ""


@dataclass(frozen=True)
class SystemDiff:
    sets: tuple[SetChange, ...]
    rules: tuple[RuleChange, ...]

    @property
    def changed(self) -> bool:
        return bool(self.rules) or any(s.status != "unchanged" for s in self.sets)


def diff_systems(before: FuzzySystem, after: FuzzySystem) -> SystemDiff:
    sets: list[SetChange] = []
    for old_var in (*before.inputs, *before.outputs):
        new_var = _find_variable(after, old_var.name)
        for old in old_var.terms:
            new = _find_term(new_var, old.name)
            sets.append(_set_change(old_var, old, new_var, new))
        if new_var is not None:
            old_names = {t.name for t in old_var.terms}
            for new in new_var.terms:
                if new.name not in old_names:
                    sets.append(_set_change(new_var, None, new_var, new))
    return SystemDiff(tuple(sets), tuple(_rule_changes(before, after)))


def _set_change(
    old_var: Variable, old: Term | None, new_var: Variable | None, new: Term | None
) -> SetChange:
    term = old or new
    assert term is not None
    if old is None or new is None or new_var is None:
        status = "added" if old is None else "removed"
        return SetChange(
            old_var.name,
            term.name,
            status,
            term.kind,
            params_before=old.params if old else (),
            params_after=new.params if new else (),
        )
    if new.kind != old.kind:
        status = "reshaped"
    elif _same(old.params, new.params) and math.isclose(old.height, new.height):
        status = "unchanged"
    else:
        status = "moved"
    similarity = None
    if shapes.centre(old.kind, old.params) is not None and old.kind not in shapes.PLACELESS:
        similarity = jaccard(old, old_var, new, new_var)
    return SetChange(
        old_var.name,
        old.name,
        status,
        new.kind,
        centre_before=_float(shapes.centre(old.kind, old.params)),
        centre_after=_float(shapes.centre(new.kind, new.params)),
        width_before=_float(shapes.width(old.kind, old.params)),
        width_after=_float(shapes.width(new.kind, new.params)),
        jaccard=similarity,
        params_before=old.params,
        params_after=new.params,
    )


def _rule_changes(before: FuzzySystem, after: FuzzySystem) -> list[RuleChange]:
    changes: list[RuleChange] = []
    after_blocks = {b.name: b for b in after.rule_blocks}
    for block in before.rule_blocks:
        new_block = after_blocks.get(block.name)
        new_rules = list(new_block.rules) if new_block else []
        unmatched_new = list(range(len(new_rules)))
        for rule in block.rules:
            match = _match(rule, new_rules, unmatched_new)
            if match is None:
                changes.append(RuleChange(block.name, rule_label(rule), "removed", rule.weight))
                continue
            unmatched_new.remove(match)
            new = new_rules[match]
            if _consequent_text(new) != _consequent_text(rule):
                changes.append(
                    RuleChange(
                        block.name,
                        rule_label(rule),
                        "consequent changed",
                        rule.weight,
                        new.weight,
                        _consequent_text(rule),
                        _consequent_text(new),
                    )
                )
            elif not math.isclose(rule.weight, new.weight, rel_tol=TOLERANCE, abs_tol=TOLERANCE):
                changes.append(
                    RuleChange(block.name, rule_label(rule), "reweighted", rule.weight, new.weight)
                )
        for index in unmatched_new:
            rule = new_rules[index]
            changes.append(RuleChange(block.name, rule_label(rule), "added", None, rule.weight))
    old_names = {b.name for b in before.rule_blocks}
    for new_block in after.rule_blocks:
        if new_block.name not in old_names:
            for rule in new_block.rules:
                changes.append(
                    RuleChange(new_block.name, rule_label(rule), "added", None, rule.weight)
                )
    return changes


def _match(rule: Rule, candidates: list[Rule], free: list[int]) -> int | None:
    """The new rule that is this old one: same name, else same antecedent (spans ignored)."""
    for index in free:
        if rule.name is not None and candidates[index].name == rule.name:
            return index
    for index in free:
        if candidates[index].name == rule.name and candidates[index].antecedent == rule.antecedent:
            return index
    return None


def order_warnings(before: FuzzySystem, after: FuzzySystem) -> list[str]:
    """Why a learned system's names may no longer describe its sets (empty when they still do)."""
    warnings = []
    for old_var in (*before.inputs, *before.outputs):
        new_var = _find_variable(after, old_var.name)
        if new_var is None:
            continue
        old_order = _left_to_right(old_var)
        new_centres = {
            t.name: c for t in new_var.terms if (c := shapes.centre(t.kind, t.params)) is not None
        }
        placed = [name for name in old_order if name in new_centres]
        for left, right in zip(placed, placed[1:], strict=False):
            if new_centres[left] > new_centres[right]:
                at_left, at_right = new_centres[left], new_centres[right]
                warnings.append(
                    f"{old_var.name}: sets {left!r} and {right!r} swapped places during training "
                    f"({left} now at {at_left:.6g}, {right} at {at_right:.6g}); "
                    "their names no longer describe where they sit"
                )
        for term in new_var.terms:
            w = shapes.width(term.kind, term.params)
            c = new_centres.get(term.name)
            if w is not None and w <= 0:
                warnings.append(f"{old_var.name}: set {term.name!r} collapsed (width {w:.6g})")
            slack = EDGE_SLACK * (old_var.maximum - old_var.minimum)
            if c is not None and not old_var.minimum - slack <= c <= old_var.maximum + slack:
                warnings.append(
                    f"{old_var.name}: set {term.name!r} left its universe "
                    f"[{old_var.minimum:g}, {old_var.maximum:g}] (centre {c:.6g})"
                )
    return warnings


def _left_to_right(variable: Variable) -> list[str]:
    placed = [
        (c, i, t.name)
        for i, t in enumerate(variable.terms)
        if (c := shapes.centre(t.kind, t.params)) is not None
    ]
    return [name for _, _, name in sorted(placed)]


def rule_label(rule: Rule) -> str:
    if rule.name:
        return rule.name
    return "if " + format_expression(rule.antecedent)


def _consequent_text(rule: Rule) -> str:
    return " and ".join(format_proposition(c) for c in rule.consequents)


def _find_variable(system: FuzzySystem, name: str) -> Variable | None:
    try:
        return system.variable(name)
    except KeyError:
        return None


def _find_term(variable: Variable | None, name: str) -> Term | None:
    if variable is None:
        return None
    try:
        return variable.term(name)
    except KeyError:
        return None


def _same(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return len(a) == len(b) and all(
        math.isclose(x, y, rel_tol=TOLERANCE, abs_tol=TOLERANCE) for x, y in zip(a, b, strict=True)
    )


def _float(value: object) -> float | None:
    return None if value is None else float(value)  # type: ignore[arg-type]

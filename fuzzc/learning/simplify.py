"""Similarity-based simplification of a learned rule base (Setnes et al. 1998), run on export.

Four passes, each reported in words:
1. merge sets of a variable whose Jaccard similarity exceeds a threshold (default 0.8): the pair
   becomes one set with the mean parameters, named after the first-declared of the two, and
   every rule that used either now uses it;
2. drop input sets that are nearly the whole universe (Jaccard with the universe above a
   threshold, default 0.8 too): "x is everything" says nothing, so the proposition goes (in an
   AND) or becomes `x is any`;
3. merge rules that became identical (same antecedent and consequents): one rule, the larger
   weight;
4. prune rules whose weight, or whose average firing strength on the training inputs, is below a
   share of the block's largest (relative: under a weighted average only the ratios count, and
   a four-input product fires weakly everywhere; absolute thresholds pruned every rule of the
   learned Mackey-Glass system).
The error the simplification costs is measured by `fuzzc.learning.export` (outputs before vs after).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

from fuzzc.ir import (
    And,
    Expression,
    FuzzySystem,
    InputVariable,
    Not,
    Or,
    OutputVariable,
    Proposition,
    Rule,
    Term,
    Variable,
)
from fuzzc.learning import shapes
from fuzzc.learning.similarity import jaccard, universe_similarity


@dataclass(frozen=True)
class SimplifyConfig:
    similarity: float = 0.8  # merge sets more alike than this (Jaccard)
    min_weight: float = 0.05  # prune rules weighing less than this share of the block's largest
    min_firing: float = 0.01  # ... or firing on average less than this share of its largest
    universe: float = 0.8  # drop input sets more alike than this to the whole universe


@dataclass
class Simplified:
    system: FuzzySystem
    changes: list[str] = field(default_factory=list)


# The average firing strength of every rule, keyed by (block name, rule index), on some inputs.
FiringFunction = Callable[[FuzzySystem], dict[tuple[str, int], float]]


def simplify(
    system: FuzzySystem,
    config: SimplifyConfig = SimplifyConfig(),
    firing: FiringFunction | None = None,
) -> Simplified:
    """Apply the four passes in order; `firing` (from the training data) enables pruning by use."""
    result = Simplified(system)
    _merge_similar_sets(result, config.similarity)
    _drop_universal_sets(result, config.universe)
    _merge_identical_rules(result)
    _prune_rules(result, config, firing)
    return result


# ------------------------------------------------------------------------------ 1. merge sets


def _merge_similar_sets(result: Simplified, threshold: float) -> None:
    while True:
        pair = _most_similar_pair(result.system, threshold)
        if pair is None:
            return
        variable, keep, gone, similarity = pair
        merged = replace(
            keep,
            params=tuple((a + b) / 2 for a, b in zip(keep.params, gone.params, strict=True)),
            height=max(keep.height, gone.height),
        )
        terms = tuple(merged if t.name == keep.name else t for t in variable.terms if t is not gone)
        system = _replace_variable(result.system, replace(variable, terms=terms))
        result.system = _rename_term(system, variable.name, gone.name, keep.name)
        result.changes.append(
            f"merged sets {gone.name!r} and {keep.name!r} of {variable.name} "
            f"(Jaccard {similarity:.3f} > {threshold:g}) into {keep.name!r}"
        )


def _most_similar_pair(
    system: FuzzySystem, threshold: float
) -> tuple[Variable, Term, Term, float] | None:
    best: tuple[Variable, Term, Term, float] | None = None
    for variable in (*system.inputs, *system.outputs):
        shaped = [t for t in variable.terms if _is_shaped(t)]
        for i, a in enumerate(shaped):
            for b in shaped[i + 1 :]:
                if a.kind != b.kind or len(a.params) != len(b.params):
                    continue  # parameter means only make sense within one kind
                similarity = jaccard(a, variable, b)
                if similarity > threshold and (best is None or similarity > best[3]):
                    best = (variable, a, b, similarity)
    return best


def _is_shaped(term: Term) -> bool:
    return term.kind not in shapes.PLACELESS and term.kind not in ("constant", "discrete")


# ----------------------------------------------------------------------- 2. drop universal sets


def _drop_universal_sets(result: Simplified, threshold: float) -> None:
    for variable in result.system.inputs:
        for term in variable.terms:
            if not _is_shaped(term):
                continue
            similarity = universe_similarity(term, variable)
            if similarity <= threshold:
                continue
            current = result.system.input(variable.name)
            terms = tuple(t for t in current.terms if t.name != term.name)
            system = _replace_variable(result.system, replace(current, terms=terms))
            result.system = _map_antecedents(
                system, lambda e, v=variable.name, t=term.name: _without(e, v, t)
            )
            result.changes.append(
                f"dropped set {term.name!r} of {variable.name}: it covers nearly the whole "
                f"universe (Jaccard {similarity:.3f} > {threshold:g}); its propositions now "
                f"read '{variable.name} is any'"
            )


def _without(expression: Expression, variable: str, term: str) -> Expression:
    """`expression` with `variable is term` removed from ANDs, or replaced by `variable is any`."""
    if isinstance(expression, Proposition):
        if expression.variable == variable and expression.term == term:
            return Proposition(variable, None, ("any",), span=expression.span)
        return expression
    if isinstance(expression, Not):
        return replace(expression, operand=_without(expression.operand, variable, term))
    left = _without(expression.left, variable, term)
    right = _without(expression.right, variable, term)
    if isinstance(expression, And):
        # `a and x is any` is `a` under every t-norm (any is 1, the t-norm's identity).
        if _is_any(right):
            return left
        if _is_any(left):
            return right
    return replace(expression, left=left, right=right)


def _is_any(expression: Expression) -> bool:
    return isinstance(expression, Proposition) and expression.term is None


# -------------------------------------------------------------------- 3. merge identical rules


def _merge_identical_rules(result: Simplified) -> None:
    blocks = []
    for block in result.system.rule_blocks:
        kept: list[Rule] = []
        for rule in block.rules:
            twin = next(
                (
                    i
                    for i, k in enumerate(kept)
                    if k.antecedent == rule.antecedent and k.consequents == rule.consequents
                ),
                None,
            )
            if twin is None:
                kept.append(rule)
                continue
            kept[twin] = replace(kept[twin], weight=max(kept[twin].weight, rule.weight))
            result.changes.append(
                f"merged a rule of block {block.name!r} into its identical twin "
                f"({_label(rule)}); kept weight {kept[twin].weight:.4g}"
            )
        blocks.append(replace(block, rules=tuple(kept)))
    result.system = replace(result.system, rule_blocks=tuple(blocks))


# ------------------------------------------------------------------------------ 4. prune rules


def _prune_rules(result: Simplified, config: SimplifyConfig, firing: FiringFunction | None) -> None:
    use = firing(result.system) if firing is not None else {}
    blocks = []
    for block in result.system.rule_blocks:
        kept = []
        heaviest = max((rule.weight for rule in block.rules), default=0.0)
        averages = [use.get((block.name, index)) for index in range(len(block.rules))]
        busiest = max((a for a in averages if a is not None), default=0.0)
        for rule, average in zip(block.rules, averages, strict=True):
            if rule.weight < config.min_weight * heaviest:
                reason = (
                    f"weight {rule.weight:.4g} < {config.min_weight:g} x the block's largest "
                    f"({heaviest:.4g})"
                )
            elif average is not None and average < config.min_firing * busiest:
                reason = (
                    f"average firing {average:.4g} < {config.min_firing:g} x the block's largest "
                    f"({busiest:.4g}) on the data"
                )
            else:
                kept.append(rule)
                continue
            result.changes.append(
                f"pruned a rule of block {block.name!r} ({_label(rule)}): {reason}"
            )
        if not kept and block.rules:
            # A block with no rules is an error in the language; keep the block's strongest rule.
            kept = [max(block.rules, key=lambda r: r.weight)]
            result.changes.append(
                f"kept one rule of block {block.name!r} so that the block is not empty"
            )
        blocks.append(replace(block, rules=tuple(kept)))
    result.system = replace(result.system, rule_blocks=tuple(blocks))


# --------------------------------------------------------------------------------- IR helpers


def _replace_variable(system: FuzzySystem, variable: Variable) -> FuzzySystem:
    if isinstance(variable, InputVariable):
        inputs = tuple(variable if v.name == variable.name else v for v in system.inputs)
        return replace(system, inputs=inputs)
    assert isinstance(variable, OutputVariable)
    outputs = tuple(variable if v.name == variable.name else v for v in system.outputs)
    return replace(system, outputs=outputs)


def _rename_term(system: FuzzySystem, variable: str, old: str, new: str) -> FuzzySystem:
    def rename(p: Proposition) -> Proposition:
        return replace(p, term=new) if p.variable == variable and p.term == old else p

    system = _map_antecedents(system, lambda e: _map_propositions(e, rename))
    blocks = tuple(
        replace(
            block,
            rules=tuple(
                replace(rule, consequents=tuple(rename(c) for c in rule.consequents))
                for rule in block.rules
            ),
        )
        for block in system.rule_blocks
    )
    return replace(system, rule_blocks=blocks)


def _map_antecedents(
    system: FuzzySystem, change: Callable[[Expression], Expression]
) -> FuzzySystem:
    blocks = tuple(
        replace(
            block,
            rules=tuple(replace(r, antecedent=change(r.antecedent)) for r in block.rules),
        )
        for block in system.rule_blocks
    )
    safety = tuple(
        replace(c, condition=change(c.condition)) if c.condition is not None else c
        for c in system.safety
    )
    return replace(system, rule_blocks=blocks, safety=safety)


def _map_propositions(
    expression: Expression, change: Callable[[Proposition], Proposition]
) -> Expression:
    if isinstance(expression, Proposition):
        return change(expression)
    if isinstance(expression, Not):
        return replace(expression, operand=_map_propositions(expression.operand, change))
    assert isinstance(expression, And | Or)
    return replace(
        expression,
        left=_map_propositions(expression.left, change),
        right=_map_propositions(expression.right, change),
    )


def _label(rule: Rule) -> str:
    from fuzzc.learning.diff import rule_label

    return rule_label(rule)

"""--simplify: merge similar sets, drop universal sets, merge twin rules, prune weak rules."""

from __future__ import annotations

from fuzzc.ir import Proposition
from fuzzc.language.parser import parse
from fuzzc.learning.similarity import jaccard, universe_similarity
from fuzzc.learning.simplify import SimplifyConfig, simplify

SYSTEM = """
system demo
input distance [0, 10]
    term close   triangle(0, 2, 4)
    term near    triangle(0.1, 2.1, 4.1)
    term far     triangle(6, 8, 10)
    term anywhere trapezoid(-1, 0, 10, 11)
end
input heading [-1, 1]
    term left  triangle(-1, -1, 0)
    term right triangle(0, 1, 1)
end
output speed [0, 1]
    term slow triangle(0, 0, 0.5)
    term fast triangle(0.5, 1, 1)
    defuzzifier centroid
    default 0
end
rules drive
    if distance is close and heading is left then speed is slow
    if distance is near and heading is left then speed is slow with 0.7
    if distance is far and heading is right then speed is fast
    if distance is anywhere and heading is right then speed is fast
    if heading is left then speed is fast with 0.01
end
"""


def test_similarity_is_one_for_the_same_set_and_zero_for_disjoint_sets() -> None:
    system = parse(SYSTEM)
    distance = system.input("distance")
    close, far = distance.term("close"), distance.term("far")
    assert jaccard(close, distance, close) == 1.0
    assert jaccard(close, distance, far) == 0.0
    assert 0.8 < jaccard(close, distance, distance.term("near")) < 1.0
    assert universe_similarity(distance.term("anywhere"), distance) > 0.99


def test_all_passes_and_their_report() -> None:
    result = simplify(parse(SYSTEM), SimplifyConfig())
    distance = result.system.input("distance")
    assert [t.name for t in distance.terms] == ["close", "far"]
    assert distance.term("close").params == (0.05, 2.05, 4.05)  # mean of close and near
    rules = result.system.rule_blocks[0].rules
    # close/near twins merged (larger weight kept), `anywhere` gone from the AND, weak rule pruned.
    assert len(rules) == 3
    assert rules[0].weight == 1.0
    assert rules[2].antecedent == Proposition("heading", "right")
    text = "\n".join(result.changes)
    assert "merged sets 'near' and 'close'" in text
    assert "dropped set 'anywhere'" in text
    assert "identical twin" in text
    assert "weight 0.01 < 0.05" in text


def test_rarely_firing_rules_are_pruned_with_data() -> None:
    def firing(system):  # type: ignore[no-untyped-def]
        return {("drive", i): 0.001 if i == 1 else 0.5 for i in range(5)}

    config = SimplifyConfig(similarity=0.99, min_weight=0.0)
    result = simplify(parse(SYSTEM), config, firing=firing)
    assert len(result.system.rule_blocks[0].rules) == 4
    assert any("average firing 0.001" in c for c in result.changes)


def test_nothing_to_simplify_changes_nothing() -> None:
    system = parse(SYSTEM)
    result = simplify(system, SimplifyConfig(similarity=1.0, min_weight=0.0, universe=1.0))
    assert result.system == system and result.changes == []


def test_a_block_never_ends_up_empty() -> None:
    system = parse(SYSTEM)
    result = simplify(system, SimplifyConfig(similarity=0.999, min_weight=2.0))
    assert len(result.system.rule_blocks[0].rules) == 1
    assert any("not empty" in c for c in result.changes)


def test_pruning_is_relative_to_the_block_s_largest() -> None:
    """Weights shrunk alike and the weak firing of a product of many sets prune nothing; a rule
    that fades against the others still goes."""
    text = SYSTEM.replace("with 0.7", "with 0.15").replace("with 0.01", "with 0.15")

    def firing(system):  # type: ignore[no-untyped-def]
        return {("drive", i): 0.00002 if i == 4 else 0.004 for i in range(5)}

    config = SimplifyConfig(similarity=1.0, universe=1.0)
    result = simplify(parse(text), config, firing=firing)
    rules = result.system.rule_blocks[0].rules
    assert len(rules) == 4
    assert [c for c in result.changes if "pruned" in c] == [
        "pruned a rule of block 'drive' (if heading is left): "
        "average firing 2e-05 < 0.01 x the block's largest (0.004) on the data"
    ]

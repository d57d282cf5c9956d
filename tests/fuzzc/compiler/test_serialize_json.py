"""The artifact's JSON is written directly for rules (fast) and is, byte for byte, what
json.dumps writes for `serialize.to_data(system)`."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from fuzzc import ir
from fuzzc.compiler import serialize
from fuzzc.language.parser import parse
from tests.fuzzc.strategies import systems

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))
from bench_compile import generate  # noqa: E402

REPO = Path(__file__).resolve().parents[3]


def _reference(system: ir.FuzzySystem) -> str:
    return json.dumps(serialize.to_data(system), separators=(",", ":"))


def _same(system: ir.FuzzySystem) -> str:
    text = serialize.system_json(system)
    assert text == _reference(system)
    assert serialize.system_from_data(json.loads(text)) == system
    return text


RULES = """\
system s "a `description` with \\"quotes\\" and fuzzc-rules-0"
input a [0, 1]
    term x triangle(0, 0, 1)
    term `odd name é` triangle(0, 1, 1)
end
input b [0, 1] term y triangle(0, 0, 1) end
output o [0, 1]
    term t triangle(0, 0.5, 1)
    term u triangle(0, 1, 1)
    default nan
end
rules r
    rule one: IF a IS very x AND b is y OR a is any THEN o is t with 0.25 fixed
    if not a is x then o is t
    if (a is `odd name é` or b is not y) and not (a is x) then o is u with 1e-300
    if a is somewhat x then o is t learn
    disabled if a is x then o is u
end
rules empty
end
"""


def test_every_kind_of_rule_is_written_as_json_dumps_writes_it() -> None:
    system = parse(RULES, "dir/ü s.fz")
    text = _same(system)
    assert '"name":"one"' in text and '"hedges":["very"]' in text


def test_rules_the_direct_writer_leaves_to_json_dumps() -> None:
    system = parse(RULES, "s.fz")
    block = system.rule_blocks[0]
    first = block.rules[0]
    unusual = (
        replace(first, weight=ir.NAN),  # NaN: JSON extension
        replace(first, weight=float("inf")),
        replace(first, weight=1),  # an int, written as 1
        replace(first, learn_weight=ir.Learn(True, (0.1, 0.9))),
        replace(first, span=None),
        replace(first, span=ir.Span("s.fz", 3, 4)),  # no ends
        replace(first, antecedent=replace(first.antecedent, span=None)),
    )
    for rule in unusual:
        _same(replace(system, rule_blocks=(replace(block, rules=(rule, *block.rules)),)))


def test_a_big_generated_file_and_the_repository_rules(monkeypatch: pytest.MonkeyPatch) -> None:
    generic = serialize._generic
    handed_over: list[object] = []
    monkeypatch.setattr(serialize, "_generic", lambda obj: handed_over.append(obj) or generic(obj))
    _same(parse(generate(300), "generated.fz"))
    assert handed_over == []  # every plain rule was written directly
    for path in sorted((REPO / "rules").glob("*.fz")):
        _same(parse(path.read_text(), str(path)))


@given(systems(exotic_names=True, max_rules=8))
@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_generated_systems(system: ir.FuzzySystem) -> None:
    _same(system)


def test_the_direct_writer_knows_every_field_of_the_records_it_writes() -> None:
    assert serialize._DIRECT

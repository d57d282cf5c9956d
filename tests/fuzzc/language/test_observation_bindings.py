"""`from obs[2]`: inputs that read the observation of any Gymnasium environment (issue 11)."""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzzc.errors import FuzzcError
from fuzzc.interop.common import dropped_metadata
from fuzzc.interop.normalize import canonical
from fuzzc.language.check import check
from fuzzc.language.parser import parse
from fuzzc.language.printer import to_text

CARTPOLE = """\
system cartpole
environment "CartPole-v1"
input angle [-0.21, 0.21] from obs[2]
    term left   triangle(-0.21, -0.21, 0)
    term right  triangle(0, 0.21, 0.21)
end
input cell [0, 1] from obs[1, 3]
    term low  triangle(0, 0, 1)
end
output push [0, 1] to action 0
    term l  constant(0)
    term r  constant(1)
    defuzzifier weighted_average
    default 0.5
end
rules
    if angle is left then push is l
    if angle is right or cell is low then push is r
end
"""


def test_observation_indices_reach_the_ir_and_print_back() -> None:
    system = parse(CARTPOLE, "cp.fz")
    assert [(v.observation, v.feature) for v in system.inputs] == [((2,), None), ((1, 3), None)]
    text = to_text(system)
    assert "input angle [-0.21, 0.21] from obs[2]\n" in text
    assert "input cell [0, 1] from obs[1, 3]\n" in text
    assert parse(text) == system
    # any Gymnasium id: with observation bindings only, no "unknown environment"
    assert [d for d in check(system) if d.severity == "error"] == []


@given(st.lists(st.integers(0, 10**6), min_size=1, max_size=4))
def test_any_indices_round_trip(indices: list[int]) -> None:
    text = CARTPOLE.replace("from obs[2]", f"from obs[{', '.join(map(str, indices))}]")
    system = parse(text)
    assert system.inputs[0].observation == tuple(indices)
    assert parse(to_text(system)) == system


@pytest.mark.parametrize(
    ("binding", "message", "column"),
    [
        ("from obs[-1]", "an observation index must be at least 0, not -1", 36),
        ("from obs[2.5]", "an observation index must be a whole number, not 2.5", 36),
        ("from obs[2] from angle_feature", "'from' is given twice for input 'angle'", 44),
        ("from angle_feature from obs[2]", "'from' is given twice for input 'angle'", 51),
        ("from ob[2]", "only `obs[...]` takes an index, not 'ob'", 32),
        ("from obs[]", "expected a number in the index obs[...] of 'angle'", 36),
    ],
)
def test_bad_bindings_are_located(binding: str, message: str, column: int) -> None:
    with pytest.raises(FuzzcError) as caught:
        parse(CARTPOLE.replace("from obs[2]", binding), "cp.fz")
    assert message in caught.value.message
    assert (caught.value.span.line, caught.value.span.column) == (3, column)


def test_the_checker_refuses_what_only_an_ir_can_say() -> None:
    system = parse(CARTPOLE)
    angle = system.inputs[0]
    for changed, words in (
        (replace(angle, feature="pole_angle"), "reads both feature 'pole_angle' and obs[2]"),
        (replace(angle, observation=(-3,)), "an observation index is a whole number >= 0"),
        (replace(angle, observation=()), "an observation index is a whole number >= 0"),
    ):
        broken = replace(system, inputs=(changed, system.inputs[1]))
        assert any(d.severity == "error" and words in d.message for d in check(broken)), words


def test_a_named_feature_still_needs_a_fuzzc_environment() -> None:
    text = CARTPOLE.replace("from obs[1, 3]", "from cell_feature")
    (error,) = [d for d in check(parse(text)) if d.severity == "error"]
    assert error.message == "unknown environment 'CartPole-v1'"
    typo = CARTPOLE.replace('"CartPole-v1"', '"fuzzc/DynamicNv-v0"')
    (error,) = [d for d in check(parse(typo)) if d.severity == "error"]
    assert error.message == "unknown environment 'fuzzc/DynamicNv-v0'"


def test_exports_drop_the_binding_and_say_so() -> None:
    system = parse(CARTPOLE, "cp.fz")
    notes = dropped_metadata(system, "fis")
    assert "observation binding of 'angle' (at cp.fz:3:1)" in notes[1:]
    assert all(v.observation is None for v in canonical(system, "fll").inputs)

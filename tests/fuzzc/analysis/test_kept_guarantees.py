"""`kept_guarantees`: what the expert file proves, rerun on a learned system (train --verify)."""

from __future__ import annotations

import torch

from fuzzc.analysis.verify import Concrete, Limits, kept_guarantees
from fuzzc.commands.verify import parse_property
from fuzzc.language.parser import parse

EXPERT = """\
system follow
input gap [0, 10]
    term close trapezoid(0, 0, 2, 5)
    term mid   triangle(2, 5, 8)
    term far   trapezoid(5, 8, 10, 10)
end
output accel [-1, 1]
    term brake constant(-1)
    term hold  constant(0)
    term go    constant(1)
    defuzzifier weighted_average takagi_sugeno
    default 0
    monotone increasing in gap
end
rules drive
    if gap is close then accel is brake
    if gap is mid then accel is hold
    if gap is far then accel is go
end
safety
    keep_distance: if gap is close then accel <= -0.5
    accel in [-1, 1]
end
"""

# What training might make of it: `go` beyond the universe, `mid` concluding faster than `far`
# (no longer monotone), `close` narrowed so nothing fires near 5.5, where the default is NaN.
LEARNED = (
    EXPERT.replace("constant(1)", "constant(1.5)")
    .replace("if gap is mid then accel is hold", "if gap is mid then accel is go")
    .replace("if gap is far then accel is go", "if gap is far then accel is hold")
    .replace("triangle(2, 5, 8)", "triangle(2, 4, 5)")
    .replace("trapezoid(5, 8, 10, 10)", "trapezoid(6, 8, 10, 10)")
    .replace("default 0", "default nan")
    # its own file may drop the expert's promises: they are checked all the same
    .replace("    monotone increasing in gap\n", "")
    .replace("    keep_distance: if gap is close then accel <= -0.5\n", "")
)
FAST = Limits(time=3.0, boxes=4000)


def test_the_expert_keeps_every_guarantee_against_itself() -> None:
    expert = parse(EXPERT, "expert.fz")
    guarantees = kept_guarantees(expert, expert, limits=FAST)
    assert [g.name for g in guarantees] == [
        "accel within [-1, 1]",
        "keep_distance (rule file)",
        "safety 2 (rule file)",
        "keep_distance (supervisory guarantee)",
        "safety 2 (supervisory guarantee)",
        "accel monotone increasing in gap",
    ]
    assert all(g.kept for g in guarantees)


def test_a_broken_learned_system_loses_the_guarantees_it_breaks() -> None:
    expert = parse(EXPERT, "expert.fz")
    learned = parse(LEARNED, "learned.fz")
    property_text = "if gap is far then accel >= 0.4"
    properties = [(property_text, parse_property(property_text))]
    guarantees = kept_guarantees(expert, learned, limits=FAST, properties=properties)
    verdicts = {g.name: (g.expert.verdict, g.learned.verdict) for g in guarantees}
    assert verdicts == {
        "accel within [-1, 1]": ("proved", "refuted"),
        # where it applies (gap <= 3.5) rules fire: the clip holds; the NaN lies beyond
        "keep_distance (rule file)": ("proved", "proved"),
        "safety 2 (rule file)": ("proved", "refuted"),
        # the shield clips whatever the rules say: learning cannot break it
        "keep_distance (supervisory guarantee)": ("proved", "proved"),
        "safety 2 (supervisory guarantee)": ("proved", "proved"),
        "accel monotone increasing in gap": ("proved", "refuted"),
        property_text: ("proved", "refuted"),
    }
    lost = {g.name: g.learned for g in guarantees if not g.kept}
    concrete = Concrete(learned)
    for name, result in lost.items():
        assert result.counterexample is not None, name
        x = torch.tensor([[result.counterexample["gap"]]], dtype=torch.float64)
        y = float(concrete.outputs(x)[0, 0])
        if name == "accel within [-1, 1]":
            assert y > 1.0 or y != y  # above the universe, or NaN where no rule fires
        elif name.endswith("(rule file)"):
            assert y != y  # NaN: no rule fires there and the default is NaN
        elif name == property_text:
            assert y < 0.4
        else:
            then = torch.tensor([[result.witness["with gap"]]], dtype=torch.float64)
            later = float(concrete.outputs(then)[0, 0])
            assert later < y or later != later  # falls, or is NaN there
            assert result.witness["with gap"] > result.counterexample["gap"]


def test_without_nan_the_lost_monotonicity_is_a_real_fall() -> None:
    expert = parse(EXPERT, "expert.fz")
    learned = parse(
        EXPERT.replace(
            "if gap is mid then accel is hold", "if gap is mid then accel is go"
        ).replace("if gap is far then accel is go", "if gap is far then accel is hold"),
        "learned.fz",
    )
    lost = {g.name: g.learned for g in kept_guarantees(expert, learned, limits=FAST) if not g.kept}
    assert list(lost) == ["accel monotone increasing in gap"]
    result = lost["accel monotone increasing in gap"]
    concrete = Concrete(learned)
    points = [[result.counterexample["gap"]], [result.witness["with gap"]]]  # type: ignore[index]
    y = concrete.outputs(torch.tensor(points, dtype=torch.float64))[:, 0].tolist()
    assert y == [result.witness["accel there"], result.witness["accel then"]]
    assert y[1] < y[0]


def test_only_what_the_expert_proves_is_a_guarantee() -> None:
    expert = parse(EXPERT.replace("constant(1)", "constant(2)"), "expert.fz")
    names = [g.name for g in kept_guarantees(expert, expert, limits=FAST)]
    assert "accel within [-1, 1]" not in names
    assert "accel monotone increasing in gap" in names

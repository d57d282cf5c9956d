"""A finished run stays finished when TrainConfig grows a field with a default."""

from __future__ import annotations

from fuzzc.agents.experiments.cells import alike


def test_a_key_only_one_side_has_must_hold_its_default() -> None:
    assert alike({"steps": 100}, {"steps": 100, "eval_every": 0})
    assert alike({"steps": 100, "curve_episodes": 5}, {"steps": 100})
    assert not alike({"steps": 100}, {"steps": 100, "eval_every": 50})
    assert not alike({"steps": 100}, {"steps": 200})
    assert not alike({"steps": 100, "colour": 1}, {"steps": 100})  # not a TrainConfig field

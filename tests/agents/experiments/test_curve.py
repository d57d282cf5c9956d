"""`fuzzc train --eval-every`: evaluations.csv from step 0, resumed without duplicate rows."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from fuzzc.agents.train import TrainConfig, train
from fuzzc.errors import FuzzcError

REPO = Path(__file__).resolve().parents[3]


def small(out: Path, **settings: object) -> TrainConfig:
    values: dict[str, object] = {
        "env_id": "fuzzc/DriftPendulum-v0",
        "out": out,
        "rules": REPO / "rules" / "pendulum.fz",
        "steps": 1024,
        "n_envs": 2,
        "eval_episodes": 2,
        "eval_every": 256,
        "curve_episodes": 2,
        "checkpoint_every": 512,
        "learner": {"n_steps": 128},
    }
    values.update(settings)
    return TrainConfig(**values)  # type: ignore[arg-type]


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_an_interrupted_run_resumes_its_curve_without_duplicates(tmp_path: Path) -> None:
    whole = tmp_path / "whole"
    train(small(whole))
    curve = rows(whole / "evaluations.csv")
    assert [int(r["step"]) for r in curve] == [0, 256, 512, 768, 1024]
    assert {"return", "failure", "intervention_share", "fuzzy_contribution"} <= set(curve[0])
    # Step 0 is the warm start: the rules' own episodes, not a learned policy's.
    assert float(curve[0]["return"]) < 0

    broken = tmp_path / "broken"

    def stop(row: dict[str, object]) -> None:
        if row["step"] == 768:  # past the checkpoint at 512: the 768 row must not survive twice
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(small(broken), progress=stop)
    before = rows(broken / "evaluations.csv")
    assert [int(r["step"]) for r in before] == [0, 256, 512, 768]
    train(small(broken), resume=True)
    resumed = rows(broken / "evaluations.csv")
    # The checkpoint (512) covers the first three rows: kept as written; the 768 row of the
    # killed part is dropped and evaluated again, once. (Whether the resumed training itself
    # matches the unbroken run is the learners' property, tests/agents/test_train.py.)
    assert [r["step"] for r in resumed] == [r["step"] for r in curve]
    assert resumed[:3] == before[:3]
    # Step 0 is the same warm start in both runs (up to float summation order).
    assert float(resumed[0]["return"]) == pytest.approx(float(curve[0]["return"]), rel=1e-6)


def test_eval_every_must_not_be_negative(tmp_path: Path) -> None:
    with pytest.raises(FuzzcError, match="--eval-every"):
        small(tmp_path, eval_every=-1)

"""`--force` retrains every run (it used to only re-evaluate a run whose evaluation was there),
and a run whose rule file was edited is another run, though the file's path is the same (the
quick study once reused runs of the files before they marked `learn`)."""

from __future__ import annotations

import json
from pathlib import Path

from fuzzc.agents.experiments.config import load_experiment
from fuzzc.agents.experiments.runner import run_experiment

REPO = Path(__file__).resolve().parents[3]


def setup(tmp_path: Path) -> Path:
    rules = tmp_path / "control.fz"
    rules.write_text((REPO / "rules" / "control.fz").read_text(encoding="utf-8"), "utf-8")
    config = tmp_path / "exp.toml"
    config.write_text(
        """seeds = 1
variants = ["rules", "advisory-additive"]
workers = 1

[tasks.cartpole]
env = "fuzzc/DriftCartPole-v0"
rules = "control.fz"
steps = 128
n_envs = 2
metric = "failure"
direction = "down"
eval_every = 64
eval_episodes = 1
final_episodes = 1

[tasks.cartpole.env_kwargs]
max_steps = 30

[tasks.cartpole.learner]
n_steps = 32

[statistics]
bootstrap = 100
""",
        "utf-8",
    )
    return config


def done(out: Path) -> dict[str, str]:
    return {
        variant: json.loads((out / f"runs/cartpole/{variant}/seed0/run.json").read_text())["done"]
        for variant in ("rules", "advisory-additive")
    }


def test_force_retrains_and_an_edited_rule_file_is_another_run(tmp_path: Path) -> None:
    config, out = setup(tmp_path), tmp_path / "out"
    run_experiment(load_experiment(config), out)
    assert done(out) == {"rules": "evaluated", "advisory-additive": "trained"}
    run_experiment(load_experiment(config), out)  # finished: nothing runs, markers stay
    assert done(out) == {"rules": "evaluated", "advisory-additive": "trained"}
    hybrid = out / "runs/cartpole/advisory-additive/seed0"
    (hybrid / "run.json").write_text(
        json.dumps({**json.loads((hybrid / "run.json").read_text()), "done": "stale"})
    )
    run_experiment(load_experiment(config), out, force=True)
    assert done(out)["advisory-additive"] == "trained"  # not "evaluated": trained again
    rules = tmp_path / "control.fz"
    rules.write_text(rules.read_text("utf-8").replace("with 0.3 learn", "with 0.25 learn"), "utf-8")
    run_experiment(load_experiment(config), out)
    assert done(out)["advisory-additive"] == "trained"
    assert "with 0.25 learn" in (hybrid / "rules.fz").read_text("utf-8")
    fingerprint = json.loads((out / "runs/cartpole/rules/seed0/run.json").read_text())
    assert len(fingerprint["fingerprint"]["rules_sha256"]) == 64

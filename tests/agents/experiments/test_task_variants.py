"""A task's own `variants`: an expensive task may leave some of the experiment's variants out
(quick.toml runs the ablations on the PPO tasks only). The runs, the cells, the overall
probability of improvement and the table all follow it."""

from __future__ import annotations

from pathlib import Path

import pytest

from fuzzc.agents.experiments import plan
from fuzzc.agents.experiments.config import load_experiment
from fuzzc.agents.experiments.report import table
from fuzzc.agents.experiments.results import cell_figures
from fuzzc.errors import FuzzcError

REPO = Path(__file__).resolve().parents[3]
RULES = (REPO / "rules" / "control.fz").as_posix()


def config(tmp_path: Path, own: str) -> Path:
    task = f"""
[tasks.{{name}}]
env = "fuzzc/DriftCartPole-v0"
rules = "{RULES}"
steps = 256
metric = "failure"
direction = "down"
"""
    text = 'seeds = 2\nvariants = ["drl", "rules", "advisory-additive", "no-warm-start"]\n'
    text += task.format(name="cheap") + task.format(name="costly") + own
    path = tmp_path / "exp.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_task_runs_only_its_own_variants_in_the_experiments_order(tmp_path: Path) -> None:
    experiment = load_experiment(config(tmp_path, 'variants = ["rules", "drl"]\n'))
    cheap, costly = experiment.tasks
    assert cheap.variants == () and costly.variants == ("drl", "rules")
    assert experiment.runs_on(cheap) == experiment.variants
    assert [t.name for t in experiment.tasks_of("no-warm-start")] == ["cheap"]
    runs = plan.main_runs(experiment, tmp_path / "out", {})
    assert len(runs) == 2 * 4 + 2 * 2
    assert {(r.task.name, r.variant) for r in runs if r.task.name == "costly"} == {
        ("costly", "drl"),
        ("costly", "rules"),
    }


def test_the_table_says_not_run_where_a_task_leaves_a_variant_out(tmp_path: Path) -> None:
    experiment = load_experiment(config(tmp_path, 'variants = ["drl", "rules"]\n'))
    cells = [
        cell_figures(t, v, [], None, experiment.statistics)
        for t in experiment.tasks
        for v in experiment.runs_on(t)
    ]
    text = table(experiment, cells)
    costly = text.split("**costly**")[1]
    first = costly.splitlines()[1]  # the primary metric's row
    assert first.count("not run") == 2 and "not run" not in text.split("**costly**")[0]


@pytest.mark.parametrize(
    ("own", "message"),
    [
        ('variants = ["drl", "gating"]\n', r"tasks.costly.variants\[1\]: unknown value"),
        ("variants = []\n", "tasks.costly.variants: expected a non-empty list"),
    ],
)
def test_a_variant_the_experiment_does_not_run_is_refused(
    tmp_path: Path, own: str, message: str
) -> None:
    with pytest.raises(FuzzcError, match=message):
        load_experiment(config(tmp_path, own))

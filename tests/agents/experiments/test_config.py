"""Experiment configurations: every mistake is one line naming the file and key, before any run."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc.agents.experiments.config import load_experiment
from fuzzc.cli import app
from fuzzc.errors import FuzzcError

REPO = Path(__file__).resolve().parents[3]
RULES = (REPO / "rules" / "control.fz").as_posix()
TASK = f"""
[tasks.cartpole]
env = "fuzzc/DriftCartPole-v0"
rules = "{RULES}"
steps = 256
metric = "failure"
direction = "down"
"""


def write(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_a_valid_configuration_reads_with_its_defaults(tmp_path: Path) -> None:
    experiment = load_experiment(write(tmp_path, 'seeds = 3\nvariants = ["drl", "rules"]\n' + TASK))
    assert experiment.seeds == (0, 1, 2)
    (task,) = experiment.tasks
    assert (task.algo, task.n_envs, task.shift, task.eval_every) == ("ppo", 4, "both", 25)
    assert task.metrics == ("failure",)
    assert task.rules == Path(RULES)


NO_RULES = TASK.replace(f'rules = "{RULES}"\n', "")
MISTAKES = [
    ('seeds = 2\nvariants = ["drl", "advisory"]\n' + TASK, "variants[1]: unknown value"),
    ("seeds = 2\n" + TASK.replace("DriftCartPole", "CartPole"), "tasks.cartpole.env: unknown"),
    ("seeds = 2\n" + TASK.replace(RULES, "missing.fz"), "tasks.cartpole.rules: no such file"),
    ("seeds = 2\n" + TASK.replace('"failure"', '"success"'), "tasks.cartpole.metric: unknown"),
    ("seeds = 2\n" + TASK + "colour = 1\n", "tasks.cartpole.colour: unknown key"),
    ("seeds = 2\n" + TASK.replace('"down"', '"sideways"'), "tasks.cartpole.direction"),
    ("seeds = [0, 1]\ntuning_seeds = [1, 2]\n" + TASK, "tuning_seeds: must be held out"),
    ("seeds = 0\n" + TASK, "seeds: must be at least 1"),
    (TASK, "seeds: missing"),
    ("seeds = 2\n[sweep]\nbeta = [0.1]\n" + TASK, "sweep: a sweep needs held-out"),
    ('seeds = 2\nvariants = ["rules"]\n' + NO_RULES, "tasks.cartpole.rules: missing"),
]


@pytest.mark.parametrize(("text", "message"), MISTAKES)
def test_mistakes_name_the_file_and_key(tmp_path: Path, text: str, message: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(FuzzcError) as caught:
        load_experiment(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert message in str(caught.value)


def test_sample_efficiency_may_read_another_curve(tmp_path: Path) -> None:
    path = write(tmp_path, "seeds = 2\n" + TASK + 'efficiency_metric = "return"\n')
    (task,) = load_experiment(path).tasks
    assert (task.efficiency_metric, task.efficiency_direction) == ("return", "up")
    (task,) = load_experiment(write(tmp_path, "seeds = 2\n" + TASK)).tasks
    assert (task.efficiency_metric, task.efficiency_direction) == ("failure", "down")
    path = write(tmp_path, "seeds = 2\n" + TASK + 'efficiency_metric = "length"\n')
    with pytest.raises(FuzzcError, match="tasks.cartpole.efficiency_direction: missing"):
        load_experiment(path)


def test_bad_toml_names_its_line(tmp_path: Path) -> None:
    path = write(tmp_path, "seeds = 2\nname = \n")
    with pytest.raises(FuzzcError, match=r"not valid TOML: .*line 2"):
        load_experiment(path)


def test_a_bad_rule_file_is_located(tmp_path: Path) -> None:
    broken = write(tmp_path, "system s\ninput x [0, 1\n", name="broken.fz")
    path = write(tmp_path, "seeds = 2\n" + TASK.replace(RULES, broken.as_posix()))
    with pytest.raises(FuzzcError, match=r"tasks\.cartpole\.rules: .*broken\.fz:\d+:\d+"):
        load_experiment(path)


def test_tasks_from_a_sibling_file_merge_key_by_key(tmp_path: Path) -> None:
    write(tmp_path, TASK + "[tasks.cartpole.learner]\nn_steps = 64\n", name="tasks.toml")
    path = write(
        tmp_path,
        'seeds = 2\ntasks_from = "tasks.toml"\n[tasks.cartpole]\nsteps = 128\n'
        "[tasks.cartpole.learner]\nlearning_rate = 0.001\n",
    )
    (task,) = load_experiment(path).tasks
    assert task.steps == 128
    assert dict(task.learner) == {"n_steps": 64, "learning_rate": 0.001}
    assert task.env == "fuzzc/DriftCartPole-v0"


def test_the_shipped_configurations_read(tmp_path: Path) -> None:
    for name in ("tiny", "quick", "full"):
        experiment = load_experiment(REPO / "examples" / "experiments" / f"{name}.toml")
        assert experiment.tasks
    assert len(load_experiment(REPO / "examples/experiments/quick.toml").seeds) >= 5
    assert len(load_experiment(REPO / "examples/experiments/full.toml").seeds) == 10


def test_the_command_refuses_before_running(tmp_path: Path) -> None:
    path = write(tmp_path, 'seeds = 2\nvariants = ["drl", "advisory"]\n' + TASK)
    result = CliRunner().invoke(app, ["experiment", str(path), "--out", str(tmp_path / "x")])
    assert result.exit_code == 1
    assert "variants[1]: unknown value 'advisory'" in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "x").exists()

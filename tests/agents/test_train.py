"""`fuzzc train` / `fuzzc evaluate`: run directories, warm start, what learns, resuming."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from fuzzc.agents import common
from fuzzc.agents.episodes import run_rules
from fuzzc.agents.train import TrainConfig, build_agent, evaluate_agent, train
from fuzzc.api import load_system, parse_text
from fuzzc.cli import app
from fuzzc.errors import FuzzcError

REPO = Path(__file__).resolve().parents[2]
RULES = REPO / "rules"
PENDULUM = "fuzzc/DriftPendulum-v0"
runner = CliRunner()


def small(out: Path, **settings: object) -> TrainConfig:
    values: dict[str, object] = {
        "env_id": PENDULUM,
        "out": out,
        "rules": RULES / "pendulum.fz",
        "steps": 1024,
        "n_envs": 2,
        "eval_episodes": 2,
        "learner": {"n_steps": 128},
    }
    values.update(settings)
    return TrainConfig(**values)  # type: ignore[arg-type]


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_a_run_directory_holds_what_it_promises(tmp_path: Path) -> None:
    summary = train(small(tmp_path / "run"), argv=["fuzzc", "train"])
    out = tmp_path / "run"
    assert {p.name for p in out.iterdir()} == {
        "config.json",
        "rules.fz",
        "metrics.csv",
        "checkpoint.pt",
        "learned.fz",
        "evaluation.json",
    } | ({"tensorboard"} if importlib.util.find_spec("tensorboard") else set())
    record = json.loads((out / "config.json").read_text())
    assert record["config"]["seed"] == 0 and record["argv"] == ["fuzzc", "train"]
    assert set(record["versions"]) == {"fuzzc", "torch", "gymnasium", "numpy", "python"}
    metrics = rows(out / "metrics.csv")
    assert [int(r["step"]) for r in metrics] == [256, 512, 768, 1024]  # 2 envs x 128 steps
    assert all(float(r["lambda"]) == 1.0 for r in metrics)
    assert summary.steps == 1024
    # The learned rules are a valid file: pendulum.fz marks its sets and consequents `learn`,
    # so their numbers may move, and nothing else does.
    assert _shape(load_system(out / "learned.fz")) == _shape(load_system(RULES / "pendulum.fz"))
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["metrics"]["length"]["mean"] == 200.0
    assert 0.0 <= evaluation["intervention_share"] <= 1.0
    assert evaluation["fuzzy_contribution"] > 0.0  # the rules move the actor's proposal


def test_step_zero_evaluates_like_fuzzc_run(tmp_path: Path) -> None:
    # The actor's head starts at zero, lambda = 1: the first evaluation is the rules' own.
    config = small(tmp_path / "run", eval_episodes=4)
    agent = build_agent(config, load_system(RULES / "pendulum.fz"))
    ours = evaluate_agent(agent, config, episodes=4, seed=0)
    rules = run_rules(load_system(RULES / "pendulum.fz"), PENDULUM, episodes=4, seed=0)
    theirs = rules.summary()
    assert ours["metrics"]["return"]["mean"] == pytest.approx(theirs["return"][0], rel=1e-9)
    assert ours["metrics"]["return"]["std"] == pytest.approx(theirs["return"][1], rel=1e-9)
    agent.learner.close()


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_step_zero_with_a_supervisory_block_evaluates_like_fuzzc_run(
    tmp_path: Path, algo: str
) -> None:
    # nav.fz's `avoid` block is supervisory: `fuzzc run` executes the roles as the agent does
    # (it blended every block as one controller before, and the two disagreed on navigation).
    config = small(
        tmp_path / "run",
        env_id="fuzzc/DynamicNav-v0",
        rules=RULES / "nav.fz",
        algo=algo,
        eval_episodes=6,
        learner={"n_steps": 128} if algo == "ppo" else {},
    )
    system = load_system(RULES / "nav.fz")
    agent = build_agent(config, system)
    ours = evaluate_agent(agent, config, episodes=6, seed=0)
    theirs = run_rules(system, "fuzzc/DynamicNav-v0", episodes=6, seed=0).summary()
    blended = run_rules(system, "fuzzc/DynamicNav-v0", episodes=6, seed=0, roles=False)
    for metric in ("return", "success", "length"):
        assert ours["metrics"][metric]["mean"] == pytest.approx(theirs[metric][0], rel=1e-6)
    assert blended.summary()["return"][0] != pytest.approx(theirs["return"][0], rel=1e-3)
    agent.learner.close()


# pendulum.fz with its own `learn` marks taken off: only the one a test adds learns.
LEARNING = re.sub(r" learn$", "", (RULES / "pendulum.fz").read_text(encoding="utf-8"), flags=re.M)


def _shape(system):  # type: ignore[no-untyped-def]
    """The system with every number a trainer may move blanked out."""

    def variable(v):  # type: ignore[no-untyped-def]
        return replace(v, terms=tuple(replace(t, params=()) for t in v.terms))

    blocks = tuple(
        replace(b, rules=tuple(replace(r, weight=0.0) for r in b.rules)) for b in system.rule_blocks
    )
    return replace(
        system,
        inputs=tuple(variable(v) for v in system.inputs),
        outputs=tuple(variable(v) for v in system.outputs),
        rule_blocks=blocks,
    )


def learning_file(tmp_path: Path) -> tuple[Path, str, str]:
    """pendulum.fz with one input set marked `learn`; (path, that term's name, another's)."""
    system = parse_text(LEARNING)
    variable = system.inputs[0]
    marked, other = variable.terms[0].name, variable.terms[1].name
    lines = LEARNING.splitlines()
    for i, line in enumerate(lines):
        if line.strip().startswith(f"term {marked} "):
            lines[i] = line + " learn"
            break
    path = tmp_path / "pendulum_learn.fz"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path, marked, other


def test_marked_sets_move_and_the_rest_stay(tmp_path: Path) -> None:
    path, marked, other = learning_file(tmp_path)
    train(small(tmp_path / "run", rules=path, fuzzy_lr=0.05))
    before, after = load_system(path), load_system(tmp_path / "run" / "learned.fz")
    terms_before = {t.name: t for t in before.inputs[0].terms}
    terms_after = {t.name: t for t in after.inputs[0].terms}
    assert terms_after[marked].params != terms_before[marked].params
    assert terms_after[other] == terms_before[other]
    assert after.inputs[1:] == before.inputs[1:] and after.outputs == before.outputs


def test_no_learn_fuzzy_keeps_the_rules(tmp_path: Path) -> None:
    path, _, _ = learning_file(tmp_path)
    train(small(tmp_path / "run", rules=path, learn_fuzzy=False))
    assert load_system(tmp_path / "run" / "learned.fz") == load_system(path)


def test_critic_warmup_holds_the_actor(tmp_path: Path) -> None:
    config = small(tmp_path / "run", critic_warmup=512)
    train(config)
    metrics = rows(tmp_path / "run" / "metrics.csv")
    # While the actor is held, the policy does not move: no clipping, KL exactly 0.
    held = [r for r in metrics if int(r["step"]) <= 512]
    assert held and all(float(r["approx_kl"]) == 0.0 for r in held[1:])
    assert any(float(r["approx_kl"]) != 0.0 for r in metrics if int(r["step"]) > 768)


def test_a_linear_weight_schedule(tmp_path: Path) -> None:
    train(small(tmp_path / "run", weight_schedule="linear", weight=1.0, weight_final=0.0))
    # Each row's lambda is the one its iteration acted with: progress 0, 1/4, 2/4, 3/4.
    lambdas = [float(r["lambda"]) for r in rows(tmp_path / "run" / "metrics.csv")]
    assert lambdas == pytest.approx([1.0, 0.75, 0.5, 0.25])


def test_drl_only_needs_no_rules(tmp_path: Path) -> None:
    summary = train(small(tmp_path / "run", rules=None))
    assert not (tmp_path / "run" / "learned.fz").exists()
    assert summary.evaluation["intervention_share"] == 0.0


def test_the_command_line(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["train", "--env", PENDULUM, "--rules", str(RULES / "pendulum.fz"), "-o", str(out)]
    args += ["--steps", "1024", "--n-envs", "2", "--eval-episodes", "2"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "intervention share" in result.output
    again = runner.invoke(app, args)
    assert again.exit_code == 1 and "already holds a run" in again.output
    (out / "notes.txt").write_text("mine")
    replaced = runner.invoke(app, [*args, "--force", "--seed", "1"])
    assert replaced.exit_code == 0, replaced.output
    assert json.loads((out / "config.json").read_text())["config"]["seed"] == 1
    assert (out / "notes.txt").read_text() == "mine"  # --force removes the run's files only
    both = runner.invoke(app, [*args, "--force", "--resume"])
    assert both.exit_code == 1 and "choose one" in both.output
    shown = runner.invoke(app, ["evaluate", str(out), "-n", "3", "--json"])
    assert shown.exit_code == 0, shown.output
    data = json.loads(shown.output)
    assert data["episodes"] == 3 and data["metrics"]["length"]["mean"] == 200.0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", PENDULUM, "--critic-warmup", "5000", "--steps", "1000"], "--critic-warmup"),
        (["--env", PENDULUM, "--role", "gating"], "--role needs --rules"),
        (["--env", "NoSuchEnv-v9"], "--env NoSuchEnv-v9"),
        (["--resume"], "no run to resume"),
        (["--env", PENDULUM, "--env-kwarg", "mass"], "expected KEY=VALUE"),
        (["--env", PENDULUM, "--env-kwarg", "wheels=3"], "unexpected keyword argument 'wheels'"),
        ([], "--env is required"),
    ],
)
def test_bad_flags_are_one_line_errors(tmp_path: Path, args: list[str], message: str) -> None:
    result = runner.invoke(app, ["train", "-o", str(tmp_path / "run"), *args])
    assert result.exit_code != 0
    assert message in result.output and "Traceback" not in result.output


def test_environment_settings_reach_training_and_evaluation(tmp_path: Path) -> None:
    # A calibrated schedule travels in env_kwargs; --shift only picks its kind, so the same
    # run evaluates with and without it.
    schedule = {"drift_start": 5, "drift_steps": 10, "drift_scale": 3.0}
    config = small(tmp_path / "run", rules=None, steps=256, shift="drift")
    config = TrainConfig.from_data(
        {**config.to_data(), "env_kwargs": {"mass": 1.5, "shift": schedule}}
    )
    agent = build_agent(config, None)
    env = agent.learner.envs.envs[0].unwrapped
    assert env.mass == 1.5 and env.schedule.drift_scale == 3.0 and env.schedule.kind == "drift"
    quiet = evaluate_agent(agent, config, 1, seed=3, shift="none")
    shifted = evaluate_agent(agent, config, 1, seed=3)
    assert quiet["shift"] == "none" and shifted["shift"] == "drift"
    assert quiet["metrics"]["return"]["mean"] != shifted["metrics"]["return"]["mean"]
    with pytest.raises(FuzzcError, match="disagrees"):
        build_agent(replace(config, env_kwargs={"shift": "abrupt"}), None)


def test_out_that_is_a_file(tmp_path: Path) -> None:
    target = tmp_path / "file"
    target.write_text("keep me")
    with pytest.raises(FuzzcError, match="not a directory"):
        train(small(target))
    assert target.read_text() == "keep me"


def test_evaluate_refuses_what_is_not_a_run(tmp_path: Path) -> None:
    result = runner.invoke(app, ["evaluate", str(tmp_path)])
    assert result.exit_code == 1 and "not a run directory" in result.output


def test_a_killed_run_resumes_to_the_unbroken_result(tmp_path: Path) -> None:
    def command(out: Path, *extra: str) -> list[str]:
        return [
            sys.executable, "-m", "fuzzc.cli", "train", "--env", PENDULUM,
            "--rules", str(RULES / "pendulum.fz"), "-o", str(out), "--steps", "2048",
            "--n-envs", "2", "--checkpoint-every", "512", "--eval-episodes", "2", "-q", *extra,
        ]  # fmt: skip

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    whole = tmp_path / "whole"
    subprocess.run(command(whole), check=True, env=env, capture_output=True)
    broken = tmp_path / "broken"
    process = subprocess.Popen(command(broken), env=env, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        log = broken / "metrics.csv"
        if (broken / "checkpoint.pt").exists() and log.exists() and len(rows(log)) >= 3:
            break
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert len(rows(broken / "metrics.csv")) < 8, "the run finished before it was killed"
    resumed = subprocess.run(
        [sys.executable, "-m", "fuzzc.cli", "train", "-o", str(broken), "--resume", "-q"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert resumed.returncode == 0, resumed.stderr

    def comparable(out: Path) -> list[dict[str, str]]:
        return [
            {k: v for k, v in r.items() if k != "steps_per_second"}
            for r in rows(out / "metrics.csv")
        ]

    assert comparable(broken) == comparable(whole)
    assert (broken / "learned.fz").read_text() == (whole / "learned.fz").read_text()
    assert json.loads((broken / "evaluation.json").read_text()) == json.loads(
        (whole / "evaluation.json").read_text()
    )


def everything_learns(tmp_path: Path) -> Path:
    """pendulum.fz with `learn` for the whole system: every set and rule weight learns."""
    environment = 'environment "fuzzc/DriftPendulum-v0"\n'
    assert environment in LEARNING
    path = tmp_path / "pendulum_all_learn.fz"
    path.write_text(LEARNING.replace(environment, environment + "learn\n"), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("algo", "learner", "steps"),
    [
        ("ppo", {"n_steps": 128}, 512),
        ("sac", {"learning_starts": 64, "batch_size": 32, "hidden": (32, 32)}, 128),
    ],
)
def test_the_rollout_acts_on_the_learned_sets(
    tmp_path: Path, algo: str, learner: dict[str, object], steps: int
) -> None:
    # Fused Adam writes parameters without moving their version counters, on which the
    # compiled module keys its graph-free plan (rollouts, evaluation): the learners move them.
    path = everything_learns(tmp_path)
    config = small(
        tmp_path / "run", rules=path, algo=algo, learner=learner, steps=steps, fuzzy_lr=0.05
    )
    config = replace(config, n_envs=2 if algo == "ppo" else 1)
    agent = build_agent(config, load_system(path))
    module = agent.layer.module
    x = torch.tensor([[0.1, 0.5, 1.0], [0.3, -1.0, 0.9], [-2.0, 3.0, 0.5]])
    with torch.no_grad():
        before = module(x)
    agent.learner.learn()
    with torch.no_grad():
        acted = module(x)  # the graph-free path a rollout takes
    learned = module(x).detach()  # the graph the update differentiates
    agent.learner.close()
    assert not torch.equal(learned, before)
    assert torch.equal(acted, learned)


def test_a_run_whose_rules_learn_resumes_to_the_unbroken_result(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # In process, killed between two checkpoints: the rows past the one at 512 are redone.
    path = everything_learns(tmp_path)

    def config(out: Path) -> TrainConfig:
        return small(out, rules=path, steps=1536, checkpoint_every=512, fuzzy_lr=0.05)

    train(config(tmp_path / "whole"))
    append = common.MetricsLog.append

    def killed_after_768(log: common.MetricsLog, row: dict[str, object]) -> None:
        append(log, row)
        if float(row["step"]) >= 768:  # type: ignore[arg-type]
            raise KeyboardInterrupt

    monkeypatch.setattr(common.MetricsLog, "append", killed_after_768)
    with pytest.raises(KeyboardInterrupt):
        train(config(tmp_path / "broken"))
    monkeypatch.setattr(common.MetricsLog, "append", append)
    assert not (tmp_path / "broken" / "learned.fz").exists()
    train(config(tmp_path / "broken"), resume=True)

    def comparable(out: Path) -> list[dict[str, str]]:
        return [
            {k: v for k, v in r.items() if k != "steps_per_second"}
            for r in rows(out / "metrics.csv")
        ]

    whole, broken = tmp_path / "whole", tmp_path / "broken"
    assert [int(r["step"]) for r in comparable(broken)] == list(range(256, 1537, 256))
    assert comparable(broken) == comparable(whole)
    learned = (whole / "learned.fz").read_text()
    assert load_system(whole / "learned.fz") != load_system(path)  # the sets did learn
    assert (broken / "learned.fz").read_text() == learned
    assert json.loads((broken / "evaluation.json").read_text()) == json.loads(
        (whole / "evaluation.json").read_text()
    )


def test_sac_step_zero_evaluates_like_fuzzc_run(tmp_path: Path) -> None:
    config = small(tmp_path / "run", algo="sac", n_envs=1, learner={})
    agent = build_agent(config, load_system(RULES / "pendulum.fz"))
    ours = evaluate_agent(agent, config, episodes=3, seed=0)
    rules = run_rules(load_system(RULES / "pendulum.fz"), PENDULUM, episodes=3, seed=0)
    assert ours["metrics"]["return"]["mean"] == pytest.approx(rules.summary()["return"][0])
    agent.learner.close()


def test_sac_trains_a_fused_agent(tmp_path: Path) -> None:
    path, marked, _ = learning_file(tmp_path)
    learner = {"learning_starts": 100, "batch_size": 32, "hidden": (32, 32)}
    summary = train(
        small(tmp_path / "run", algo="sac", rules=path, n_envs=1, steps=400, learner=learner)
    )
    assert summary.steps == 400
    learned = load_system(tmp_path / "run" / "learned.fz")
    term = next(t for t in learned.inputs[0].terms if t.name == marked)
    original = next(t for t in load_system(path).inputs[0].terms if t.name == marked)
    assert term.params != original.params  # psi learned through the critic
    with pytest.raises(FuzzcError, match="--critic-warmup is PPO's"):
        train(small(tmp_path / "other", algo="sac", n_envs=1, critic_warmup=100))


def test_init_from_an_earlier_run(tmp_path: Path) -> None:
    from fuzzc.agents.common import load_checkpoint

    train(small(tmp_path / "first"))
    config = small(tmp_path / "second", init_from=tmp_path / "first")
    agent = build_agent(config, load_system(RULES / "pendulum.fz"))
    from fuzzc.agents.train import _init_from

    _init_from(agent, tmp_path / "first")
    first = load_checkpoint(tmp_path / "first" / "checkpoint.pt")["policy"]
    now = agent.learner.policy.state_dict()
    assert all(torch.equal(first[k], now[k]) for k in first)
    agent.learner.close()
    with pytest.raises(FuzzcError, match="no checkpoint.pt"):
        train(small(tmp_path / "third", init_from=tmp_path / "nowhere"))


def test_any_gymnasium_environment_through_observation_bindings(tmp_path: Path) -> None:
    # rules/cartpole_obs.fz reads obs[2] and obs[3] of CartPole-v1: the rules alone balance it.
    config = small(tmp_path / "run", env_id="CartPole-v1", rules=RULES / "cartpole_obs.fz")
    agent = build_agent(config, load_system(RULES / "cartpole_obs.fz"))
    assert agent.feature_names is None
    assert agent.layer is not None and agent.layer.binding.sources == (("obs", 2), ("obs", 3))
    evaluation = evaluate_agent(agent, config, episodes=2, seed=0)
    assert evaluation["metrics"]["return"]["mean"] == 500.0
    agent.learner.close()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("from obs[3]", "reads obs[7], but CartPole-v1's observations have shape (4,)"),
        ("from obs[3, 0]", "reads obs[3, 0], but CartPole-v1's observations have shape (4,)"),
    ],
)
def test_an_observation_binding_that_does_not_fit(
    tmp_path: Path, change: str, message: str
) -> None:
    text = (RULES / "cartpole_obs.fz").read_text()
    text = text.replace("from obs[3]", "from obs[7]" if change == "from obs[3]" else change)
    path = tmp_path / "bad.fz"
    path.write_text(text)
    result = runner.invoke(
        app, ["train", "--env", "CartPole-v1", "--rules", str(path), "-o", str(tmp_path / "r")]
    )
    assert result.exit_code == 1 and message in result.output, result.output
    assert "bad.fz:" in result.output  # located at the input's line
    assert not (tmp_path / "r").exists()  # refused before any work


def test_named_features_need_a_fuzzc_environment(tmp_path: Path) -> None:
    result = runner.invoke(
        app,
        [
            "train",
            "--env",
            "Pendulum-v1",
            "--rules",
            str(RULES / "pendulum.fz"),
            "-o",
            str(tmp_path / "r"),
        ],
    )
    assert result.exit_code == 1
    assert "reads a named feature, and Pendulum-v1 has none" in result.output


def test_a_damaged_checkpoint_is_one_line_for_resume_and_evaluate(tmp_path: Path) -> None:
    out = tmp_path / "run"
    train(small(out))
    data = (out / "checkpoint.pt").read_bytes()
    (out / "checkpoint.pt").write_bytes(data[:100])
    for args in (["train", "-o", str(out), "--resume"], ["evaluate", str(out)]):
        result = runner.invoke(app, args)
        assert result.exit_code == 1, result.output
        assert "not a readable checkpoint" in result.output and "Traceback" not in result.output


def test_verify_refuses_learned_rules_that_lose_a_guarantee(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # rules/steer.fz proves `monotone decreasing in yaw`; "learning" that flips the tracking
    # law's yaw gain loses it.
    source = (RULES / "steer.fz").read_text()
    lane = {"env_id": "fuzzc/LaneKeep-v0", "rules": RULES / "steer.fz", "steps": 256}
    kept = train(small(tmp_path / "kept", verify="refuse", **lane))
    report = json.loads((tmp_path / "kept" / "verification.json").read_text())
    assert kept.learned is not None and not kept.broken
    names = {g["property"] for g in report["guarantees"]}
    assert "steering monotone decreasing in yaw" in names
    assert all(g["kept"] for g in report["guarantees"])

    broken = parse_text(source.replace("yaw=-0.5", "yaw=0.5"))
    monkeypatch.setattr("fuzzc.agents.fusion.learned_system", lambda layer: broken)
    out = tmp_path / "broken"
    with pytest.raises(FuzzcError, match=r"broke 1 guarantee.*monotone decreasing in yaw"):
        train(small(out, verify="refuse", **lane))
    assert not (out / "learned.fz").exists()
    assert "yaw=0.5" in (out / "learned.unverified.fz").read_text()
    assert (out / "evaluation.json").exists() and (out / "checkpoint.pt").exists()
    warned = train(small(out, verify="warn", **lane), force=True)
    assert warned.broken == ["steering monotone decreasing in yaw (refuted)"]
    assert warned.learned is not None and not (out / "learned.unverified.fz").exists()
    with pytest.raises(FuzzcError, match="--verify needs --rules"):
        small(tmp_path / "x", rules=None, verify="refuse")


@pytest.mark.parametrize("role", ["gating", "supervisory"])
def test_a_role_run_writes_files_the_checker_accepts(tmp_path: Path, role: str) -> None:
    # pendulum.fz's block says `role advisory additive`; made gating or supervisory, the fusion
    # goes (it was printed as `role gating additive`, which `fuzzc check` refuses).
    out = tmp_path / "run"
    train(small(out, steps=256, role=role), argv=["fuzzc", "train"])
    for name in ("rules.fz", "learned.fz"):  # the file as given, and as learned
        result = runner.invoke(app, ["check", str(out / name)])
        assert result.exit_code == 0, (name, result.output)
    text = (out / "learned.fz").read_text(encoding="utf-8")
    assert f"rules swing role {role}\n" in text and "additive" not in text

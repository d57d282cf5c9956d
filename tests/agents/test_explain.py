"""`fuzzc explain RUN_DIR`: one decision of a trained DriftCartPole hybrid, stage by stage, and
the global view over evaluation episodes (rule usage, rules that never fired, interventions)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc.agents.explain import decision_at, find_step, global_view, rollout
from fuzzc.agents.train import TrainConfig, load_run, train
from fuzzc.cli import app
from fuzzc.errors import FuzzcError

REPO = Path(__file__).resolve().parents[2]
CARTPOLE = "fuzzc/DriftCartPole-v0"
runner = CliRunner()


def guarded_rules() -> str:
    """rules/control.fz plus a rule that cannot fire, a supervisory block and a safety limit that
    forbids pushing right once the pole is about upright or leaning right (so it acts often)."""
    text = (REPO / "rules" / "control.fz").read_text(encoding="utf-8")
    edits = [
        ("    term right    s_shape(0, 0.1)\n", "    term right    s_shape(0, 0.1)\n"
         "    term tipping  s_shape(-0.01, 0)\n"),
        ("    term right   s_shape(0, 1)\nend\n\noutput",
         "    term right   s_shape(0, 1)\n    term runaway s_shape(1.95, 2)\nend\n\noutput"),
        ("    if position is left then push is left with 0.1 learn\nend\n",
         "    if position is left then push is left with 0.1 learn\n"
         "    rule dead: if drift is runaway then push is left\nend\n\n"
         "rules guard role supervisory\n"
         "    rule catch: if angle is right and spin is right then push is right\nend\n"),
        ("    push in [0, 1]\nend", "    push in [0, 1]\n"
         "    lean: if angle is tipping then push <= 0\nend"),
    ]  # fmt: skip
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    return text


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    where = tmp_path_factory.mktemp("explain")
    (where / "guard.fz").write_text(guarded_rules(), encoding="utf-8")
    config = TrainConfig(
        env_id=CARTPOLE,
        out=where / "run",
        rules=where / "guard.fz",
        steps=128,
        n_envs=2,
        eval_episodes=2,
        learner={"n_steps": 64},
    )
    train(config, argv=["fuzzc", "train"])
    return where / "run"


def test_the_replayed_rollout_is_the_runs_evaluation(run: Path) -> None:
    config, agent = load_run(run)
    evaluation = json.loads((run / "evaluation.json").read_text())
    lengths: dict[int, int] = {}
    for step in rollout(agent, config, 2, evaluation["seed"]):
        lengths[step.episode] = step.step + 1
    assert sum(lengths.values()) / 2 == evaluation["metrics"]["length"]["mean"]
    view = global_view(agent, config, 2, evaluation["seed"])
    assert view.steps == sum(lengths.values())
    # The same interventions and fuzzy contribution as evaluate_agent counted on that run.
    assert view.interventions["lean"]["count"] == evaluation["interventions"]["lean"] > 0
    assert view.contribution == pytest.approx(evaluation["fuzzy_contribution"])


def test_one_decision_stage_by_stage(run: Path) -> None:
    config, agent = load_run(run)
    decision = find_step(agent, config, 0, 2, config.seed + 10_000).decision
    assert (decision.episode, decision.step) == (0, 2)
    (part,) = decision.actions
    assert part.output == "push" and part.proposal in (0.0, 1.0) and part.fused in (0.0, 1.0)
    assert part.contribution == part.fused - part.proposal
    assert part.advisory is not None and 0.0 <= part.advisory <= 1.0
    assert decision.fusion == "additive" and decision.weight == 1.0
    # What the shield did is the gap between the fused and the executed action, by name.
    change = sum(r["change"] for r in decision.interventions)
    assert part.executed == pytest.approx(part.fused + change)
    for record in decision.interventions:
        assert record["by"] in ("lean", "supervisory guard")
    fired = decision.rules.fired
    assert fired and all(r.text and r.line for r in fired)
    assert all(set(r.shares) <= {"push@advisory", "push@supervisory"} for r in fired)
    texts = {r.label: r.text for r in decision.rules.rules}
    assert texts["dead"] == "rule dead: if drift is runaway then push is left"
    assert decision.features.keys() == {"angle", "spin", "position", "drift"}


def test_a_step_past_the_end_is_a_clear_error(run: Path) -> None:
    config, agent = load_run(run)
    with pytest.raises(FuzzcError, match=r"--step 400: episode 0 \(seed 10000\) ended after"):
        find_step(agent, config, 0, 400, 10_000)


def test_global_view_lists_usage_and_interventions(run: Path) -> None:
    config, agent = load_run(run)
    view = global_view(agent, config, 2, config.seed + 10_000)
    rows = {r["rule"]: r for r in view.usage.rows()}
    assert view.usage.never_fired == ["dead"]
    assert rows["dead"]["fired"] == 0 and rows["dead"]["moved"] == 0.0
    assert all(rows[f"balance.{k}"]["fired"] > 0 for k in range(8))
    assert rows["catch"]["role"] == "supervisory" and rows["catch"]["line"] is not None
    lean = view.interventions["lean"]
    assert lean["count"] > 0 and lean["max_change"] == 1.0  # push 1 clipped to 0
    # Each step's fuzzy contribution is shared among the advisory rules, so their moves add up.
    advisory = sum(r["moved"] for r in rows.values() if r["role"] == "advisory")
    assert advisory == pytest.approx(view.contribution)


def test_a_state_by_hand(run: Path) -> None:
    config, agent = load_run(run)
    values = {"obs[0]": 0.0, "obs[1]": 0.0, "obs[2]": 0.05, "obs[3]": 0.0}
    values |= {"pole_angle": 0.05, "angular_velocity": 0.0, "cart_position": 0.0}
    values |= {"cart_velocity": 0.0}
    decision = decision_at(agent, config, values)
    assert decision.features["angle"] == pytest.approx(0.05)
    (part,) = decision.actions
    assert part.executed == 0.0  # tipping right: `lean` forbids pushing right
    if part.fused == 1.0:
        assert [r["by"] for r in decision.interventions] == ["lean"]
    del values["cart_velocity"]
    with pytest.raises(FuzzcError, match="missing a value for cart_velocity"):
        decision_at(agent, config, values)


def test_cli_decision_global_view_json_and_html(run: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["explain", str(run), "--episode", "0", "--step", "1"])
    assert result.exit_code == 0, result.output
    for shown in ("the action (fusion additive", "push@advisory", "rules that fired"):
        assert shown in result.stdout
    result = runner.invoke(app, ["explain", str(run), "--episodes", "2", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["never_fired"] == ["dead"] and data["interventions"]["lean"]["count"] > 0
    assert [r["rule"] for r in data["rules"]][-2:] == ["dead", "catch"]
    page = tmp_path / "report.html"
    result = runner.invoke(app, ["explain", str(run), "--episodes", "1", "--html", str(page)])
    assert result.exit_code == 0, result.output
    text = page.read_text(encoding="utf-8")
    assert text.count("<table>") == 3 and text.count('src="data:image/png;base64,') == 1
    assert "candidates to delete" in text and "<td>dead</td>" in text
    one = tmp_path / "decision.html"
    args = ["explain", str(run), "--episode", "0", "--step", "1", "--html", str(one), "--json"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["step"] == 1
    text = one.read_text(encoding="utf-8")
    assert "the action, stage by stage" in text and "rules that fired" in text
    assert text.count('src="data:image/png;base64,') == 1
    result = runner.invoke(app, ["explain", str(run), "--episode", "0"])
    assert result.exit_code == 1 and "--episode and --step go together" in result.stderr


def test_record_writes_captioned_frames(run: Path, tmp_path: Path) -> None:
    from PIL import Image

    from fuzzc.agents.explain import caption

    config, agent = load_run(run)
    first = next(rollout(agent, config, 1, config.seed + 10_000))
    lines = caption(first)
    assert lines[0].startswith("episode 0 step 0: push=")
    assert (
        lines[1]
        == f"{first.decision.rules.fired[0].strength:.2f} {first.decision.rules.fired[0].text}"
    )
    out = tmp_path / "run.gif"
    args = ["record", str(run), "--episodes", "2", "--max-steps", "3", "-o", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "(6 frames)" in result.stdout
    with Image.open(out) as image:
        assert image.n_frames == 6 and image.size == (600, 400)
    result = runner.invoke(app, ["record", str(run), "-o", str(tmp_path / "run.png")])
    assert result.exit_code == 1 and "write a .gif or an .mp4" in result.stderr
    assert not (tmp_path / "run.png").exists()


PENDULUM = "fuzzc/DriftPendulum-v0"


def pendulum_agent(tmp_path: Path, **settings: object):  # type: ignore[no-untyped-def]
    from fuzzc.agents.train import build_agent
    from fuzzc.api import load_system

    values: dict[str, object] = {
        "env_id": PENDULUM,
        "out": tmp_path / "unused",
        "rules": REPO / "rules" / "pendulum.fz",
        "steps": 256,
        "n_envs": 2,
    }
    if settings.get("algo") != "sac":
        values["learner"] = {"n_steps": 32}
    values.update(settings)
    config = TrainConfig(**values)  # type: ignore[arg-type]
    return config, build_agent(config, load_system(REPO / "rules" / "pendulum.fz"))


@pytest.mark.parametrize(
    ("settings", "fused"),
    [
        # mixture: alpha * actor + (1 - alpha) * F, alpha = 0.05 at the start
        ({"fusion": "mixture"}, lambda a, alpha: alpha * a.proposal + (1 - alpha) * a.advisory),
        # gating: the mean moves by the gate towards the safe action
        ({"role": "gating"}, lambda a, alpha: a.proposal + a.gate * (a.safe - a.proposal)),
        # SAC, additive: the squashed draw's centre is 0, so the fused action is F
        ({"algo": "sac"}, lambda a, alpha: a.proposal + a.advisory),
    ],
    ids=["mixture", "gating", "sac"],
)
def test_continuous_decisions_follow_the_fusion(tmp_path: Path, settings, fused) -> None:  # type: ignore[no-untyped-def]
    config, agent = pendulum_agent(tmp_path, **settings)
    step = next(rollout(agent, config, 1, 3))
    d = step.decision
    (part,) = d.actions
    assert part.output == "torque"
    if "fusion" in settings:
        assert d.fusion == "mixture" and d.alpha == pytest.approx(0.05)
    if "role" in settings:
        assert part.gate is not None and 0.0 <= part.gate <= 1.0 and part.advisory is None
        assert part.safe is not None
    else:
        assert part.advisory is not None
    assert part.fused == pytest.approx(fused(part, d.alpha), abs=1e-6)
    assert part.contribution == pytest.approx(part.fused - part.proposal)
    change = sum(r["change"] for r in d.interventions)
    assert part.executed == pytest.approx(part.fused + change, abs=1e-6)

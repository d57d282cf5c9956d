"""`fuzzc export-policy RUN --to onnx`: the graph onnxruntime runs is the policy torch runs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from fuzzc.cli import app
from fuzzc.errors import FuzzcError

onnx = pytest.importorskip("onnx", reason="the optional extra onnx is not installed")
onnxruntime = pytest.importorskip("onnxruntime", reason="the optional extra onnx is not installed")

from fuzzc.agents.train import TrainConfig, load_run, train  # noqa: E402
from fuzzc.commands.export_policy import _smooth_outputs, export_onnx, policy_graph  # noqa: E402

RULES = Path(__file__).resolve().parents[3] / "rules"
runner = CliRunner()


def _train(where: Path, env: str, rules: str, algo: str) -> Path:
    learner = {"n_steps": 64} if algo == "ppo" else {}
    config = TrainConfig(
        env_id=env,
        out=where / "run",
        rules=RULES / rules,
        algo=algo,
        steps=128,
        n_envs=2 if algo == "ppo" else 1,
        eval_episodes=1,
        learner=learner,
    )
    train(config, argv=["fuzzc", "train"])
    return where / "run"


@pytest.fixture(scope="module")
def cartpole(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """PPO on a Discrete action space (the fused logits' argmax)."""
    return _train(
        tmp_path_factory.mktemp("cartpole"), "fuzzc/DriftCartPole-v0", "control.fz", "ppo"
    )


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """SAC on a Box action space (the fused deterministic action, clipped)."""
    return _train(
        tmp_path_factory.mktemp("pendulum"), "fuzzc/DriftPendulum-v0", "pendulum.fz", "sac"
    )


def _run_onnx(path: Path, feed: dict[str, torch.Tensor]) -> torch.Tensor:
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = {i.name for i in session.get_inputs()}
    (action,) = session.run(["action"], {k: v.numpy() for k, v in feed.items() if k in names})
    return torch.from_numpy(action)


def test_the_exported_continuous_policy_matches_torch_and_the_run(
    pendulum: Path, tmp_path: Path
) -> None:
    out = tmp_path / "pendulum.onnx"
    argv = ["export-policy", str(pendulum), "--to", "onnx", "-o", str(out), "--check-rows", "32"]
    result = runner.invoke(app, argv)
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "inputs obs (1, 3)" in text and "differ by at most" in text
    model = onnx.load(str(out))
    onnx.checker.check_model(model)
    assert [o.name for o in model.graph.output] == ["action"]
    # fresh inputs, not the check's: the file's graph is the run's deterministic policy
    config, agent = load_run(pendulum)
    g = torch.Generator().manual_seed(5)
    obs = torch.rand(40, 3, generator=g) * 4 - 2
    features = torch.rand(40, 3, generator=g) * 4 - 2
    got = torch.cat(
        [
            _run_onnx(out, {"obs": obs[i : i + 1], "features": features[i : i + 1]})
            for i in range(40)
        ]
    )
    with torch.no_grad():
        want = policy_graph(config, agent)(obs, features)
    assert got.shape == (40, 1)
    assert float((got - want).abs().max()) < 1e-5


def test_the_exported_discrete_policy_picks_the_torch_action(cartpole: Path) -> None:
    data, report = export_onnx(cartpole, batch=4, rows=64)
    assert report["discrete"] and report["batch"] == 4 and report["rows"] == 64
    assert report["onnx_vs_torch"] == 0.0
    session = onnxruntime.InferenceSession(data, providers=["CPUExecutionProvider"])
    assert [i.shape for i in session.get_inputs()] == [[4, 4]] * len(session.get_inputs())
    config, agent = load_run(cartpole)
    obs = torch.tensor([[0.0, 0.0, 0.15, 1.0]] * 2 + [[0.0, 0.0, -0.15, -1.0]] * 2)
    names = [i.name for i in session.get_inputs()]
    feed = {"obs": obs.numpy(), "features": obs.numpy()}  # features are the state itself here
    (action,) = session.run(["action"], {n: feed[n] for n in names})
    with torch.no_grad():
        want = policy_graph(config, agent)(obs, obs)
    assert action.tolist() == want.tolist()
    assert action.dtype.kind == "i"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--to", "fll"], "--to 'fll': the formats are onnx"),
        (["-o", "{dir}"], "is a directory"),
        (["-o", "/proc/policy.onnx"], "policy.onnx"),
    ],
)
def test_bad_flags_are_one_line(
    pendulum: Path, tmp_path: Path, argv: list[str], message: str
) -> None:
    argv = [a.replace("{dir}", str(tmp_path)) for a in argv]
    result = runner.invoke(app, ["export-policy", str(pendulum), *argv])
    assert result.exit_code == 1
    assert message in result.output and "Traceback" not in result.output
    assert not list(tmp_path.iterdir())


def test_a_folder_that_is_no_run_is_one_line(tmp_path: Path) -> None:
    result = runner.invoke(app, ["export-policy", str(tmp_path), "-o", str(tmp_path / "p.onnx")])
    assert result.exit_code == 1
    assert "not a run directory" in result.output
    assert not (tmp_path / "p.onnx").exists()


def test_rules_smooth_mode_refuses_are_refused_with_the_reason() -> None:
    from fuzzc.language.parser import parse

    chained = parse(
        """\
system chained
input x [0, 1]
    term all ramp(0, 1)
end
output y [0, 1]
    term one constant(1)
    defuzzifier weighted_average
    default 0
end
output z [0, 2]
    term twice function("2 * y")
    defuzzifier weighted_average
    default 0
end
rules r
    if x is all then y is one and z is twice
end
""",
        "chained.fz",
    )

    class Layer:
        class module:  # noqa: N801 - stands for the layer's compiled module
            @staticmethod
            def to_ir():  # type: ignore[no-untyped-def]
                return chained

        _degree_columns: list = []

    with pytest.raises(FuzzcError) as caught:
        _smooth_outputs(Layer())
    assert "smooth mode refuses them" in caught.value.message
    assert "reads the output 'y'" in caught.value.message

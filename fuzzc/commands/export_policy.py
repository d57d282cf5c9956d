"""`fuzzc export-policy RUN_DIR --to onnx`: a trained run's deterministic fused policy as ONNX.

The graph is what `fuzzc evaluate` executes, with the rules in smooth mode: the actor's
deterministic action fused with the rules' advice (`FusedPolicy.deterministic` for SAC, the
fused distribution's mode for PPO), clipped into a Box action space's bounds. The rules are
compiled from their learned values (`FuzzyLayer.module.to_ir()`), fixed, in smooth mode: the
formulas a verifier such as auto_LiRPA or alpha-beta-CROWN can bound. Before the file is
written, the graph is run by onnxruntime on random inputs and compared with torch.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Annotated, Any

import typer

from fuzzc.commands.common import Debug, check_writable, console, reporting, write_atomic
from fuzzc.errors import FuzzcError

FORMATS = ("onnx",)
OPSET = 17
# onnxruntime computes in float32 like torch, in another order: this far apart is one graph.
TOLERANCE = 1e-4


def _register_symbolics() -> None:
    """ONNX has no expm1 or log1p: exp(x) - 1 and log(1 + x) (the same numbers, without the
    extra precision near 0; the check below measures what that costs)."""
    import torch

    def expm1(g: Any, x: Any) -> Any:
        one = g.op("Constant", value_t=torch.tensor(1.0))
        return g.op("Sub", g.op("Exp", x), g.op("CastLike", one, x))

    def log1p(g: Any, x: Any) -> Any:
        one = g.op("Constant", value_t=torch.tensor(1.0))
        return g.op("Log", g.op("Add", x, g.op("CastLike", one, x)))

    torch.onnx.register_custom_op_symbolic("aten::expm1", expm1, OPSET)
    torch.onnx.register_custom_op_symbolic("aten::log1p", log1p, OPSET)


def _smooth_outputs(layer: Any) -> Any:
    """The layer's `outputs(x)` (role columns, then degree columns) from a smooth-mode module
    of the learned rules, as a function of x only: no fast path, no row loop, no caches."""
    import torch

    from fuzzc.analysis.verify import fixed
    from fuzzc.compiler.compile import compile_system

    learned = layer.module.to_ir()
    try:
        module = compile_system(fixed(learned), mode="smooth", dtype=torch.float32)
    except FuzzcError as err:
        raise FuzzcError(
            f"the rules cannot be exported: smooth mode refuses them ({err.message})",
            hint="export-policy writes the smooth-mode formulas; exact-mode-only constructs "
            "have none",
        ) from None
    columns = [list(c.rules) for c in layer._degree_columns]

    def outputs(x: Any) -> Any:
        # with its trace, the module takes the tensor path at any batch size (without it, one
        # row goes through a Python-number fast path, which a traced graph would freeze)
        y, trace = module(x, trace=True)
        if not columns:
            return y.to(torch.float32)
        firing = trace.firing.to(torch.float32)
        degrees = [firing[:, rules].amax(dim=1) for rules in columns]
        return torch.cat([y.to(torch.float32), torch.stack(degrees, dim=1)], dim=1)

    return module, outputs


def policy_graph(config: Any, agent: Any) -> Any:
    """An nn.Module: (obs[, features]) -> the deterministic fused action."""
    import torch
    from torch import nn

    layer = agent.layer
    if layer is None:
        raise FuzzcError(
            f"{config.out}: the run has no rules (DRL only): nothing fuzzy to export",
            hint="export-policy exports a hybrid run (fuzzc train --rules FILE)",
        )
    if layer.fusion == "selector":
        raise FuzzcError(
            f"{config.out}: selector fusion's action is a draw from a mixture, not one formula",
            hint="export a run with additive, multiplicative or mixture fusion",
        )
    rules, outputs = _smooth_outputs(layer)
    policy, algo = agent.policy, config.algo
    low, high = (None, None) if layer.discrete else (layer.low, layer.high)
    reads_features = agent.feature_names is not None

    class Deterministic(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.actor, self.layer, self.rules = policy.actor, layer, rules

        def forward(self, obs: torch.Tensor, features: torch.Tensor | None = None) -> torch.Tensor:
            x = layer.binding.gather(obs, features)
            advice = layer.advise(x, outputs=outputs(x), conditions=False)
            if algo == "sac":
                action = self.actor.deterministic(obs, features)
                zeros = action.new_zeros(action.shape[0])
                action = layer.fuse_sample(action, zeros, advice, self.actor.action_bias)[0]
            elif layer.discrete:
                return layer.fuse_logits(self.actor(obs, features), advice).logits.argmax(-1)
            else:
                action = layer.fused_mean(self.actor(obs, features), advice)[0]
            return torch.maximum(torch.minimum(action, high), low)

    graph = Deterministic().eval()
    graph.reads_features = reads_features  # type: ignore[attr-defined]
    return graph


def _samples(config: Any, agent: Any, rows: int, seed: int) -> tuple[Any, Any]:
    """Random observations in the observation space (infinite bounds cut to +-10) and features
    in the universes of the inputs that read them ([-1, 1] for the others)."""
    import gymnasium as gym
    import numpy as np
    import torch

    import fuzzc.agents.envs  # noqa: F401  (registers fuzzc/)

    env = gym.make(config.env_id, **dict(config.env_kwargs))
    space = env.observation_space
    env.close()
    rng = np.random.default_rng(seed)
    low = np.clip(np.nan_to_num(space.low, neginf=-10.0), -10.0, 10.0)
    high = np.clip(np.nan_to_num(space.high, posinf=10.0), -10.0, 10.0)
    obs = rng.uniform(low, high, size=(rows, *space.shape)).astype(np.float32)
    features = None
    if agent.feature_names is not None:
        universes = {v.feature: (v.minimum, v.maximum) for v in agent.system.inputs if v.feature}
        columns = [
            rng.uniform(*universes.get(name, (-1.0, 1.0)), size=rows)
            for name in agent.feature_names
        ]
        features = torch.from_numpy(np.stack(columns, axis=1).astype(np.float32))
    return torch.from_numpy(obs), features


def export_onnx(
    run: Path, batch: int = 1, rows: int = 256, seed: int = 0
) -> tuple[bytes, dict[str, Any]]:
    """The ONNX bytes of a run's deterministic fused policy, and what the check found.

    The batch size is fixed in the graph (`batch` rows per call): the compiler's smooth mode
    builds batch-sized constants and branches on the data (NaN inputs) in Python, which a
    traced graph keeps as they were at export. The check feeds `rows` random inputs (rounded
    up to a multiple of `batch`) through onnxruntime and torch.
    """
    import warnings

    import torch

    from fuzzc.agents.train import load_run

    # The run is checked first: a wrong path is the user's error whatever is installed.
    if not run.is_dir():
        raise FuzzcError(f"{run}: not a run directory")
    config, agent = load_run(run)
    try:
        import onnx
        import onnxruntime
    except ImportError:
        raise FuzzcError(
            "export-policy --to onnx needs the onnx and onnxruntime packages",
            hint="pip install 'fuzzc-toolkit[onnx]'",
        ) from None
    graph = policy_graph(config, agent)
    rows = -(-rows // batch) * batch
    obs, features = _samples(config, agent, rows, seed)
    inputs = (obs,) if features is None else (obs, features)
    names = ["obs"] if features is None else ["obs", "features"]
    buffer = io.BytesIO()
    _register_symbolics()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tracer's notes on the constants described above
        try:
            torch.onnx.export(
                graph,
                tuple(value[:batch] for value in inputs),
                buffer,
                input_names=names,
                output_names=["action"],
                opset_version=OPSET,
                dynamo=False,
            )
        except Exception as err:  # an operator torch.onnx cannot write
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise FuzzcError(
                f"{run}: torch.onnx cannot export this policy ({first[:200]})"
            ) from None
        expected = torch.cat(
            [graph(*(v[i : i + batch] for v in inputs)) for i in range(0, rows, batch)]
        )
        own = agent.learner.act(*inputs)
    data = buffer.getvalue()
    onnx.checker.check_model(onnx.load_from_string(data))
    session = onnxruntime.InferenceSession(data, providers=["CPUExecutionProvider"])
    # torch.onnx leaves out an input nothing reads (features the rules never bind)
    used = {i.name for i in session.get_inputs()}
    kept = [(n, v) for n, v in zip(names, inputs, strict=True) if n in used]
    names, inputs = [n for n, _ in kept], [v for _, v in kept]
    got = []
    for i in range(0, rows, batch):
        feed = {n: v[i : i + batch].numpy() for n, v in zip(names, inputs, strict=True)}
        got.append(torch.from_numpy(session.run(["action"], feed)[0]))
    got_t = torch.cat(got)
    if agent.layer.discrete:
        difference = float((got_t != expected).float().mean())
        own_difference = float((expected != own).float().mean())
    else:
        difference = float((got_t - expected).abs().max())
        low, high = agent.layer.low, agent.layer.high
        clipped = torch.maximum(torch.minimum(own, high), low)
        own_difference = float((expected - clipped).abs().max())
    if not difference <= TOLERANCE:
        raise FuzzcError(
            f"{run}: onnxruntime and torch disagree on the exported policy (by {difference:.3g})"
        )
    report = {
        "rows": rows,
        "batch": batch,
        "inputs": {name: list(value.shape[1:]) for name, value in zip(names, inputs, strict=True)},
        "discrete": agent.layer.discrete,
        "onnx_vs_torch": difference,
        "smooth_vs_run": own_difference,
        "mode": agent.layer.config.mode,
    }
    return data, report


def export_policy_command(
    run: Annotated[Path, typer.Argument(help="A training run directory (from `fuzzc train`).")],
    to: Annotated[str, typer.Option("--to", help="Format: onnx.", metavar="FORMAT")] = "onnx",
    output: Annotated[
        Path, typer.Option("--output", "-o", help="The file to write.", metavar="PATH")
    ] = Path("policy.onnx"),
    batch: Annotated[
        int, typer.Option("--batch", help="Rows per call, fixed in the graph.", min=1)
    ] = 1,
    rows: Annotated[
        int, typer.Option("--check-rows", help="Random inputs the check runs.", min=1)
    ] = 256,
    seed: Annotated[int, typer.Option("--seed", help="Seeds the check's random inputs.")] = 0,
    debug: Debug = False,
) -> None:
    """Export a trained run's deterministic fused policy (actor + rules in smooth mode) as ONNX.

    Inputs: `obs` (batch, *observation shape), and `features` (batch, features) where the
    run reads named features; output `action` (batch, action dims) for Box actions, clipped
    into the bounds, or (batch,) int64 indices for Discrete ones. The batch size is fixed
    (--batch, 1 by default). Checked against torch with onnxruntime on random inputs before
    the file is written.

    Example: fuzzc export-policy runs/pendulum --to onnx -o pendulum.onnx
    """
    with reporting(debug):
        if to not in FORMATS:
            raise FuzzcError(f"--to {to!r}: the formats are {', '.join(FORMATS)}")
        if output.is_dir():
            raise FuzzcError(
                f"-o {output}: is a directory", hint="give a file name, e.g. policy.onnx"
            )
        check_writable(output)
        data, report = export_onnx(run, batch, rows, seed)
        write_atomic(output, data)
        shapes = ", ".join(
            f"{k} ({', '.join(map(str, [batch, *v]))})" for k, v in report["inputs"].items()
        )
        if report["discrete"]:
            check = f"pick another action on {report['onnx_vs_torch']:.1%} of"
            own = f"another action on {report['smooth_vs_run']:.1%} of them"
        else:
            check = f"differ by at most {report['onnx_vs_torch']:.3g} on"
            own = f"at most {report['smooth_vs_run']:.3g} apart"
        console.print(
            f"wrote {output}: inputs {shapes} -> action; onnxruntime and torch {check} "
            f"{report['rows']} random inputs; with the rules in smooth mode against the run's "
            f"own ({report['mode']} mode) policy: {own}"
        )


def register(app: typer.Typer) -> None:
    """Add this group's commands to the app."""
    app.command("export-policy")(export_policy_command)

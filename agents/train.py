"""Training a hybrid agent into a run directory, evaluating it, and resuming it.

    summary = train(TrainConfig(env_id="fuzzc/DriftPendulum-v0", algo="ppo",
                                rules=Path("rules/pendulum.fz"), steps=20_000, out=Path("runs/p")))
    report = evaluate_run(Path("runs/p"), episodes=10)

Without `rules` it is the DRL-only baseline. A run directory holds:

    config.json     the settings, seed, command line and package versions (enough to rebuild it)
    rules.fz        the rule file as it was read (the run never depends on the original path)
    metrics.csv     one row per iteration: step, episodes, return, losses, lambda, interventions
    checkpoint.pt   networks, optimiser and random state (atomic; `resume=True` continues it)
    learned.fz      the rules with the learned parameters, written by the `fuzzc fit` exporter
    evaluation.json the final evaluation (the environment's metrics and the shield's share)
    verification.json with `verify`: each property the expert rules prove, rerun on the learned
                    ones; with verify="refuse" a learned file that loses one is written as
                    learned.unverified.fz instead of learned.fz, and train raises
    evaluations.csv with `eval_every`: deterministic evaluations at step 0 and every N steps
                    (a sample-efficiency curve; resumed runs keep the rows the checkpoint covers)

The fuzzy layer, when there are rules, is built as `fusion.FuzzyLayer` and trained through
`hybrid.FusedPolicy`; `critic_warmup` steps of rule-driven rollouts come first, in which only
the critic learns (a cold critic would otherwise undo the warm start in the first updates).
"""

from __future__ import annotations

import json
import math
import platform
import sys
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fuzzc import ir
from fuzzc.errors import FuzzcError
from fuzzc.files import write_atomic

ALGOS = ("ppo", "sac")
VERIFY_MODES = ("off", "refuse", "warn")
CONFIG_VERSION = 1


@dataclass(frozen=True)
class TrainConfig:
    """Everything `fuzzc train` takes; a run directory's config.json is this, as plain data."""

    env_id: str
    out: Path
    algo: str = "ppo"
    rules: Path | None = None
    role: str | None = None  # every block takes this role (advisory | gating | supervisory)
    fusion: str | None = None  # advisory fusion; None: what the file declares
    steps: int = 20_000
    seed: int = 0
    n_envs: int = 4
    shift: str = "none"
    learn_fuzzy: bool = True
    beta: float = 0.01
    eta: float = 0.001
    fuzzy_lr: float | None = None  # None: the learner's own rate
    weight: float = 1.0  # lambda
    weight_schedule: str = "fixed"
    weight_final: float = 0.0  # lambda at the end of a linear schedule
    critic_warmup: int = 0  # steps in which only the critic learns
    warm_start: bool = True
    init_from: Path | None = None
    intervention_penalty: float = 0.0
    checkpoint_every: int = 0  # steps; 0: only at the end
    eval_episodes: int = 10
    eval_every: int = 0  # steps between curve evaluations (evaluations.csv); 0: none
    verify: str = "off"  # off | refuse | warn: hold learned.fz to what the expert rules prove
    curve_episodes: int = 5  # episodes per curve point: few, so the curve stays cheap
    mode: str = "exact"  # how the rules are compiled
    threads: int = 1
    learner: Mapping[str, Any] = field(default_factory=dict)  # PPOConfig / SACConfig overrides
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)  # gymnasium.make keywords

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise FuzzcError(f"unknown --algo {self.algo!r}", hint="use ppo or sac")
        if self.steps < 1:
            raise FuzzcError("--steps must be at least 1")
        if self.n_envs < 1:
            raise FuzzcError("--n-envs must be at least 1")
        if self.role is not None and self.role not in ir.ROLES:
            raise FuzzcError(f"unknown --role {self.role!r}", hint=f"use {', '.join(ir.ROLES)}")
        if self.rules is None:
            for name in ("role", "fusion"):
                if getattr(self, name) is not None:
                    raise FuzzcError(f"--{name} needs --rules")
        if self.threads < 1:
            raise FuzzcError("--threads must be at least 1")
        if self.critic_warmup < 0 or self.critic_warmup >= self.steps:
            raise FuzzcError("--critic-warmup must lie between 0 and --steps")
        if self.verify not in VERIFY_MODES:
            raise FuzzcError(f"unknown verify mode {self.verify!r}", hint="off, refuse or warn")
        if self.verify != "off" and self.rules is None:
            raise FuzzcError("--verify needs --rules")
        if self.eval_every < 0:
            raise FuzzcError("--eval-every must be 0 (none) or a number of steps")
        if self.curve_episodes < 1:
            raise FuzzcError("--curve-episodes must be at least 1")

    def to_data(self) -> dict[str, Any]:
        data = asdict(self)
        for key in ("out", "rules", "init_from"):
            data[key] = None if data[key] is None else str(data[key])
        data["learner"] = dict(self.learner)
        data["env_kwargs"] = dict(self.env_kwargs)
        return data

    @classmethod
    def from_data(cls, data: Mapping[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        for key in ("out", "rules", "init_from"):
            if values.get(key) is not None:
                values[key] = Path(values[key])
        return cls(**values)


# ------------------------------------------------------------------------------ building


@dataclass
class Agent:
    """A learner with its (possibly fused) policy, ready to learn or to act."""

    learner: Any  # PPO or SAC
    policy: Any
    layer: Any | None  # fusion.FuzzyLayer, None for DRL-only
    system: ir.FuzzySystem | None
    feature_names: tuple[str, ...] | None


def with_role(system: ir.FuzzySystem, role: str | None) -> ir.FuzzySystem:
    if role is None:
        return system
    # A fusion belongs to the advisory role: a block made gating or supervisory drops it, or
    # the learned file would read `role gating additive`, which the checker refuses.
    blocks = tuple(
        replace(b, role=role, fusion=b.fusion if role == "advisory" else None)
        for b in system.rule_blocks
    )
    return replace(system, rule_blocks=blocks)


def _env_kwargs(config: TrainConfig, shift: str | None = None) -> dict[str, Any]:
    """gymnasium.make's keywords: the run's env_kwargs with the shift (config's or `shift`)."""
    from fuzzc.agents.envs.shifts import with_shift

    shift = config.shift if shift is None else shift
    if config.env_id.startswith("fuzzc/"):
        try:
            return with_shift(config.env_kwargs, shift)
        except ValueError as err:
            raise FuzzcError(f"--env-kwarg: {err}") from None
    if shift != "none":
        raise FuzzcError(f"--shift applies to the fuzzc/ environments, not to {config.env_id}")
    return dict(config.env_kwargs)


def _spaces(env_id: str, env_kwargs: Mapping[str, Any]) -> tuple[Any, Any]:
    import gymnasium as gym

    from fuzzc.agents.common import env_factory

    try:
        env = env_factory(env_id, env_kwargs)()
    except gym.error.Error as err:
        raise FuzzcError(f"--env {env_id}: {err}") from None
    except (TypeError, ValueError) as err:  # a keyword the environment does not take
        raise FuzzcError(f"--env-kwarg for {env_id}: {err}") from None
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def build_agent(config: TrainConfig, system: ir.FuzzySystem | None) -> Agent:
    """The learner for `config`, with `system` (the rules as the run reads them) fused in."""
    from fuzzc.agents.fusion import FusionConfig, FuzzyLayer
    from fuzzc.agents.hybrid import FusedPolicy
    from fuzzc.agents.networks import (
        CategoricalPolicy,
        GaussianPolicy,
        SquashedGaussianPolicy,
        make_encoder,
    )
    from fuzzc.agents.ppo import PPO, PPOConfig
    from fuzzc.agents.sac import SAC, SACConfig

    env_kwargs = _env_kwargs(config)
    obs_space, action_space = _spaces(config.env_id, env_kwargs)
    layer = None
    feature_names = None
    sac = config.algo == "sac"
    if sac and (hasattr(action_space, "n") or len(getattr(action_space, "shape", ())) != 1):
        raise FuzzcError(f"--algo sac needs continuous actions; {config.env_id} has {action_space}")
    if sac and config.critic_warmup:
        raise FuzzcError(
            "--critic-warmup is PPO's", hint="SAC's critic learns from the first transitions on"
        )
    settings = {
        "total_steps": config.steps,
        "n_envs": config.n_envs,
        "seed": config.seed,
        "num_threads": config.threads,
        **dict(config.learner),
    }
    try:
        learner_config: Any = SACConfig(**settings) if sac else PPOConfig(**settings)
    except (TypeError, ValueError) as err:
        raise FuzzcError(f"learner settings: {err}") from None
    policy = None
    if system is not None:
        fusion = FusionConfig(
            fusion=config.fusion,
            weight=config.weight,
            weight_schedule=config.weight_schedule,
            weight_final=config.weight_final,
            mode=config.mode,
        )
        torch.manual_seed(config.seed)
        layer = FuzzyLayer.build(
            with_role(system, config.role), config.env_id, action_space, fusion, obs_space
        )
        if not config.warm_start:
            perturb(layer, config.seed)
        hidden, activation = learner_config.hidden, learner_config.activation
        if sac:
            encoder = make_encoder(obs_space, hidden, activation, orthogonal=False)
            actor: Any = SquashedGaussianPolicy(
                encoder, action_space.low, action_space.high, learner_config.log_std_bounds
            )
        elif layer.discrete:
            actor = CategoricalPolicy(make_encoder(obs_space, hidden, activation), action_space.n)
        else:
            actor = GaussianPolicy(
                make_encoder(obs_space, hidden, activation),
                int(np.prod(action_space.shape)),
                learner_config.log_std_init,
            )
        policy = FusedPolicy(
            actor,
            layer,
            fuzzy_lr=config.fuzzy_lr,
            beta=config.beta,
            eta=config.eta,
            learn_fuzzy=config.learn_fuzzy,
            intervention_penalty=config.intervention_penalty,
            residual=config.warm_start,
        )
        feature_names = layer.binding.features or None
    learner = (SAC if sac else PPO)(
        config.env_id,
        learner_config,
        policy=policy,
        feature_names=feature_names,
        env_kwargs=env_kwargs,
    )
    return Agent(learner, learner.policy, layer, system, feature_names)


def perturb(layer: Any, seed: int, scale: float = 1.0) -> None:
    """--no-warm-start: psi from perturbed, uninformative sets (noise on what learns)."""
    learnable = [p for p in layer.module.parameters() if p.requires_grad]
    if not learnable:
        raise FuzzcError(
            "--no-warm-start perturbs what the rules mark `learn`, and nothing is marked",
            hint="add `learn` to the system line (or to the sets that should learn)",
        )
    generator = torch.Generator().manual_seed(seed + 7919)
    with torch.no_grad():
        for parameter in learnable:
            parameter.add_(scale * torch.randn(parameter.shape, generator=generator))


# ------------------------------------------------------------------------------- training


@dataclass
class TrainSummary:
    out: Path
    steps: int
    episodes: int
    evaluation: dict[str, Any]
    learned: Path | None
    broken: list[str] = field(default_factory=list)  # guarantees learning lost (verify="warn")


Progress = Callable[[dict[str, Any]], None]


def versions() -> dict[str, str]:
    import gymnasium

    import fuzzc

    return {
        "fuzzc": fuzzc.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def _read_rules(config: TrainConfig, resume: bool) -> tuple[ir.FuzzySystem | None, str]:
    from fuzzc.language.source import load_system, read_source

    if config.rules is None:
        return None, ""
    path = config.out / "rules.fz" if resume else config.rules
    return load_system(path), read_source(path)


RUN_FILES = (
    "config.json",
    "rules.fz",
    "metrics.csv",
    "checkpoint.pt",
    "learned.fz",
    "evaluation.json",
    "evaluations.csv",
    "verification.json",
    "learned.unverified.fz",
)

# Curve points and final evaluations run on episode seeds offset from the training seeds, so no
# evaluation episode is one the agent trained on.
EVAL_SEED_OFFSET = 10_000


def prepare_run_dir(config: TrainConfig, resume: bool, force: bool = False) -> None:
    """Refuse to overwrite another run (unless `force`: then its files, and only those, go);
    check the directory can be written before any work."""
    out = config.out
    if out.exists() and not out.is_dir():
        raise FuzzcError(f"--out {out}: exists and is not a directory")
    existing = out / "config.json"
    if resume:
        if not existing.exists():
            raise FuzzcError(f"--out {out}: no run to resume (no config.json)")
        if not (out / "checkpoint.pt").exists():
            raise FuzzcError(
                f"--out {out}: the run has no checkpoint yet",
                hint="start it again without --resume",
            )
        return
    if existing.exists() and not force:
        raise FuzzcError(
            f"--out {out}: already holds a run",
            hint="continue it with --resume, replace it with --force, or choose another --out",
        )
    from fuzzc.files import check_writable

    check_writable(out / "config.json")  # the nearest existing folder is tried for real


def create_run_dir(config: TrainConfig, force: bool) -> None:
    """Make the run directory (after every check has passed), emptied of an old run's files."""
    out = config.out
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".fuzzc-write-test"
        probe.write_bytes(b"")
        probe.unlink()
        if force:
            for name in RUN_FILES:
                (out / name).unlink(missing_ok=True)
    except OSError as err:
        raise FuzzcError(f"--out {out}: cannot write there ({err.strerror})") from None


def train(
    config: TrainConfig,
    resume: bool = False,
    progress: Progress | None = None,
    argv: list[str] | None = None,
    force: bool = False,
) -> TrainSummary:
    """Train (or, with `resume`, continue) the run `config.out`; see the module docstring."""
    from fuzzc.agents.common import MetricsLog

    out = config.out
    if resume and force:
        raise FuzzcError("--resume continues a run and --force replaces it: choose one")
    prepare_run_dir(config, resume, force)
    if resume:
        config = load_config(out)
    system, source = _read_rules(config, resume)
    agent = build_agent(config, system)  # bindings and settings fail here, before any file
    if not resume:
        create_run_dir(config, force)
    learner, policy = agent.learner, agent.policy
    checkpoint = out / "checkpoint.pt"
    if resume:
        try:
            learner.load(checkpoint)
        except ValueError as err:  # a checkpoint of another learner or configuration
            raise FuzzcError(str(err)) from None
    else:
        if config.init_from is not None:
            _init_from(agent, config.init_from)
        record = {
            "version": CONFIG_VERSION,
            "config": config.to_data(),
            "argv": list(argv if argv is not None else sys.argv),
            "versions": versions(),
            "features": list(agent.feature_names or ()),
        }
        write_atomic(out / "config.json", json.dumps(record, indent=2) + "\n")
        if system is not None:
            write_atomic(out / "rules.fz", source)
    log = MetricsLog(out / "metrics.csv", resume_step=learner.step if resume else None)
    if not resume and (out / "metrics.csv").exists():
        (out / "metrics.csv").unlink()
    hybrid = agent.layer is not None
    warming = hybrid and config.critic_warmup > 0

    def sync(step: int) -> None:
        if not hybrid:
            return
        agent.layer.set_progress(step / config.steps)
        policy.warmup(step < config.critic_warmup if warming else False)

    sync(learner.step)
    curve = Curve(agent, config, resume_step=learner.step if resume else None)
    curve.due(learner.step)

    def on_iteration(metrics: dict[str, Any]) -> None:
        row = dict(metrics)
        if hybrid:
            row["lambda"] = float(agent.layer.weight().detach())
            row["intervention_share"] = policy.intervention_share()
            policy.tally.reset()
        log.append(row)
        sync(int(metrics["step"]))
        curve.due(int(metrics["step"]))
        if progress is not None:
            progress(row)

    learner.learn(
        callback=on_iteration,
        checkpoint=checkpoint,
        checkpoint_every=config.checkpoint_every,
    )
    curve.due(learner.step, final=True)
    curve.close()
    log.close()
    learned_path = None
    broken: list[str] = []
    evaluation = evaluate_agent(agent, config, config.eval_episodes, config.seed + EVAL_SEED_OFFSET)
    write_atomic(out / "evaluation.json", json.dumps(evaluation, indent=2) + "\n")
    learner.close()
    if hybrid:
        text = learned_text(agent, source)
        if config.verify != "off":
            broken = verify_learned(agent, config)
        if broken and config.verify == "refuse":
            # The work is kept (checkpoint, evaluation, the rules themselves), just not as the
            # run's learned rules: a person decides what to do with them.
            (out / "learned.fz").unlink(missing_ok=True)
            write_atomic(out / "learned.unverified.fz", text)
            raise FuzzcError(
                f"learning broke {len(broken)} guarantee(s) the expert rules prove: "
                + "; ".join(broken),
                hint=f"the learned rules are in {out / 'learned.unverified.fz'}, not learned.fz "
                "(--verify-warn writes them anyway); details in verification.json",
            )
        learned_path = out / "learned.fz"
        write_atomic(learned_path, text)
        (out / "learned.unverified.fz").unlink(missing_ok=True)
    return TrainSummary(out, learner.step, learner.tracker.total, evaluation, learned_path, broken)


def verify_learned(agent: Agent, config: TrainConfig) -> list[str]:
    """Rerun every property the expert rules prove on the learned ones (verification.json);
    the names of those no longer proved."""
    from fuzzc.agents.controller import output_bounds
    from fuzzc.agents.fusion import learned_system
    from fuzzc.analysis.verify import kept_guarantees

    assert agent.system is not None and agent.layer is not None
    obs_space, space = _spaces(config.env_id, _env_kwargs(config))
    bounds, discrete = output_bounds(agent.system, config.env_id, obs_space, space)
    results = kept_guarantees(
        agent.system, learned_system(agent.layer), action_bounds=bounds, discrete=discrete
    )
    report = {"guarantees": [g.to_data() for g in results]}
    write_atomic(config.out / "verification.json", json.dumps(report, indent=2) + "\n")
    return [f"{g.name} ({g.learned.verdict})" for g in results if not g.kept]


class Curve:
    """evaluations.csv: deterministic evaluations at step 0, every `eval_every` steps, and at
    the end (a sample-efficiency curve), on the held-out seeds of the final evaluation.

    The learners report after whole iterations, so a point lands on the first report at or past
    each multiple of `eval_every`, recorded with the step it actually ran at. A resumed run keeps
    the rows up to its checkpoint's step (the killed part's rows go, as in metrics.csv), so no
    step appears twice.
    """

    def __init__(self, agent: Agent, config: TrainConfig, resume_step: int | None) -> None:
        from fuzzc.agents.common import MetricsLog

        self.agent, self.config = agent, config
        self.every = config.eval_every
        self.last: int | None = None
        path = config.out / "evaluations.csv"
        if resume_step is None:
            path.unlink(missing_ok=True)
        if not self.every:
            return
        self.log = MetricsLog(path, resume_step=resume_step)
        self.last = int(float(self.log.rows[-1]["step"])) if self.log.rows else None

    def due(self, step: int, final: bool = False) -> None:
        if not self.every or step == self.last:
            return
        early = self.last is not None and step < (self.last // self.every + 1) * self.every
        if early and not final:
            return
        self.evaluate(step)

    def evaluate(self, step: int) -> None:
        agent, config = self.agent, self.config
        seed = config.seed + EVAL_SEED_OFFSET
        result = evaluate_agent(agent, config, config.curve_episodes, seed)
        if agent.layer is not None:
            agent.policy.tally.reset()  # the training counters start clean at every report
        row: dict[str, Any] = {"step": step}
        for name, summary in result["metrics"].items():
            row[name] = "" if summary["mean"] is None else summary["mean"]
        row["intervention_share"] = result["intervention_share"]
        row["fuzzy_contribution"] = result["fuzzy_contribution"]
        row["fuzzy_large_share"] = result["fuzzy_large_share"]
        self.log.append(row)
        self.last = step

    def close(self) -> None:
        if self.every:
            self.log.close()


def learned_text(agent: Agent, source: str) -> str:
    from fuzzc.agents.fusion import learned_system
    from fuzzc.learning.export import export_text

    assert agent.layer is not None and agent.system is not None
    if not agent.policy.learn_fuzzy:  # nothing moved: the file exactly as read
        return source
    return export_text(agent.system, learned_system(agent.layer), source=source).text


def _init_from(agent: Agent, run: Path) -> None:
    """Start from an earlier run's networks and rules (pre-train, then fine-tune)."""
    from fuzzc.agents.common import load_checkpoint

    path = run / "checkpoint.pt"
    if not path.exists():
        raise FuzzcError(f"--init-from {run}: no checkpoint.pt there")
    state = load_checkpoint(path)
    try:
        agent.learner.policy.load_state_dict(state["policy"])
        agent.learner.critic.load_state_dict(state["critic"])
    except (KeyError, RuntimeError) as err:
        first = str(err).splitlines()[0]
        raise FuzzcError(f"--init-from {run}: its networks do not fit this run ({first})") from None


# ----------------------------------------------------------------------------- evaluation


def evaluate_agent(
    agent: Agent,
    config: TrainConfig,
    episodes: int,
    seed: int,
    shift: str | None = None,
) -> dict[str, Any]:
    """Deterministic episodes (seed, seed+1, ...) side by side; the environment's metrics.

    Actions go through the shield exactly as in training, so the share of steps on which the
    supervisory or safety layer changed the action is the executed policy's.
    """
    import gymnasium as gym

    from fuzzc.agents.common import action_bounds, env_factory
    from fuzzc.agents.envs.features import feature_matrix

    if episodes < 1:
        raise FuzzcError("--episodes must be at least 1")
    kwargs = _env_kwargs(config, shift)
    factory = env_factory(config.env_id, kwargs)
    envs = [factory() for _ in range(episodes)]
    space = envs[0].action_space
    bounds = action_bounds(space) if isinstance(space, gym.spaces.Box) else None
    policy = agent.policy
    names = agent.feature_names
    obs, infos = zip(*(env.reset(seed=seed + i) for i, env in enumerate(envs)), strict=True)
    obs, infos = list(obs), list(infos)
    returns = [0.0] * episodes
    metrics: list[dict[str, float]] = [{} for _ in envs]
    running = list(range(episodes))
    fused = agent.layer is not None
    large = [0, 0]  # decisions with a large fuzzy contribution, decisions measured
    if fused:
        policy.tally.reset()
        _count_large_contributions(policy, bounds, large)
    try:
        with torch.inference_mode():
            while running:
                x = torch.as_tensor(np.stack([obs[i] for i in running]))
                x = x.float() if x.dtype == torch.float64 else x
                features = None
                if names:
                    rows = [feature_matrix(infos[i]["features"], names) for i in running]
                    features = torch.from_numpy(np.concatenate(rows))
                action = agent.learner.act(x, features)
                if hasattr(policy, "execute") and agent.layer is not None:
                    action, _ = policy.execute(action, x, features)
                if bounds is not None:
                    action = torch.clamp(action, bounds[0], bounds[1])
                still = []
                for row, i in enumerate(running):
                    a = action[row].numpy() if bounds is not None else int(action[row])
                    obs[i], reward, terminated, truncated, infos[i] = envs[i].step(a)
                    returns[i] += float(reward)
                    if terminated or truncated:
                        found = infos[i].get("metrics", {})
                        metrics[i] = {k: float(v) for k, v in found.items()}
                        metrics[i].setdefault("return", returns[i])
                    else:
                        still.append(i)
                running = still
    finally:
        if fused:
            del policy._measure  # back to the class's own
        for env in envs:
            env.close()
    return {
        "env_id": config.env_id,
        "episodes": episodes,
        "seed": seed,
        "shift": config.shift if shift is None else shift,
        "metrics": summarise_metrics(metrics),
        "intervention_share": policy.intervention_share() if fused else 0.0,
        "interventions": dict(policy.tally.interventions) if fused else {},
        "fuzzy_contribution": policy.contribution_size() if fused else 0.0,
        "fuzzy_large_share": large[0] / large[1] if large[1] else 0.0,
    }


# A decision's fuzzy contribution counts as large (large enough to explain it) where the fused
# action moves at least this share of an action dimension's half-range from the actor's own.
LARGE_CONTRIBUTION = 0.1


def _count_large_contributions(policy: Any, bounds: Any, large: list[int]) -> None:
    """Wrap the fused policy's own measurement of |fused - proposal| on this instance, so the
    evaluation also counts, per decision, whether the contribution is large (the policy keeps
    only the sum)."""
    measure = policy._measure
    if bounds is not None:
        threshold = LARGE_CONTRIBUTION * (bounds[1] - bounds[0]).float() / 2
    else:
        threshold = torch.tensor(0.5)  # Discrete: 1 where the rules changed the argmax

    def counting(change: torch.Tensor) -> None:
        measure(change)
        rows = (change >= threshold.to(change.dtype)).reshape(change.shape[0], -1).any(dim=-1)
        large[0] += int(rows.sum())
        large[1] += int(rows.numel())

    policy._measure = counting


def summarise_metrics(episodes: list[dict[str, float]]) -> dict[str, dict[str, float | int | None]]:
    names: dict[str, None] = {}
    for e in episodes:
        names.update(dict.fromkeys(e))
    summary = {}
    for name in names:
        values = [e[name] for e in episodes if name in e and not math.isnan(e[name])]
        mean = float(np.mean(values)) if values else None
        std = float(np.std(values)) if values else None
        summary[name] = {"mean": mean, "std": std, "episodes": len(values)}
    return summary


def load_config(out: Path) -> TrainConfig:
    """The settings a run directory was trained with (its config.json)."""
    path = out / "config.json"
    if not path.exists():
        raise FuzzcError(f"{out}: not a run directory (no config.json)")
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
        return replace(TrainConfig.from_data(stored["config"]), out=out)
    except (ValueError, KeyError, TypeError, FuzzcError) as err:
        message = err.message if isinstance(err, FuzzcError) else str(err)
        raise FuzzcError(f"{path}: not a fuzzc run configuration ({message})") from None


def load_run(out: Path) -> tuple[TrainConfig, Agent]:
    """A run directory's agent with its final networks (for `fuzzc evaluate` and explain)."""
    from fuzzc.agents.common import load_checkpoint

    config = load_config(out)
    system = None
    if config.rules is not None:
        from fuzzc.language.source import load_system

        system = load_system(out / "rules.fz")
    agent = build_agent(config, system)
    checkpoint = out / "checkpoint.pt"
    if not checkpoint.exists():
        raise FuzzcError(f"{out}: the run has no checkpoint.pt yet")
    state = load_checkpoint(checkpoint)
    agent.learner.policy.load_state_dict(state["policy"])
    agent.learner.critic.load_state_dict(state["critic"])
    return config, agent

"""Why a trained hybrid acted: one decision of a run, and the global view over many episodes.

    config, agent = load_run(out)
    for step in rollout(agent, config, episodes=5, seed=config.seed + 10_000):
        step.decision      # AgentDecision: actor, fuzzy contribution, fused, gate, overrides, clips

A rollout is the run's evaluation (`train.evaluate_agent`) replayed one environment at a time:
episode i resets with `seed + i` and the policy acts deterministically, so `--episode N --step T`
finds the same state on every call, with nothing to store beside the run.

Each decision is read in the order the agent acts (docs/agents.md): the actor's proposal, the
advisory outputs and the fused action (the fuzzy contribution is fused minus proposal: for a
Discrete action, the change of the chosen index), the gate or the selector's probability, the
supervisory override and every safety clip with its size (the shield's record), and the rules
that fired with their learned text (`fuzzc.analysis.explain`).

The global view (`Usage`) counts, per rule, the steps it fired on and how far it moved the action:
each step's change is shared among the rules that concluded on that action, by their share of
the output's activation (advisory and gating rules share fused minus proposal, supervisory rules
the override).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from fuzzc.analysis.explain import Decision, Usage, explain_rows
from fuzzc.errors import FuzzcError


@dataclass(frozen=True)
class ActionPart:
    """One action dimension of a decision, stage by stage."""

    action: int
    output: str | None  # the output that drives it
    proposal: float  # the actor's own (Discrete: its argmax index)
    advisory: float | None  # the rules' advisory value F
    fused: float  # after advisory fusion and gating (what the policy's mode is)
    gate: float | None
    safe: float | None
    overridden: bool
    supervisory: float | None
    executed: float

    @property
    def contribution(self) -> float:
        return self.fused - self.proposal


@dataclass(frozen=True)
class AgentDecision:
    episode: int | None
    step: int | None
    features: dict[str, float]
    fusion: str
    weight: float  # lambda
    alpha: float | None  # mixture gate (the actor's share), or the selector's P(actor)
    actions: tuple[ActionPart, ...]
    interventions: tuple[dict[str, Any], ...]  # the shield's record: by, action, change
    rules: Decision  # the rules' side; output columns name `output@role`

    def to_data(self) -> dict[str, Any]:
        return {
            "episode": self.episode,
            "step": self.step,
            "features": self.features,
            "fusion": self.fusion,
            "lambda": self.weight,
            "alpha": self.alpha,
            "actions": [
                {
                    "action": a.action,
                    "output": a.output,
                    "actor": a.proposal,
                    "fuzzy_advisory": a.advisory,
                    "fused": a.fused,
                    "fuzzy_contribution": a.contribution,
                    "gate": a.gate,
                    "safe_action": a.safe,
                    "supervisory_override": a.overridden,
                    "supervisory_action": a.supervisory,
                    "executed": a.executed,
                }
                for a in self.actions
            ],
            "interventions": [
                {k: v for k, v in record.items() if k != "row"} for record in self.interventions
            ],
            "rules": self.rules.to_data(),
        }


@dataclass
class Step:
    episode: int
    step: int
    obs: np.ndarray
    features: np.ndarray | None
    decision: AgentDecision
    frame: np.ndarray | None = None


def learned_rules(agent: Any) -> Any:
    from fuzzc.agents.fusion import learned_system

    return learned_system(agent.layer)


def _hybrid(agent: Any) -> None:
    if agent.layer is None:
        raise FuzzcError(
            "this run has no rules (a DRL-only baseline): there is nothing fuzzy to explain",
            hint="train with --rules to explain a hybrid",
        )


def decide(
    agent: Any,
    algo: str,
    obs: torch.Tensor,
    features: torch.Tensor | None,
    rules: Any = None,
    *,
    episode: int | None = None,
    step: int | None = None,
) -> tuple[AgentDecision, torch.Tensor]:
    """One state (a batch of one) explained, and the executed action (as the shield gives it)."""
    _hybrid(agent)
    layer, policy = agent.layer, agent.policy
    rules = rules if rules is not None else learned_rules(agent)
    with torch.no_grad():
        phi = layer.binding.gather(obs, features)
        advice = layer.advise(phi)
        if algo == "sac":
            proposal = policy.actor.deterministic(obs, features)
            fused = policy.deterministic(obs, features)
        elif layer.discrete:
            proposal = policy.actor(obs, features).argmax(dim=-1, keepdim=True).float()
            fused = layer.deterministic(policy.distribution(obs, features))
        else:
            proposal = policy.actor(obs, features)
            fused = layer.deterministic(policy.distribution(obs, features))
        fused = fused.reshape(1, -1).float()
        shield = layer.shield(fused, advice)
        rule_side = explain_rows(rules, layer.module, phi)[0]
    driver: dict[int, str] = {}
    for c in layer.columns:  # advisory first (ROLE_ORDER): the output the action is named by
        driver.setdefault(c.action, c.output)
    gated = {c.action for c in layer.columns if c.role == "gating"}
    supervised = {c.action for c in layer.columns if c.role == "supervisory"}
    parts = []
    for a in range(layer.action_dim):
        advised = bool(advice.advised[0, a])
        parts.append(
            ActionPart(
                a,
                driver.get(a),
                float(proposal[0, a]),
                float(advice.advisory[0, a]) if advised else None,
                float(fused[0, a]),
                float(advice.gate[0, a]) if a in gated else None,
                float(advice.safe[0, a]) if a in gated else None,
                bool(shield.overridden[0, a]),
                float(advice.supervisory[0, a]) if a in supervised else None,
                float(shield.executed[0, a]),
            )
        )
    alpha = None if advice.alpha is None else float(advice.alpha.reshape(-1)[0])
    names = [v.name for v in rules.inputs]
    decision = AgentDecision(
        episode,
        step,
        {n: float(phi[0, k]) for k, n in enumerate(names)},
        layer.fusion,
        float(layer.weight().detach()),
        alpha,
        tuple(parts),
        tuple(shield.interventions),
        rule_side,
    )
    return decision, shield.executed


def rollout(
    agent: Any,
    config: Any,
    episodes: int,
    seed: int,
    *,
    max_steps: int | None = None,
    frames: bool = False,
    first: int = 0,
) -> Iterator[Step]:
    """The run's deterministic evaluation episodes `first`, `first + 1`, ... (episode i resets
    with `seed + i`), one decision at a time."""
    from fuzzc.agents.common import env_factory
    from fuzzc.agents.envs.features import feature_matrix
    from fuzzc.agents.train import _env_kwargs

    _hybrid(agent)
    if episodes < 1:
        raise FuzzcError("--episodes must be at least 1")
    layer = agent.layer
    rules = learned_rules(agent)
    kwargs = _env_kwargs(config)
    if frames:
        kwargs["render_mode"] = "rgb_array"
    names = agent.feature_names
    for episode in range(first, first + episodes):
        env = env_factory(config.env_id, kwargs)()
        try:
            obs, info = env.reset(seed=seed + episode)
            t = 0
            while max_steps is None or t < max_steps:
                x = torch.as_tensor(np.asarray(obs)).unsqueeze(0)
                x = x.float() if x.dtype == torch.float64 else x
                f = None
                if names:
                    f = torch.from_numpy(feature_matrix(info["features"], names))
                decision, executed = decide(
                    agent, config.algo, x, f, rules, episode=episode, step=t
                )
                frame = env.render() if frames else None
                yield Step(
                    episode, t, x[0].numpy(), None if f is None else f[0].numpy(), decision, frame
                )
                action = layer.to_env(executed)[0]
                obs, _, terminated, truncated, info = env.step(action)
                t += 1
                if terminated or truncated:
                    break
        finally:
            env.close()


def find_step(agent: Any, config: Any, episode: int, step: int, seed: int) -> Step:
    """Step `step` of evaluation episode `episode` (both from 0)."""
    if episode < 0 or step < 0:
        raise FuzzcError("--episode and --step count from 0")
    walked = deque(rollout(agent, config, 1, seed, max_steps=step + 1, first=episode), maxlen=1)
    last = walked[0] if walked else None
    if last is None or last.step != step:
        length = 0 if last is None else last.step + 1
        raise FuzzcError(
            f"--step {step}: episode {episode} (seed {seed + episode}) ended after {length} steps",
            hint=f"choose a step below {length}",
        )
    return last


def decision_at(agent: Any, config: Any, values: Mapping[str, float]) -> AgentDecision:
    """A decision for a state given by hand: observation elements `obs[i]` and named features."""
    import gymnasium as gym

    from fuzzc.agents.train import _spaces

    space, _ = _spaces(config.env_id, {})
    size = int(np.prod(space.shape)) if isinstance(space, gym.spaces.Box) else 0
    if not size:
        raise FuzzcError(f"--obs: {config.env_id}'s observations are not a flat array")
    wanted = [f"obs[{i}]" for i in range(size)] + list(agent.feature_names or ())
    unknown = [k for k in values if k not in wanted]
    if unknown:
        raise FuzzcError(
            f"--obs {unknown[0]}: not an observation element or feature of this run",
            hint=f"give {', '.join(wanted)}",
        )
    missing = [k for k in wanted if k not in values]
    if missing:
        raise FuzzcError(f"--obs: missing a value for {', '.join(missing)}")
    obs = torch.tensor([[values[f"obs[{i}]"] for i in range(size)]], dtype=torch.float32)
    obs = obs.reshape(1, *space.shape)
    features = None
    if agent.feature_names:
        features = torch.tensor([[values[n] for n in agent.feature_names]], dtype=torch.float32)
    return decide(agent, config.algo, obs, features)[0]


@dataclass
class GlobalView:
    """Rule usage and shield interventions over evaluation episodes."""

    episodes: int
    seed: int
    steps: int
    usage: Usage
    interventions: dict[str, dict[str, float]] = field(default_factory=dict)
    contribution: float = 0.0  # mean |fused - proposal| per action dimension

    def to_data(self) -> dict[str, Any]:
        return {
            "episodes": self.episodes,
            "seed": self.seed,
            "steps": self.steps,
            "mean_fuzzy_contribution": self.contribution,
            "rules": self.usage.rows(),
            "never_fired": self.usage.never_fired,
            "interventions": self.interventions,
        }


def global_view(
    agent: Any, config: Any, episodes: int, seed: int, max_steps: int | None = None
) -> GlobalView:
    from fuzzc.compiler.inference import rule_labels

    _hybrid(agent)
    layer = agent.layer
    rules = learned_rules(agent)
    usage = Usage.of(rules, rule_labels(rules))
    counts: dict[str, dict[str, float]] = {}
    steps = 0
    moved = 0.0
    column_of = {c.column: c for c in layer.columns}
    names = list(layer.module.output_names)
    for found in rollout(agent, config, episodes, seed, max_steps=max_steps):
        d = found.decision
        steps += 1
        by_action = {a.action: a for a in d.actions}
        override = {
            r["action"]: r["change"] for r in d.interventions if r["by"].startswith("supervisory")
        }
        changes: dict[str, float] = {}
        for k, name in enumerate(names):
            c = column_of.get(k)
            if c is None or c.action not in by_action:
                continue
            part = by_action[c.action]
            if c.role == "supervisory":
                changes[name] = override.get(c.action, 0.0)
            else:
                changes[name] = part.contribution
        usage.add(d.rules, changes)
        moved += sum(abs(a.contribution) for a in d.actions) / max(len(d.actions), 1)
        for record in d.interventions:
            entry = counts.setdefault(
                record["by"], {"count": 0, "mean_change": 0.0, "max_change": 0.0}
            )
            size = abs(float(record["change"]))
            entry["count"] += 1
            entry["mean_change"] += size
            entry["max_change"] = max(entry["max_change"], size)
    for entry in counts.values():
        entry["mean_change"] /= entry["count"]
    return GlobalView(episodes, seed, steps, usage, counts, moved / steps if steps else 0.0)


# ------------------------------------------------------------------------------ the report


def decision_blocks(decision: AgentDecision, rules: Any) -> list[Any]:
    """The HTML report's blocks for one decision: the action stage by stage, then the rules."""
    from fuzzc.analysis.report import Heading, Image, Table, decision_tables, membership_png

    where = (
        "" if decision.episode is None else f" (episode {decision.episode}, step {decision.step})"
    )
    blocks: list[Any] = [
        Heading(f"decision{where}"),
        Table(
            f"the action, stage by stage (fusion {decision.fusion}, lambda {decision.weight:.4g})",
            (
                "action",
                "actor",
                "fuzzy F",
                "fused",
                "fuzzy contribution",
                "gate",
                "override",
                "executed",
            ),
            tuple(
                (
                    a.action,
                    a.proposal,
                    "" if a.advisory is None else a.advisory,
                    a.fused,
                    a.contribution,
                    "" if a.gate is None else a.gate,
                    "" if not a.overridden else a.supervisory,
                    a.executed,
                )
                for a in decision.actions
            ),
        ),
        Table(
            "interventions (supervisory override, safety clip)",
            ("by", "action", "change"),
            tuple((r["by"], r["action"], float(r["change"])) for r in decision.interventions),
        ),
        *decision_tables(decision.rules),
        Image(
            "membership functions (learned), dashed at this state",
            membership_png(rules, decision.features),
        ),
    ]
    return blocks


def global_blocks(view: GlobalView, rules: Any) -> list[Any]:
    from fuzzc.analysis.report import Heading, Image, Table, membership_png

    rows = view.usage.rows()
    return [
        Heading(f"global view: {view.episodes} episodes, {view.steps} steps (seed {view.seed})"),
        Table(
            "rule usage (moved: mean share of the action change per step)",
            ("rule", "role", "line", "fired", "fired share", "mean strength", "moved", "text"),
            tuple(
                (
                    r["rule"],
                    r["role"],
                    r["line"],
                    r["fired"],
                    r["fired_share"],
                    r["mean_strength"],
                    r["moved"],
                    r["text"],
                )
                for r in rows
            ),
        ),
        Table(
            "rules that never fired (candidates to delete)",
            ("rule",),
            tuple((label,) for label in view.usage.never_fired),
        ),
        Table(
            "safety interventions",
            ("by", "count", "mean |change|", "max |change|"),
            tuple(
                (by, int(e["count"]), e["mean_change"], e["max_change"])
                for by, e in view.interventions.items()
            ),
        ),
        Image("membership functions (learned)", membership_png(rules)),
    ]


# ------------------------------------------------------------------------------ recording


def annotate(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """The frame with `lines` written in its top-left corner, on a light band for contrast."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(np.ascontiguousarray(frame[..., :3]).astype(np.uint8))
    draw = ImageDraw.Draw(image)
    height = 12 * len(lines) + 6
    draw.rectangle((0, 0, image.width, height), fill=(255, 255, 255))
    for k, line in enumerate(lines):
        draw.text((4, 3 + 12 * k), line, fill=(0, 0, 0))
    return np.asarray(image)


def caption(step: Step, top: int = 2) -> list[str]:
    """What a frame says: where it is, the action, and the rules firing most at that step."""
    d = step.decision
    actions = ", ".join(f"{a.output or a.action}={a.executed:.3g}" for a in d.actions)
    lines = [f"episode {step.episode} step {step.step}: {actions}"]
    for r in d.rules.fired[:top]:
        lines.append(f"{r.strength:.2f} {r.text}"[:100])
    for record in d.interventions:
        lines.append(f"{record['by']}: {float(record['change']):+.3g}"[:100])
    return lines


def record_frames(
    agent: Any,
    config: Any,
    episodes: int,
    seed: int,
    *,
    max_steps: int | None = None,
    every: int = 1,
    top: int = 2,
) -> list[np.ndarray]:
    """Frames of the evaluation episodes (`rgb_array`), each captioned with its top rules."""
    if every < 1:
        raise FuzzcError("--every must be at least 1")
    frames = []
    for step in rollout(agent, config, episodes, seed, max_steps=max_steps, frames=True):
        if step.step % every:
            continue
        if step.frame is None:
            raise FuzzcError(f"{config.env_id} draws no rgb_array frames")
        frames.append(annotate(step.frame, caption(step, top)))
    return frames


def encode(frames: list[np.ndarray], suffix: str, fps: int) -> bytes:
    """GIF (Pillow) or MP4 (imageio's ffmpeg plugin, where it is installed) bytes."""
    import io

    if not frames:
        raise FuzzcError("no frames to write")
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        buffer = io.BytesIO()
        images[0].save(
            buffer,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=max(int(1000 / fps), 20),
            loop=0,
        )
        return buffer.getvalue()
    if suffix == ".mp4":
        try:
            import imageio.v3 as iio
        except ImportError:
            raise FuzzcError(
                "writing .mp4 needs imageio with its ffmpeg plugin",
                hint="pip install 'imageio[ffmpeg]', or write a .gif",
            ) from None
        return bytes(iio.imwrite("<bytes>", np.stack(frames), extension=".mp4", fps=fps))
    raise FuzzcError(f"cannot write {suffix or 'a file without extension'}: use .gif or .mp4")

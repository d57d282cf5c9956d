"""PPO: clipped surrogate, GAE, on Gymnasium vector environments; Discrete or Box actions.

    agent = PPO("CartPole-v1", PPOConfig(total_steps=50_000, seed=0))
    agent.learn(callback=lambda metrics: print(metrics["step"], metrics["return_mean"]))
    returns = agent.evaluate(episodes=10)

One iteration: collect `n_steps` vector steps from `n_envs` sub-environments with the current
policy, compute GAE advantages, then `n_epochs` passes of minibatch updates of the clipped
surrogate, the value loss and the entropy bonus, with gradient-norm clipping. The learning rate
(and, if asked, the clip range) is annealed linearly to zero over the run.

The policy interface (what a fusion layer implements to make its fused action *the* action):

    policy.distribution(obs, features) -> torch.distributions.Distribution
        obs: (N, *obs_shape) tensor; features: (N, len(feature_names)) float tensor of the
        environment's named features, or None when the learner has no feature names.
        The distribution of the action executed in the environment. The learner samples it,
        stores the sample and `log_prob(sample)` in the rollout buffer, and in each update calls
        `log_prob(stored_action)` and `entropy()` on a freshly built distribution, so the ratio
        is that of the executed action. Discrete: samples are int64 of shape (N,); Box: float
        (N, action_dim), `log_prob` summed over dimensions (shape (N,)). Evaluation executes
        `distribution(...).mode`. The policy is an `nn.Module`; all its parameters are trained.
    critic(obs, features) -> (N,) values (ValueCritic by default).

Optional policy hooks, looked up once when the learner is built:

    policy.param_groups(lr) -> list[dict]
        optimiser parameter groups (say the fuzzy parameters at their own rate) instead of one
        group of `policy.parameters()` at `lr`; annealing scales every group by one factor.
    policy.regularization() -> Tensor
        a scalar added to every minibatch loss (say beta * L_reg + eta * L_interp).
    policy.execute(action, obs, features) -> (env_action, reward_adjustment or None)
        a shield between the stored sample and the environment: the learner stores `action`
        and its log-prob, sends `env_action` (Box: then clipped into bounds), and adds the
        (N,) adjustment (say -penalty per intervention) to the reward it learns from.
    policy.context(obs, features) -> Tensor (N, policy.context_width)
        called after `distribution` on each rollout step; the learner stores it with the step
        and the update passes the minibatch's rows back: `distribution(obs, features,
        context=rows)` (say the rules' outputs, which need no recomputing where nothing in
        them learns).

Truncation: a sub-environment cut by a time limit (truncated and not terminated) ends its
episode, but its reward is raised by gamma * V(final observation), the value of the state the
limit cut off, so GAE may treat the cut like a termination without biasing the value target.

Checkpoints and resuming: with `learn(checkpoint=PATH, checkpoint_every=STEPS)`, every
`checkpoint_every` steps (rounded to whole iterations) the learner resets its environments with
a seed derived from (seed, iteration) and then writes the checkpoint atomically. A resumed run
(`PPO(...).load(PATH)` then `learn(...)` with the same `checkpoint_every`) does the same reset,
so it continues exactly as an unbroken run would: the environments' inner state need not be
saved, only the networks, the optimiser, the torch random state and the counters. Running
episodes are cut (not counted) at a boundary; the value of the state they reached bootstraps
the iteration before it, as at the end of every rollout.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from torch import Tensor, nn

from fuzzc.agents.buffers import RolloutBuffer
from fuzzc.agents.common import (
    Callback,
    EnvSpec,
    Learner,
    action_bounds,
    as_obs,
    clip_grad_norm,
    final_features,
    read_features,
    summarise,
)
from fuzzc.agents.networks import (
    CategoricalPolicy,
    GaussianPolicy,
    ValueCritic,
    make_encoder,
)


@dataclass(frozen=True)
class PPOConfig:
    """PPO's settings. Defaults are CleanRL's ppo.py, except the value loss is not clipped.

    total_steps: environment steps over all sub-environments; the run does
        total_steps // (n_envs * n_steps) iterations.
    n_envs: sub-environments of the vector env; async_envs: AsyncVectorEnv (one process each)
        instead of SyncVectorEnv.
    n_steps: vector steps collected per iteration (a rollout is n_steps * n_envs transitions).
    n_epochs, minibatch_size: passes over a rollout and the rows per gradient step.
    gamma, gae_lambda: discount and GAE's lambda.
    learning_rate, anneal_lr: Adam's rate (eps `adam_eps`), linearly to 0 over the run if set.
    clip_coef, anneal_clip: the surrogate's clip range epsilon, annealed like the rate if set.
    clip_value: if set, the value prediction is clipped to +-clip_value around the rollout's
        and the larger of the clipped and unclipped squared errors is used (CleanRL's form).
    vf_coef: weight of the value loss mean((V - return)^2); ent_coef: entropy bonus weight.
    max_grad_norm: global gradient norm limit; norm_adv: normalise advantages per minibatch.
    hidden, activation: sizes of the actor's and the critic's hidden layers (separate networks,
        for image observations the last size is the CNN's output width).
    log_std_init: initial log standard deviation of Box actions.
    seed: seeds torch, numpy, random and the environments (sub-environment i gets seed + i).
    num_threads: torch.set_num_threads (1 keeps runs reproducible and beats more threads at
        these sizes).
    """

    total_steps: int = 500_000
    n_envs: int = 4
    n_steps: int = 128
    n_epochs: int = 4
    minibatch_size: int = 128
    gamma: float = 0.99
    gae_lambda: float = 0.95
    learning_rate: float = 2.5e-4
    anneal_lr: bool = True
    clip_coef: float = 0.2
    anneal_clip: bool = False
    clip_value: float | None = None
    vf_coef: float = 0.5
    ent_coef: float = 0.01
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    adam_eps: float = 1e-5
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    log_std_init: float = 0.0
    async_envs: bool = False
    seed: int = 0
    num_threads: int = 1

    def __post_init__(self) -> None:
        for name in ("total_steps", "n_envs", "n_steps", "n_epochs", "minibatch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.total_steps < self.n_envs * self.n_steps:
            raise ValueError(
                f"total_steps {self.total_steps} is less than one rollout "
                f"(n_envs * n_steps = {self.n_envs * self.n_steps})"
            )
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))


class PPO(Learner):
    """A PPO learner on its own vector environment; see the module docstring."""

    algo = "ppo"

    def __init__(
        self,
        env: EnvSpec,
        config: PPOConfig | None = None,
        policy: nn.Module | None = None,
        critic: nn.Module | None = None,
        feature_names: tuple[str, ...] | None = None,
        env_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        cfg = config or PPOConfig()
        obs_space, action_space = self._open(env, cfg, feature_names, env_kwargs)
        if not isinstance(obs_space, spaces.Box):
            raise ValueError(f"PPO needs a Box observation space, got {obs_space}")
        self.discrete = isinstance(action_space, spaces.Discrete)
        if not self.discrete and not isinstance(action_space, spaces.Box):
            raise ValueError(f"PPO needs a Discrete or Box action space, got {action_space}")

        # Networks: separate actor and critic, as Stable-Baselines3's default MlpPolicy.
        if policy is None:
            encoder = make_encoder(obs_space, cfg.hidden, cfg.activation)
            if self.discrete:
                policy = CategoricalPolicy(encoder, int(action_space.n))
            else:
                dim = int(np.prod(action_space.shape))
                policy = GaussianPolicy(encoder, dim, cfg.log_std_init)
        if critic is None:
            critic = ValueCritic(make_encoder(obs_space, cfg.hidden, cfg.activation))
        self.policy, self.critic = policy, critic
        if hasattr(policy, "param_groups"):
            groups = _merged(
                [
                    *policy.param_groups(cfg.learning_rate),
                    {"params": list(critic.parameters()), "lr": cfg.learning_rate},
                ]
            )
        else:  # one group: each group costs the optimiser step a pass of Python bookkeeping
            groups = [{"params": [*policy.parameters(), *critic.parameters()]}]
        # The fused kernel updates every parameter in one call: 4x faster than the loop over
        # parameters at these sizes, the same arithmetic.
        self.optimizer = torch.optim.Adam(
            groups, lr=cfg.learning_rate, eps=cfg.adam_eps, fused=True
        )
        for group in self.optimizer.param_groups:
            group["base_lr"] = group["lr"]
        self.parameters = [p for group in self.optimizer.param_groups for p in group["params"]]
        self._regularization = getattr(policy, "regularization", None)
        self._execute = getattr(policy, "execute", None)
        self._context = getattr(policy, "context", None)
        self._bounds = None if self.discrete else action_bounds(action_space)

        # Storage: one rollout, preallocated.
        obs_dtype = torch.uint8 if obs_space.dtype == np.uint8 else torch.float32
        self.buffer = RolloutBuffer(
            cfg.n_steps,
            cfg.n_envs,
            obs_space.shape,
            () if self.discrete else action_space.shape,
            obs_dtype=obs_dtype,
            action_dtype=torch.int64 if self.discrete else torch.float32,
            feature_dim=len(self.feature_names or ()),
            context_dim=policy.context_width if self._context is not None else 0,
        )
        self.rollout_steps = cfg.n_envs * cfg.n_steps
        self.num_iterations = cfg.total_steps // self.rollout_steps
        self.iteration = 0
        self._start()

    @property
    def step(self) -> int:  # type: ignore[override]
        return self.iteration * self.rollout_steps

    # ---- acting -------------------------------------------------------------------------
    def act(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        """The deterministic action (the distribution's mode) for evaluation."""
        return self.policy.distribution(obs, features).mode

    # ---- one iteration: rollout, advantages, update ------------------------------------------
    def collect(self) -> None:
        cfg, buf = self.config, self.buffer
        for t in range(cfg.n_steps):
            obs, features = self.obs, self.features
            dist = self.policy.distribution(obs, features)
            action = dist.sample()
            buf.obs[t] = obs
            if buf.features is not None:
                buf.features[t] = features
            buf.actions[t] = action
            buf.log_probs[t] = dist.log_prob(action)
            buf.values[t] = self.critic(obs, features)
            if buf.context is not None:
                buf.context[t] = self._context(obs, features)

            env_action, adjustment = action, None
            if self._execute is not None:
                env_action, adjustment = self._execute(action, obs, features)
            if self._bounds is not None:
                env_action = torch.clamp(env_action, self._bounds[0], self._bounds[1])
            next_obs, reward, terminated, truncated, info = self.envs.step(env_action.numpy())
            ended = terminated | truncated
            self.tracker.step(reward, ended)

            rewards = torch.from_numpy(reward).float()
            if adjustment is not None:
                rewards += adjustment
            cut = truncated & ~terminated
            if cut.any():  # bootstrap from the state the time limit cut off
                rows = np.flatnonzero(cut)
                final = as_obs(np.stack(info["final_obs"][rows]))
                final_f = final_features(info, self.feature_names)
                values = self.critic(final, final_f[rows] if final_f is not None else None)
                rewards[rows] += cfg.gamma * values
            buf.rewards[t] = rewards
            buf.episode_ends[t] = torch.from_numpy(ended)
            self.obs = as_obs(next_obs)
            self.features = read_features(info, self.feature_names)
        buf.finish(self.critic(self.obs, self.features), cfg.gamma, cfg.gae_lambda)

    def update(self, clip: float) -> Tensor:
        """n_epochs passes of minibatch gradient steps; returns the last epoch's mean losses
        (policy, value, entropy, approx. KL, clip fraction) as one tensor."""
        cfg = self.config
        data = self.buffer.flat()
        rows = self.rollout_steps
        whole = cfg.minibatch_size >= rows
        if whole:  # one minibatch is the whole rollout: no gathers, advantages normalised once
            data["advantages"] = self._normalised(data["advantages"])  # type: ignore[arg-type]
        # Losses are reported for the last epoch only: measuring every minibatch of every
        # epoch would add a tenth to the update's kernels for numbers nobody reads.
        stats = torch.zeros(5)
        last = cfg.n_epochs - 1
        for epoch in range(cfg.n_epochs):
            if whole:
                self._minibatch_step(data, clip, stats if epoch == last else None)
                continue
            order = torch.randperm(rows)
            for start in range(0, rows, cfg.minibatch_size):
                index = order[start : start + cfg.minibatch_size]
                batch = {k: v[index] if v is not None else None for k, v in data.items()}
                batch["advantages"] = self._normalised(batch["advantages"])  # type: ignore[arg-type]
                self._minibatch_step(batch, clip, stats if epoch == last else None)
        return stats / len(range(0, rows, cfg.minibatch_size))

    def _normalised(self, advantages: Tensor) -> Tensor:
        if not self.config.norm_adv or advantages.numel() < 2:
            return advantages
        return (advantages - advantages.mean()) / (advantages.std() + 1e-8)

    def _minibatch_step(
        self, batch: Mapping[str, Tensor | None], clip: float, stats: Tensor | None
    ) -> None:
        """One gradient step; adds (policy, value, entropy, approx. KL, clip share) to `stats`."""
        cfg = self.config
        obs, features, context = batch["obs"], batch["features"], batch["context"]
        if context is None:
            dist = self.policy.distribution(obs, features)
        else:
            dist = self.policy.distribution(obs, features, context=context)
        log_ratio = dist.log_prob(batch["actions"]) - batch["log_probs"]
        ratio = log_ratio.exp()
        advantages = batch["advantages"]
        policy_loss = torch.max(
            -advantages * ratio, -advantages * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)
        ).mean()

        values, returns = self.critic(obs, features), batch["returns"]
        if cfg.clip_value is None:
            value_loss = (values - returns).square().mean()
        else:
            old = batch["values"]
            clipped = old + torch.clamp(values - old, -cfg.clip_value, cfg.clip_value)
            value_loss = torch.max((values - returns).square(), (clipped - returns).square())
            value_loss = value_loss.mean()

        loss = policy_loss + cfg.vf_coef * value_loss
        entropy = None
        if cfg.ent_coef:
            entropy = dist.entropy().mean()
            loss = loss - cfg.ent_coef * entropy
        if self._regularization is not None:
            regularization = self._regularization()
            if regularization.requires_grad:  # a constant moves no gradient: leave it out
                loss = loss + regularization

        for parameter in self.parameters:
            parameter.grad = None
        loss.backward()
        clip_grad_norm(self.parameters, cfg.max_grad_norm)
        self.optimizer.step()  # fused: fuzzc.compiler.versions' hook moves the version counters
        if stats is None:
            return
        with torch.no_grad():
            if entropy is None:  # no bonus: the entropy is only reported, outside the graph
                entropy = dist.entropy().mean()
            approx_kl = ((ratio - 1.0) - log_ratio).mean()
            clipped_share = ((ratio - 1.0).abs() > clip).float().mean()
            stats += torch.stack([policy_loss, value_loss, entropy, approx_kl, clipped_share])

    def learn(
        self,
        callback: Callback | None = None,
        checkpoint: str | Path | None = None,
        checkpoint_every: int = 0,
    ) -> None:
        """Train to `total_steps`; `callback(metrics)` after every iteration.

        metrics: step, iteration, episodes (finished so far), return_mean and length_mean (of
        the episodes finished in this iteration; nan if none), policy_loss, value_loss,
        entropy, approx_kl, clip_fraction, learning_rate, steps_per_second (of this iteration).
        """
        with self.random.active():
            self._learn(callback, checkpoint, checkpoint_every)

    def _learn(
        self, callback: Callback | None, checkpoint: str | Path | None, checkpoint_every: int
    ) -> None:
        cfg = self.config
        every = max(1, checkpoint_every // self.rollout_steps) if checkpoint_every else 0
        while self.iteration < self.num_iterations:
            started = time.perf_counter()
            if every and self.iteration % every == 0 and self._boundary_done < self.iteration:
                self._boundary(self.iteration, checkpoint)
            frac = 1.0 - self.iteration / self.num_iterations
            for group in self.optimizer.param_groups:
                group["lr"] = group["base_lr"] * (frac if cfg.anneal_lr else 1.0)
            clip = cfg.clip_coef * (frac if cfg.anneal_clip else 1.0)

            with torch.inference_mode():
                self.collect()
            losses = self.update(clip).tolist()
            self.iteration += 1

            if callback is not None:
                returns, lengths = self.tracker.drain()
                elapsed = time.perf_counter() - started
                metrics = {
                    "step": self.step,
                    "iteration": self.iteration,
                    "episodes": self.tracker.total,
                    **summarise(returns, lengths),
                    **dict(zip(LOSS_NAMES, losses, strict=True)),
                    "learning_rate": self.optimizer.param_groups[0]["lr"],
                    "steps_per_second": self.rollout_steps / elapsed,
                }
                with self.random.paused():
                    callback(metrics)
            else:
                self.tracker.drain()
        if checkpoint is not None:
            self.save(checkpoint)

    # ---- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            **self._common_state(),
            "iteration": self.iteration,
            "policy": self.policy.state_dict(),
            "critic": self.critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
        }

    def load(self, path: str | Path) -> PPO:
        """Continue from a checkpoint written by `save` with the same config."""
        state = self._read(path)
        self.policy.load_state_dict(state["policy"])
        self.critic.load_state_dict(state["critic"])
        saved = state["optimizer"]
        if len(saved["param_groups"]) != len(self.optimizer.param_groups):
            # A run saved before groups of the same settings were merged (`_merged`): merged
            # the same way, its parameter indices line up with this optimiser's groups.
            saved = {**saved, "param_groups": _merged(saved["param_groups"])}
        self.optimizer.load_state_dict(saved)
        for group in self.optimizer.param_groups:  # base_lr is restored with the groups
            group.setdefault("base_lr", group["lr"])
        self.iteration = int(state["iteration"])
        self._resume(state)
        return self


LOSS_NAMES = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")


def _merged(groups: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Parameter groups with the same settings as one (a fused policy's actor and the critic
    at the same rate): each group costs every optimiser step a pass of Python bookkeeping."""
    merged: list[dict[str, Any]] = []
    for group in groups:
        settings = {k: v for k, v in group.items() if k != "params"}
        for kept in merged:
            if {k: v for k, v in kept.items() if k != "params"} == settings:
                kept["params"] = [*kept["params"], *group["params"]]
                break
        else:
            merged.append({**group, "params": list(group["params"])})
    return merged

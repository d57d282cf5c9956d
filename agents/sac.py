"""SAC: twin critics, Polyak-averaged targets, automatic entropy tuning; Box actions.

    agent = SAC("Pendulum-v1", SACConfig(total_steps=20_000, learning_rate=1e-3, seed=0))
    agent.learn(callback=lambda metrics: print(metrics["step"], metrics["return_mean"]))
    returns = agent.evaluate(episodes=10)

Each vector step: act (uniformly at random in the action box for the first `learning_starts`
steps, then by sampling the policy), store the transition in the replay buffer, and once past
`learning_starts` do `updates_per_step` gradient updates, each on a batch drawn uniformly:

    alpha   <- minimise -log(alpha) * (log pi(a|s) + target_entropy)      (if autotune)
    critics <- minimise 0.5 * sum_i mean((Q_i(s, a) - y)^2),
               y = r + gamma * (1 - terminated) * (min_i Q'_i(s', a') - alpha * log pi(a'|s'))
    actor   <- minimise mean(alpha * log pi(a~|s) - min_i Q_i(s, a~)),  a~ reparameterised
    targets <- Q' + tau * (Q - Q')

in that order (Stable-Baselines3's): one policy sample on s serves the alpha and the actor
loss; the actor loss reads the critics after their step, with the critics' weights held
constant (no gradient is computed for them there).

The policy interface (what a fusion layer implements to make its fused action *the* action):

    policy.sample(obs, features) -> (action, log_prob)
        obs: (N, *obs_shape); features: (N, len(feature_names)) float tensor of the
        environment's named features, or None when the learner has no feature names.
        A reparameterised draw of the executed action, in the action space's units (shape
        (N, action_dim)), and its log-density (N,), every change of variables included (the
        default SquashedGaussianPolicy: tanh and the scaling into the bounds). Gradients
        must flow from both outputs into the policy's parameters.
    policy.deterministic(obs, features) -> action   what evaluation executes.
    The policy is an `nn.Module`; all its parameters are trained by the actor loss.
    critic(obs, action, features) -> (members, N) Q-values (TwinQCritic by default).

Optional policy hooks, as in ppo.py: `param_groups(lr)` (the actor optimiser's groups),
`regularization()` (a scalar added to the actor loss), `execute(action, obs, features) ->
(env_action, reward_adjustment or None)` (a shield: the buffer stores the policy's own action
and the adjusted reward; the environment gets `env_action`, clipped into bounds); and the
attribute `explores_with_policy = True`, which replaces the uniformly random actions of the
first `learning_starts` steps by the policy's own samples (a policy fused with rules then
fills the buffer with the rules' behaviour from the first step).
`context(obs, features)` with `context_width`, as in ppo.py: stored with each transition and
passed back to the actor loss's draw, `sample(obs, features, context)`; where the policy says
`context_of_next = True`, also asked for each transition's next observation (in the rollout,
after the step's own) and passed back to the target's draw on it.

Truncation: the replay buffer stores each transition's real next observation (the final one
where an episode ended; Gymnasium's SAME_STEP autoreset puts it in info["final_obs"]) and a
`terminated` flag that is 0 for time-limit truncations, so those still bootstrap.

Checkpoints and resuming work as in ppo.py: every `checkpoint_every` steps the environments
are reset with a seed derived from (seed, step), then the checkpoint (networks, targets,
optimisers, log alpha, the replay buffer's filled part, torch's random state) is written
atomically; a resumed run does the same reset and continues exactly as an unbroken one.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from torch import Tensor, nn

from fuzzc.agents.buffers import ReplayBuffer, Transitions
from fuzzc.agents.common import (
    Callback,
    EnvSpec,
    Learner,
    action_bounds,
    as_obs,
    final_features,
    final_observations,
    read_features,
    summarise,
)
from fuzzc.agents.networks import (
    Flatten,
    SquashedGaussianPolicy,
    TwinQCritic,
    is_image,
    make_encoder,
)


@dataclass(frozen=True)
class SACConfig:
    """SAC's settings. Defaults are Stable-Baselines3's, but for `learning_starts` (CleanRL's).

    total_steps: environment steps over all sub-environments (n_envs of them; async_envs for
        AsyncVectorEnv).
    buffer_size: replay capacity (the buffer holds at most total_steps, so it is allocated at
        min(buffer_size, total_steps) rows).
    batch_size: transitions per gradient update; updates_per_step: updates per vector step.
    learning_starts: steps of uniformly random actions before the first update.
    gamma: discount; tau: Polyak coefficient of the target critics (every update).
    learning_rate: Adam's rate for the actor, the critics and alpha.
    autotune: learn alpha towards `target_entropy` (None: -action_dim); alpha: its initial
        value under autotune, the fixed value otherwise.
    hidden, activation: the actor's and each critic's hidden layers (for images, the last
        size is the CNN's width; the two critics share one CNN).
    log_std_bounds: clamp of the actor's log standard deviation.
    seed, num_threads: as in PPOConfig.
    """

    total_steps: int = 100_000
    n_envs: int = 1
    buffer_size: int = 1_000_000
    batch_size: int = 256
    updates_per_step: int = 1
    learning_starts: int = 5_000
    gamma: float = 0.99
    tau: float = 0.005
    learning_rate: float = 3e-4
    autotune: bool = True
    alpha: float = 1.0
    target_entropy: float | None = None
    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    log_std_bounds: tuple[float, float] = (-20.0, 2.0)
    async_envs: bool = False
    seed: int = 0
    num_threads: int = 1

    def __post_init__(self) -> None:
        for name in ("total_steps", "n_envs", "buffer_size", "batch_size", "updates_per_step"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.learning_starts < 0:
            raise ValueError(f"learning_starts must be >= 0, got {self.learning_starts}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")
        if self.alpha <= 0.0:
            raise ValueError(f"alpha must be positive, got {self.alpha}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        object.__setattr__(self, "log_std_bounds", tuple(float(b) for b in self.log_std_bounds))


class SAC(Learner):
    """A SAC learner on its own vector environment; see the module docstring."""

    algo = "sac"

    def __init__(
        self,
        env: EnvSpec,
        config: SACConfig | None = None,
        policy: nn.Module | None = None,
        critic: nn.Module | None = None,
        feature_names: tuple[str, ...] | None = None,
        env_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        cfg = config or SACConfig()
        obs_space, action_space = self._open(env, cfg, feature_names, env_kwargs)
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"SAC needs a Box (continuous) action space, got {action_space}")
        if not isinstance(obs_space, spaces.Box):
            raise ValueError(f"SAC needs a Box observation space, got {obs_space}")
        self.low, self.high = action_bounds(action_space)
        action_dim = self.low.numel()

        # Networks: actor, twin critics (one batched ensemble) and their Polyak target.
        if policy is None:
            encoder = make_encoder(obs_space, cfg.hidden, cfg.activation, orthogonal=False)
            policy = SquashedGaussianPolicy(
                encoder, action_space.low, action_space.high, cfg.log_std_bounds
            )
        if critic is None:
            if is_image(obs_space):
                critic_encoder: nn.Module = make_encoder(obs_space, cfg.hidden)
            else:
                critic_encoder = Flatten(obs_space.shape)
            critic = TwinQCritic(
                critic_encoder,
                critic_encoder.out_dim,
                action_space.low,
                action_space.high,
                cfg.hidden,
                cfg.activation,
            )
        self.policy, self.critic = policy, critic
        self.target = copy.deepcopy(critic).requires_grad_(False)
        self.critic_parameters = list(critic.parameters())
        # Only these are frozen for the actor's loss and released after it (a critic may
        # arrive with parameters of its own held fixed).
        self._trainable_critic = [p for p in self.critic_parameters if p.requires_grad]
        self.target_parameters = list(self.target.parameters())

        # Optimisers (fused Adam: one kernel per step for all of a network's parameters).
        groups = (
            policy.param_groups(cfg.learning_rate)
            if hasattr(policy, "param_groups")
            else [{"params": list(policy.parameters())}]
        )
        self.actor_optimizer = torch.optim.Adam(groups, lr=cfg.learning_rate, fused=True)
        self.actor_parameters = [p for g in self.actor_optimizer.param_groups for p in g["params"]]
        self.critic_optimizer = torch.optim.Adam(
            self.critic_parameters, lr=cfg.learning_rate, fused=True
        )
        self.log_alpha = torch.tensor(float(np.log(cfg.alpha)), requires_grad=cfg.autotune)
        self.alpha_optimizer = (
            torch.optim.Adam([self.log_alpha], lr=cfg.learning_rate, fused=True)
            if cfg.autotune
            else None
        )
        self.target_entropy = (
            -float(action_dim) if cfg.target_entropy is None else float(cfg.target_entropy)
        )
        self._regularization = getattr(policy, "regularization", None)
        self._execute = getattr(policy, "execute", None)
        self._context = getattr(policy, "context", None)
        self._random_start = not getattr(policy, "explores_with_policy", False)
        self._context_of_next = self._context is not None and getattr(
            policy, "context_of_next", False
        )

        obs_dtype = torch.uint8 if obs_space.dtype == np.uint8 else torch.float32
        self.buffer = ReplayBuffer(
            min(cfg.buffer_size, cfg.total_steps),
            obs_space.shape,
            action_dim,
            obs_dtype=obs_dtype,
            feature_dim=len(self.feature_names or ()),
            context_dim=policy.context_width if self._context is not None else 0,
            next_context=self._context_of_next,
        )
        self.step = 0
        self._start()

    @property
    def alpha(self) -> Tensor:
        return self.log_alpha.detach().exp()

    # ---- acting -------------------------------------------------------------------------
    def act(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        """The deterministic action for evaluation."""
        return self.policy.deterministic(obs, features)

    def collect(self) -> None:
        """One vector step: act, step the environments, store the transitions."""
        cfg, obs, features = self.config, self.obs, self.features
        if self._random_start and self.step < cfg.learning_starts:
            action = self.low + torch.rand(cfg.n_envs, self.low.numel()) * (self.high - self.low)
        else:
            action, _ = self.policy.sample(obs, features)
        env_action, adjustment = action, None
        if self._execute is not None:
            env_action, adjustment = self._execute(action, obs, features)
        env_action = torch.clamp(env_action, self.low, self.high)
        next_obs, reward, terminated, truncated, info = self.envs.step(env_action.numpy())
        ended = terminated | truncated
        self.tracker.step(reward, ended)

        next_features = read_features(info, self.feature_names)
        if ended.any():  # the real next state of an ended episode is its final observation
            real_next = final_observations(info, next_obs, ended)
            if next_features is not None:
                final_f = final_features(info, self.feature_names)
                rows = torch.from_numpy(ended)
                real_next_features = torch.where(rows.unsqueeze(1), final_f, next_features)
            else:
                real_next_features = None
            following = as_obs(next_obs)
        else:
            real_next, real_next_features = as_obs(next_obs), next_features
            following = real_next  # the same tensor: the next step finds its context kept
        rewards = torch.from_numpy(reward).float()
        if adjustment is not None:
            rewards += adjustment
        context = next_context = None
        if self._context is not None:
            context = self._context(obs, features)
            if self._context_of_next:
                next_context = self._context(real_next, real_next_features)
        self.buffer.add(
            obs,
            action,
            rewards,
            real_next,
            torch.from_numpy(terminated).float(),
            features,
            real_next_features,
            context,
            next_context,
        )
        self.obs, self.features = following, next_features
        self.step += cfg.n_envs

    # ---- one gradient update ----------------------------------------------------------------
    def update(self) -> Tensor:
        """One update of alpha, the critics, the actor and the targets on a sampled batch;
        returns (critic loss, actor loss, alpha, alpha loss, mean Q) as one tensor."""
        cfg = self.config
        batch: Transitions = self.buffer.sample(cfg.batch_size)
        if batch.context is None:
            actions_pi, log_pi = self.policy.sample(batch.obs, batch.features)
        else:
            actions_pi, log_pi = self.policy.sample(batch.obs, batch.features, batch.context)
        alpha = self.alpha
        alpha_loss = torch.zeros(())
        if self.alpha_optimizer is not None:
            # The loss is linear in log alpha: its gradient is written down rather than
            # taken by a backward pass (three graph nodes and the engine's start-up per update).
            entropy_gap = log_pi.detach() + self.target_entropy
            alpha_loss = -(self.log_alpha.detach() * entropy_gap).mean()
            self.log_alpha.grad = -entropy_gap.mean()
            adam_step(self.alpha_optimizer)

        with torch.no_grad():
            if batch.next_context is None:
                next_actions, next_log_pi = self.policy.sample(batch.next_obs, batch.next_features)
            else:
                next_actions, next_log_pi = self.policy.sample(
                    batch.next_obs, batch.next_features, batch.next_context
                )
            next_q = self.target(batch.next_obs, next_actions, batch.next_features).min(0).values
            soft_next = next_q - alpha * next_log_pi
            target_q = batch.rewards + cfg.gamma * (1.0 - batch.terminated) * soft_next
        q = self.critic(batch.obs, batch.actions, batch.features)
        critic_loss = 0.5 * (q - target_q).square().mean(1).sum()
        for parameter in self.critic_parameters:
            parameter.grad = None
        critic_loss.backward()
        adam_step(self.critic_optimizer)

        for parameter in self._trainable_critic:  # constants in the actor's loss
            parameter.requires_grad_(False)
        q_pi = self.critic(batch.obs, actions_pi, batch.features).min(0).values
        actor_loss = (alpha * log_pi - q_pi).mean()
        if self._regularization is not None:
            actor_loss = actor_loss + self._regularization()
        for parameter in self.actor_parameters:
            parameter.grad = None
        actor_loss.backward()
        adam_step(self.actor_optimizer)
        for parameter in self._trainable_critic:
            parameter.requires_grad_(True)

        with torch.no_grad():
            torch._foreach_lerp_(self.target_parameters, self.critic_parameters, cfg.tau)
            return torch.stack(
                [critic_loss.detach(), actor_loss.detach(), alpha, alpha_loss.detach(), q.mean()]
            )

    def learn(
        self,
        callback: Callback | None = None,
        checkpoint: str | Path | None = None,
        checkpoint_every: int = 0,
        report_every: int = 1_000,
    ) -> None:
        """Train to `total_steps`; `callback(metrics)` every `report_every` steps and at the end.

        metrics: step, episodes (finished so far), return_mean and length_mean (of the episodes
        finished since the last report; nan if none), critic_loss, actor_loss, alpha,
        alpha_loss, q_mean (means over the updates since the last report; nan before the
        first), steps_per_second (since the last report).
        """
        with self.random.active():
            self._learn(callback, checkpoint, checkpoint_every, report_every)

    def _learn(
        self,
        callback: Callback | None,
        checkpoint: str | Path | None,
        checkpoint_every: int,
        report_every: int,
    ) -> None:
        cfg = self.config
        every = max(1, checkpoint_every // cfg.n_envs) * cfg.n_envs if checkpoint_every else 0
        report = max(1, report_every // cfg.n_envs) * cfg.n_envs
        sums, updates = torch.zeros(5), 0
        started, last_report = time.perf_counter(), self.step
        while self.step < cfg.total_steps:
            if every and self.step % every == 0 and self._boundary_done < self.step:
                self._boundary(self.step, checkpoint)
            with torch.inference_mode():
                self.collect()
            if self.step > cfg.learning_starts:
                for _ in range(cfg.updates_per_step):
                    sums += self.update()
                    updates += 1
            if self.step % report == 0 or self.step >= cfg.total_steps:
                returns, lengths = self.tracker.drain()
                if callback is not None:
                    means = (sums / updates).tolist() if updates else [float("nan")] * 5
                    elapsed = time.perf_counter() - started
                    metrics = {
                        "step": self.step,
                        "episodes": self.tracker.total,
                        **summarise(returns, lengths),
                        **dict(zip(LOSS_NAMES, means, strict=True)),
                        "steps_per_second": (self.step - last_report) / elapsed,
                    }
                    with self.random.paused():
                        callback(metrics)
                sums.zero_()
                updates = 0
                started, last_report = time.perf_counter(), self.step
        if checkpoint is not None:
            self.save(checkpoint)

    # ---- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        state = {
            **self._common_state(),
            "step": self.step,
            "policy": self.policy.state_dict(),
            "critic": self.critic.state_dict(),
            "target": self.target.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "buffer": self.buffer.state_dict(),
        }
        if self.alpha_optimizer is not None:
            state["alpha_optimizer"] = self.alpha_optimizer.state_dict()
        return state

    def load(self, path: str | Path) -> SAC:
        """Continue from a checkpoint written by `save` with the same config."""
        state = self._read(path)
        self.policy.load_state_dict(state["policy"])
        self.critic.load_state_dict(state["critic"])
        self.target.load_state_dict(state["target"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        if self.alpha_optimizer is not None:
            self.alpha_optimizer.load_state_dict(state["alpha_optimizer"])
        self.buffer.load_state_dict(state["buffer"])
        self.step = int(state["step"])
        self._resume(state)
        return self


LOSS_NAMES = ("critic_loss", "actor_loss", "alpha", "alpha_loss", "q_mean")


def adam_step(optimizer: torch.optim.Optimizer) -> None:
    """`optimizer.step()` for the fused Adam optimisers built above, without its bookkeeping.

    `Optimizer.step` spends about 0.15 ms a call here in Python (hooks, profiling labels, the
    per-group gathering and checks) around a fused kernel of under 0.1 ms, three times an
    update. Where its state is in place (every step after the first) and the settings are
    those this learner builds, this makes exactly the calls Adam's fused path makes: one
    increment of the step counts and one `torch._fused_adam_` per group, over the parameters
    that have a gradient (Adam skips the others), so parameters and state come out bit for
    bit the same (tests compare them), and the stepped parameters' version counters move as
    `Optimizer.step`'s post-step hook (fuzzc.compiler.versions) moves them. Anything else goes
    through `optimizer.step()`.
    """
    if not isinstance(optimizer, torch.optim.Adam):
        optimizer.step()
        return
    state = optimizer.state
    calls = []
    for group in optimizer.param_groups:
        if not group["fused"] or group["amsgrad"] or group["maximize"] or group["capturable"]:
            optimizer.step()
            return
        if group["differentiable"] or group.get("decoupled_weight_decay", False):
            optimizer.step()
            return
        params = [p for p in group["params"] if p.grad is not None]
        if not params:
            continue
        states = [state.get(p) for p in params]
        if any(not s for s in states):  # the first step creates the state
            optimizer.step()
            return
        calls.append((group, params, states))
    for group, params, states in calls:
        steps = [s["step"] for s in states]
        beta1, beta2 = group["betas"]
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(
            params,
            [p.grad for p in params],
            [s["exp_avg"] for s in states],
            [s["exp_avg_sq"] for s in states],
            [],
            steps,
            amsgrad=False,
            lr=group["lr"],
            beta1=beta1,
            beta2=beta2,
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=False,
            grad_scale=None,
            found_inf=None,
        )
        # The hook this bypasses: the compiled rules key their graph-free plan on these.
        torch.autograd.graph.increment_version(params)

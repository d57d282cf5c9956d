"""Experience storage in preallocated tensors: PPO's rollout buffer and SAC's replay buffer.

Both are written one vector step at a time with tensor copies (no Python lists, no numpy
round trip) and read as whole tensors or sampled batches. Observations keep the space's dtype
(uint8 images stay uint8: four times less memory than float32).

Conventions:
- `episode_ends[t, i]` is 1 when sub-environment i's episode ended (terminated or truncated)
  on step t, so the observation at t + 1 starts a new episode. A truncated step's reward
  already holds gamma * V(final observation) (the learner adds it), so GAE may cut the episode
  there like a termination.
- `terminated` in the replay buffer is 1 only for a true termination: a time-limit truncation
  still bootstraps from the stored `next_obs` (the episode's final observation).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor


def compute_gae(
    rewards: Tensor,
    values: Tensor,
    episode_ends: Tensor,
    next_value: Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimates and lambda-returns over a (T, N) rollout.

    delta_t = r_t + gamma * V(s_{t+1}) * (1 - end_t) - V(s_t)
    A_t     = delta_t + gamma * lambda * (1 - end_t) * A_{t+1}
    V(s_T) is `next_value` (the value of the observation after the last step); returns = A + V.
    """
    steps = rewards.shape[0]
    advantages = torch.empty_like(rewards)
    continues = 1.0 - episode_ends
    next_values = torch.cat([values[1:], next_value.unsqueeze(0)], dim=0)
    deltas = rewards + gamma * next_values * continues - values
    discounts = (gamma * gae_lambda) * continues
    running = torch.zeros_like(next_value)
    for t in range(steps - 1, -1, -1):
        running = deltas[t] + discounts[t] * running
        advantages[t] = running
    return advantages, advantages + values


class RolloutBuffer:
    """PPO's on-policy storage for `n_steps` vector steps of `n_envs` sub-environments.

    The learner writes row t of each tensor in place (`obs[t].copy_(...)`); `flat` views every
    field as (n_steps * n_envs, ...) for minibatching.
    """

    def __init__(
        self,
        n_steps: int,
        n_envs: int,
        obs_shape: Sequence[int],
        action_shape: Sequence[int],
        obs_dtype: torch.dtype = torch.float32,
        action_dtype: torch.dtype = torch.float32,
        feature_dim: int = 0,
        context_dim: int = 0,
    ) -> None:
        self.n_steps, self.n_envs = n_steps, n_envs
        shape = (n_steps, n_envs)
        self.obs = torch.zeros(shape + tuple(obs_shape), dtype=obs_dtype)
        self.features = torch.zeros(shape + (feature_dim,)) if feature_dim else None
        # What the policy's `context` hook returned for each step (see ppo.py), if it has one.
        self.context = torch.zeros(shape + (context_dim,)) if context_dim else None
        self.actions = torch.zeros(shape + tuple(action_shape), dtype=action_dtype)
        self.log_probs = torch.zeros(shape)
        self.rewards = torch.zeros(shape)
        self.values = torch.zeros(shape)
        self.episode_ends = torch.zeros(shape)
        self.advantages = torch.zeros(shape)
        self.returns = torch.zeros(shape)

    def finish(self, next_value: Tensor, gamma: float, gae_lambda: float) -> None:
        """Fill advantages and returns once the rollout is complete."""
        advantages, returns = compute_gae(
            self.rewards, self.values, self.episode_ends, next_value, gamma, gae_lambda
        )
        self.advantages.copy_(advantages)
        self.returns.copy_(returns)

    def flat(self) -> dict[str, Tensor | None]:
        """Every field as (n_steps * n_envs, ...): views, not copies."""
        n = self.n_steps * self.n_envs

        def view(t: Tensor) -> Tensor:
            return t.reshape((n,) + t.shape[2:])

        return {
            "obs": view(self.obs),
            "features": view(self.features) if self.features is not None else None,
            "context": view(self.context) if self.context is not None else None,
            "actions": view(self.actions),
            "log_probs": view(self.log_probs),
            "values": view(self.values),
            "advantages": view(self.advantages),
            "returns": view(self.returns),
        }


class Transitions(NamedTuple):
    obs: Tensor
    actions: Tensor
    rewards: Tensor
    next_obs: Tensor
    terminated: Tensor
    features: Tensor | None
    next_features: Tensor | None
    context: Tensor | None = None  # the policy's `context` for obs (see sac.py), if stored
    next_context: Tensor | None = None  # and for next_obs, if stored


class ReplayBuffer:
    """SAC's off-policy storage: a ring of `capacity` transitions in preallocated tensors.

    `add` writes one vector step (n_envs rows) at the ring position; `sample` draws a batch
    uniformly from what has been written, with the global torch generator (seeded by the
    learner) so a run is reproducible. `state_dict` holds only the filled part, for checkpoints.
    With `context_dim`, each transition also keeps what the policy's `context` hook gave for
    its observation, and with `next_context` for its next observation too (a checkpoint
    without them, from before they were kept, leaves `sample` returning none, so the learner
    recomputes what they would have saved).
    """

    def __init__(
        self,
        capacity: int,
        obs_shape: Sequence[int],
        action_dim: int,
        obs_dtype: torch.dtype = torch.float32,
        feature_dim: int = 0,
        context_dim: int = 0,
        next_context: bool = False,
    ) -> None:
        if capacity < 1:
            raise ValueError("replay buffer capacity must be at least 1")
        self.capacity = capacity
        self.obs = torch.zeros((capacity,) + tuple(obs_shape), dtype=obs_dtype)
        self.next_obs = torch.zeros_like(self.obs)
        self.actions = torch.zeros(capacity, action_dim)
        self.rewards = torch.zeros(capacity)
        self.terminated = torch.zeros(capacity)
        self.features = torch.zeros(capacity, feature_dim) if feature_dim else None
        self.next_features = torch.zeros(capacity, feature_dim) if feature_dim else None
        self.context = torch.zeros(capacity, context_dim) if context_dim else None
        self.context_kept = self.context is not None
        self.next_context = (
            torch.zeros(capacity, context_dim) if context_dim and next_context else None
        )
        self.next_context_kept = self.next_context is not None
        self.position = 0
        self.size = 0

    def add(
        self,
        obs: Tensor,
        actions: Tensor,
        rewards: Tensor,
        next_obs: Tensor,
        terminated: Tensor,
        features: Tensor | None = None,
        next_features: Tensor | None = None,
        context: Tensor | None = None,
        next_context: Tensor | None = None,
    ) -> None:
        rows = obs.shape[0]
        start = self.position
        if start + rows <= self.capacity:
            where: slice | Tensor = slice(start, start + rows)
        else:  # wraps around the end of the ring
            where = torch.arange(start, start + rows) % self.capacity
        self.obs[where] = obs
        self.actions[where] = actions
        self.rewards[where] = rewards
        self.next_obs[where] = next_obs
        self.terminated[where] = terminated
        if self.features is not None and self.next_features is not None:
            self.features[where] = features
            self.next_features[where] = next_features
        if self.context is not None:
            self.context[where] = context
        if self.next_context is not None:
            self.next_context[where] = next_context
        self.position = (start + rows) % self.capacity
        self.size = min(self.size + rows, self.capacity)

    def sample(self, batch_size: int) -> Transitions:
        index = torch.randint(0, self.size, (batch_size,))

        def rows(t: Tensor | None, kept: bool = True) -> Tensor | None:
            # index_select: the same rows as t[index], without advanced indexing's set-up.
            return t.index_select(0, index) if t is not None and kept else None

        return Transitions(
            self.obs.index_select(0, index),
            self.actions.index_select(0, index),
            self.rewards.index_select(0, index),
            self.next_obs.index_select(0, index),
            self.terminated.index_select(0, index),
            rows(self.features),
            rows(self.next_features),
            rows(self.context, self.context_kept),
            rows(self.next_context, self.next_context_kept),
        )

    def state_dict(self) -> dict[str, object]:
        n = self.size
        state: dict[str, object] = {
            "position": self.position,
            "size": n,
            "obs": self.obs[:n].clone(),
            "next_obs": self.next_obs[:n].clone(),
            "actions": self.actions[:n].clone(),
            "rewards": self.rewards[:n].clone(),
            "terminated": self.terminated[:n].clone(),
        }
        if self.features is not None and self.next_features is not None:
            state["features"] = self.features[:n].clone()
            state["next_features"] = self.next_features[:n].clone()
        if self.context is not None:
            state["context"] = self.context[:n].clone()
        if self.next_context is not None:
            state["next_context"] = self.next_context[:n].clone()
        return state

    def load_state_dict(self, state: dict[str, object]) -> None:
        n = int(state["size"])  # type: ignore[call-overload]
        if n > self.capacity:
            raise ValueError(
                f"checkpoint holds {n} transitions, buffer capacity is {self.capacity}"
            )
        for name in ("obs", "next_obs", "actions", "rewards", "terminated"):
            getattr(self, name)[:n] = state[name]
        if self.features is not None and self.next_features is not None:
            self.features[:n] = state["features"]
            self.next_features[:n] = state["next_features"]
        if self.context is not None:
            kept = state.get("context")
            self.context_kept = isinstance(kept, Tensor) and kept.shape == self.context[:n].shape
            if self.context_kept:
                self.context[:n] = kept
        if self.next_context is not None:
            kept = state.get("next_context")
            shape = self.next_context[:n].shape
            self.next_context_kept = isinstance(kept, Tensor) and kept.shape == shape
            if self.next_context_kept:
                self.next_context[:n] = kept
        self.position = int(state["position"])  # type: ignore[call-overload]
        self.size = n

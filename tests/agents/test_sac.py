"""SAC: the replay buffer, truncation, targets, entropy tuning, learning, determinism, resuming."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit
from torch import Tensor, nn

from fuzzc.agents.buffers import ReplayBuffer
from fuzzc.agents.networks import (
    CNNEncoder,
    Flatten,
    MLPEncoder,
    SquashedGaussianPolicy,
    TwinQCritic,
)
from fuzzc.agents.sac import SAC, SACConfig, adam_step

TINY = {"hidden": (32, 32), "batch_size": 32, "learning_starts": 20}


class Drift(gym.Env):
    """Observation [t / 10]; reward = the action. Terminates at step `end` if `terminate`,
    otherwise runs until a TimeLimit truncates it."""

    observation_space = spaces.Box(0.0, 10.0, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, end: int = 5, terminate: bool = False) -> None:
        self.end, self.terminate, self.t = end, terminate, 0

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        obs = np.array([self.t / 10], np.float32)
        return obs, float(np.asarray(action)[0]), self.terminate and self.t == self.end, False, {}


class Picture(gym.Env):
    """A 24 x 24 grayscale image whose brightness is the target; reward -(action - target)^2."""

    observation_space = spaces.Box(0, 255, (1, 24, 24), np.uint8)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.target = float(self.np_random.uniform(-1, 1))
        return np.full((1, 24, 24), int(127.5 * (self.target + 1)), np.uint8), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, _ = self.reset()
        return obs, -float((np.asarray(action)[0] - self.target) ** 2), False, False, {}


def snapshot(module: nn.Module) -> list[Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def same(a: list[Tensor], b: list[Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


# ---- the replay buffer ------------------------------------------------------------------------
def test_replay_buffer_writes_a_ring_and_samples_only_what_it_holds() -> None:
    buffer = ReplayBuffer(5, (2,), 1, feature_dim=3)
    for start in (0, 3):  # rows 0-2, then 3, 4 and (wrapping) 0
        rows = torch.arange(start, start + 3, dtype=torch.float32)
        buffer.add(
            rows.unsqueeze(1).expand(3, 2),
            rows.unsqueeze(1),
            rows,
            rows.unsqueeze(1).expand(3, 2) + 0.5,
            torch.zeros(3),
            torch.zeros(3, 3),
            torch.ones(3, 3),
        )
    assert buffer.size == 5 and buffer.position == 1
    assert buffer.rewards.tolist() == [5.0, 1.0, 2.0, 3.0, 4.0]
    assert torch.equal(buffer.next_obs[0], torch.tensor([5.5, 5.5]))

    half = ReplayBuffer(10, (2,), 1)
    half.add(
        torch.ones(4, 2), torch.ones(4, 1), torch.arange(4.0), torch.ones(4, 2), torch.zeros(4)
    )
    torch.manual_seed(0)
    batch = half.sample(200)
    assert batch.obs.shape == (200, 2) and batch.actions.shape == (200, 1)
    assert batch.rewards.shape == (200,) and batch.features is None
    assert set(batch.rewards.tolist()) == {0.0, 1.0, 2.0, 3.0}  # never an unwritten row

    restored = ReplayBuffer(10, (2,), 1)
    restored.load_state_dict(half.state_dict())
    assert restored.size == 4 and torch.equal(restored.rewards, half.rewards)


# ---- truncation and exploration ---------------------------------------------------------------
@pytest.mark.parametrize("terminate", [False, True])
def test_truncated_transitions_keep_their_final_observation_and_bootstrap(terminate: bool) -> None:
    def make() -> gym.Env:
        return TimeLimit(Drift(end=5, terminate=terminate), max_episode_steps=5)

    agent = SAC(make, SACConfig(total_steps=100, **TINY))
    with torch.inference_mode():
        for _ in range(7):
            agent.collect()
    buffer = agent.buffer
    # Row 4 is the episode's last step: its next state is the final observation, not the reset.
    assert buffer.next_obs[:7, 0].tolist() == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.1, 0.2])
    assert buffer.obs[5, 0].item() == 0.0
    assert buffer.terminated[:7].tolist() == [0, 0, 0, 0, float(terminate), 0, 0]
    agent.close()


def test_random_actions_before_learning_starts_then_updates() -> None:
    agent = SAC(Drift, SACConfig(total_steps=20, **TINY))  # all 20 steps before learning starts
    policy = snapshot(agent.policy)
    agent.learn()
    actions = agent.buffer.actions[:20, 0]
    assert actions.min() >= -1.0 and actions.max() <= 1.0 and actions.std() > 0.3
    assert same(policy, snapshot(agent.policy))  # no update yet

    later = SAC(Drift, SACConfig(total_steps=30, **TINY))
    later.learn()
    assert not same(policy, snapshot(later.policy))
    later.close()
    agent.close()


def test_a_policy_may_explore_with_its_own_samples_from_the_first_step() -> None:
    class Eager(SquashedGaussianPolicy):
        explores_with_policy = True

    space = Drift.action_space
    policy = Eager(MLPEncoder((1,), (8,), "relu", orthogonal=False), space.low, space.high)
    with torch.no_grad():
        policy.mean.weight.zero_()
        policy.mean.bias.fill_(3.0)  # tanh(3) = 0.995: the policy pushes to the upper bound
        policy.log_std.weight.zero_()
        policy.log_std.bias.fill_(-5.0)
    agent = SAC(Drift, SACConfig(total_steps=10, **TINY), policy=policy)
    agent.learn()
    assert torch.all(agent.buffer.actions[:10] > 0.98)
    agent.close()


# ---- one update: targets, entropy, the critics' gradients --------------------------------------
def test_targets_follow_the_critics_by_polyak_averaging() -> None:
    agent = SAC(Drift, SACConfig(total_steps=100, tau=0.1, **TINY))
    with torch.inference_mode():
        for _ in range(40):
            agent.collect()
    before = snapshot(agent.target)
    assert same(before, snapshot(agent.critic))  # the target starts as a copy
    agent.update()
    after_critic, after_target = snapshot(agent.critic), snapshot(agent.target)
    assert not same(before, after_critic)
    for old, new, target in zip(before, after_critic, after_target, strict=True):
        assert torch.allclose(target, 0.9 * old + 0.1 * new, atol=1e-6)
    assert all(p.requires_grad for p in agent.critic.parameters())  # released after the actor
    agent.close()


def test_a_critic_parameter_held_fixed_stays_fixed() -> None:
    space = Drift.action_space
    critic = TwinQCritic(Flatten((1,)), 1, space.low, space.high, hidden=(8,))
    critic.layers[0].bias.requires_grad_(False)
    agent = SAC(Drift, SACConfig(total_steps=30, **TINY), critic=critic)
    bias = critic.layers[0].bias.detach().clone()
    agent.learn()
    assert not critic.layers[0].bias.requires_grad
    assert torch.equal(critic.layers[0].bias, bias)
    assert not torch.equal(critic.layers[0].weight, agent.target.layers[0].weight)  # it learned
    agent.close()


def test_entropy_tuning_moves_alpha_and_a_fixed_alpha_stays() -> None:
    tuned = SAC(Drift, SACConfig(total_steps=60, **TINY))
    tuned.learn()
    assert tuned.alpha.item() < 1.0  # 40 updates at 3e-4 from alpha = 1
    fixed = SAC(Drift, SACConfig(total_steps=60, autotune=False, alpha=0.3, **TINY))
    fixed.learn()
    assert fixed.alpha.item() == pytest.approx(0.3)
    assert fixed.alpha_optimizer is None
    tuned.close()
    fixed.close()


def test_the_actor_loss_computes_no_gradient_for_the_critics() -> None:
    agent = SAC(Drift, SACConfig(total_steps=100, **TINY))
    with torch.inference_mode():
        for _ in range(40):
            agent.collect()
    seen: list[bool] = []
    hooks = [p.register_hook(lambda g: seen.append(True)) for p in agent.critic.parameters()]
    agent.update()
    for hook in hooks:
        hook.remove()
    # Each critic parameter's gradient is computed once: for the critic loss only.
    assert len(seen) == len(list(agent.critic.parameters()))
    agent.close()


# ---- learning ---------------------------------------------------------------------------------
def test_sac_improves_on_pendulum_in_two_thousand_steps() -> None:
    # Measured at seeds 0-3: -1322 -> -749, -1163 -> -968, -1312 -> -905, -1275 -> -973.
    cfg = SACConfig(
        total_steps=2_000, learning_rate=1e-3, learning_starts=100, hidden=(64, 64),
        batch_size=128, seed=0,
    )  # fmt: skip
    agent = SAC("Pendulum-v1", cfg)
    before = agent.evaluate(10).mean()
    rows: list[dict[str, Any]] = []
    agent.learn(rows.append, report_every=500)
    after = agent.evaluate(10).mean()
    assert before < -1100
    assert after > before + 250
    assert [r["step"] for r in rows] == [500, 1_000, 1_500, 2_000]
    assert rows[-1]["episodes"] == 10  # Pendulum's episodes are 200 steps
    assert rows[-1]["alpha"] < 0.5
    agent.close()


def test_sac_reads_an_image_through_a_cnn() -> None:
    agent = SAC(Picture, SACConfig(total_steps=40, **TINY))
    assert isinstance(agent.policy.encoder, CNNEncoder)
    assert agent.buffer.obs.dtype == torch.uint8 and agent.buffer.obs.shape == (40, 1, 24, 24)
    conv = snapshot(agent.policy.encoder.conv)
    agent.learn()
    assert not same(conv, snapshot(agent.policy.encoder.conv))  # the actor's CNN learned
    agent.close()


def test_named_features_and_their_next_values_reach_the_buffer() -> None:
    names = ("angle", "angular_velocity")
    agent = SAC("fuzzc/DriftPendulum-v0", SACConfig(total_steps=100, **TINY), feature_names=names)
    with torch.inference_mode():
        for _ in range(10):
            agent.collect()
    features, next_features = agent.buffer.features, agent.buffer.next_features
    assert features is not None and next_features is not None
    assert torch.equal(next_features[:9], features[1:10])  # no episode ended in 10 steps
    assert torch.allclose(features[:10, 1], agent.buffer.obs[:10, 2])  # theta_dot
    agent.close()


def test_sac_refuses_discrete_actions() -> None:
    with pytest.raises(ValueError, match="Box"):
        SAC("CartPole-v1", SACConfig(total_steps=10))


# ---- determinism and resuming ------------------------------------------------------------------
SMALL = {**TINY, "total_steps": 240, "learning_starts": 40}


class Interrupted(Exception):
    pass


def test_same_seed_same_run() -> None:
    a, b = (
        SAC("Pendulum-v1", SACConfig(seed=2, **SMALL)),
        SAC("Pendulum-v1", SACConfig(seed=2, **SMALL)),
    )
    a.learn()
    b.learn()
    assert same(snapshot(a.policy), snapshot(b.policy)) and same(
        snapshot(a.target), snapshot(b.target)
    )
    c = SAC("Pendulum-v1", SACConfig(seed=3, **SMALL))
    c.learn()
    assert not same(snapshot(a.policy), snapshot(c.policy))


def test_an_interrupted_run_resumes_to_the_unbroken_runs_result(tmp_path: Path) -> None:
    cfg = SACConfig(seed=4, **SMALL)
    checkpoint = tmp_path / "sac.pt"

    def stop_at_150(row: dict[str, Any]) -> None:
        if row["step"] >= 150:
            raise Interrupted

    broken = SAC("Pendulum-v1", cfg)
    with pytest.raises(Interrupted):
        broken.learn(stop_at_150, checkpoint=checkpoint, checkpoint_every=100, report_every=50)
    broken.close()

    resumed = SAC("Pendulum-v1", cfg).load(checkpoint)
    assert resumed.step == 100 and resumed.buffer.size == 100
    rows_resumed: list[dict[str, Any]] = []
    resumed.learn(rows_resumed.append, checkpoint=checkpoint, checkpoint_every=100, report_every=50)

    unbroken = SAC("Pendulum-v1", cfg)
    rows_unbroken: list[dict[str, Any]] = []
    unbroken.learn(
        rows_unbroken.append,
        checkpoint=tmp_path / "other.pt",
        checkpoint_every=100,
        report_every=50,
    )
    assert same(snapshot(resumed.policy), snapshot(unbroken.policy))
    assert same(snapshot(resumed.target), snapshot(unbroken.target))
    assert resumed.log_alpha.item() == unbroken.log_alpha.item()

    def comparable(rows: list[dict[str, Any]]) -> str:
        return str([{k: v for k, v in r.items() if k != "steps_per_second"} for r in rows])

    assert comparable(rows_resumed) == comparable(rows_unbroken[2:])
    state = torch.load(checkpoint, weights_only=True)
    assert state["algo"] == "sac" and state["step"] == 240
    assert copy.deepcopy(state["buffer"]["size"]) == 240


# ---- the update's fast paths --------------------------------------------------------------------
def test_adam_step_is_torchs_fused_adam_bit_for_bit() -> None:
    torch.manual_seed(3)
    params = [torch.randn(4, 3, requires_grad=True), torch.randn(3, requires_grad=True)]
    frozen = torch.randn(2, requires_grad=True)  # never gets a gradient: Adam skips it
    twins = [p.detach().clone().requires_grad_(True) for p in (*params, frozen)]
    ours = torch.optim.Adam([*params, frozen], lr=1e-2, fused=True)
    theirs = torch.optim.Adam(twins, lr=1e-2, fused=True)
    for step in range(5):
        grads = [torch.randn_like(p) for p in params]
        for p, q, g in zip(params, twins, grads, strict=False):
            p.grad, q.grad = g.clone(), g.clone()
        adam_step(ours)  # the first call finds no state yet and goes through Adam's own step
        theirs.step()
        for p, q in zip((*params, frozen), twins, strict=True):
            assert torch.equal(p, q), step
    assert torch.equal(frozen, twins[2])
    state, twin_state = ours.state_dict()["state"], theirs.state_dict()["state"]
    assert state.keys() == twin_state.keys() == {0, 1}
    for key in state:
        for name in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(state[key][name], twin_state[key][name])


def test_alpha_moves_as_adam_on_the_alpha_losss_autograd_gradient() -> None:
    agent = SAC(Drift, SACConfig(total_steps=60, **TINY, seed=0))
    agent.learn()
    assert agent.alpha_optimizer is not None
    twin = agent.log_alpha.detach().clone().requires_grad_(True)
    reference = torch.optim.Adam([twin], lr=agent.config.learning_rate)
    reference.load_state_dict(copy.deepcopy(agent.alpha_optimizer.state_dict()))
    drawn: list[Tensor] = []
    sample = agent.policy.sample

    def recording(obs: Tensor, features: Tensor | None = None) -> tuple[Tensor, Tensor]:
        action, log_prob = sample(obs, features)
        drawn.append(log_prob.detach().clone())
        return action, log_prob

    agent.policy.sample = recording  # type: ignore[method-assign]
    before = agent.log_alpha.detach().clone()
    with agent.random.active():
        agent.update()
    (-(twin * (drawn[0] + agent.target_entropy)).mean()).backward()
    reference.step()
    assert not torch.equal(agent.log_alpha.detach(), before)  # it moved
    assert torch.allclose(agent.log_alpha.detach(), twin.detach(), rtol=0, atol=1e-7)
    agent.close()

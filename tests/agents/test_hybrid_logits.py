"""Discrete logits biased by advisory rules alone take a short way (`FuzzyLayer.logit_plan`):
the rollout's bias from the rules' floats, the update's from the stored context. Both give
`fuse_logits`' numbers bit for bit."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest
import torch

import fuzzc.agents.envs  # noqa: F401  (registers fuzzc/)
from fuzzc.agents.fusion import FusionConfig, FuzzyLayer
from fuzzc.agents.hybrid import FusedPolicy
from fuzzc.agents.networks import CategoricalPolicy, MLPEncoder
from fuzzc.agents.ppo import PPO, PPOConfig
from fuzzc.api import load_system

from .test_fusion import random_features

RULES = Path(__file__).resolve().parents[2] / "rules"
ENV = "fuzzc/DriftCartPole-v0"


def cartpole_policy(
    config: FusionConfig, learn_fuzzy: bool = False, residual: bool = False
) -> FusedPolicy:
    env = gym.make(ENV)
    layer = FuzzyLayer.build(load_system(RULES / "control.fz"), ENV, env.action_space, config)
    actor = CategoricalPolicy(MLPEncoder((4,), (8,)), 2)
    policy = FusedPolicy(actor, layer, learn_fuzzy=learn_fuzzy, residual=residual)
    if not residual:
        torch.nn.init.normal_(actor.logits.weight)  # logits the rules do move
    return policy


def the_long_way(policy: FusedPolicy, obs: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    layer = policy.layer
    kept, layer._fast = layer._fast, []  # the module itself, as without any shortcut
    try:
        advice = layer.advise(x)
        return layer.fuse_logits(policy.actor(obs), advice).logits
    finally:
        layer._fast = kept


@pytest.mark.parametrize(
    "config",
    [
        FusionConfig(),
        FusionConfig(sharpness=3.3),
        FusionConfig(weight=0.7, weight_schedule="linear", weight_final=0.1),
    ],
)
def test_rollout_logits_are_fuse_logits_bit_for_bit(config: FusionConfig) -> None:
    policy = cartpole_policy(config)
    layer = policy.layer
    assert layer.logit_plan is not None and policy.context_width == 3
    layer.set_progress(0.37)  # lambda 0.478 on the linear schedule (1.0 on the others)
    for seed in range(12):
        n = 1 + seed % 6
        x = random_features(layer.system, n, seed)
        x[0] = x[0] * 3  # past the universe on some inputs: clamped alike
        obs = torch.randn(n, 4, generator=torch.Generator().manual_seed(seed))
        with torch.inference_mode():
            assert layer.logit_rows(x) is not None  # the short way takes these rows
            fused = policy.distribution(obs, x)
            context = policy.context(obs, x)
            expected = the_long_way(policy, obs, x)
            outputs = layer.advise(x).outputs
        assert torch.equal(fused.logits, expected)
        assert outputs is not None
        assert torch.equal(context[:, :1], outputs)
        assert torch.equal(context[:, 1:], layer.logit_bias(outputs))
        assert bool((context[:, 1:] < -1e-3).any())  # the bias does act on these rows


def test_the_update_adds_the_stored_bias_bit_for_bit() -> None:
    policy = cartpole_policy(FusionConfig(weight=0.6, weight_schedule="linear"))
    layer = policy.layer
    layer.set_progress(0.5)
    x = random_features(layer.system, 64, seed=5)
    obs = torch.randn(64, 4, generator=torch.Generator().manual_seed(5))
    with torch.inference_mode():
        context = torch.cat([policy.context(obs[i : i + 4], x[i : i + 4]) for i in range(0, 64, 4)])
    with torch.no_grad():  # the update's way before the bias was stored: from the outputs
        advice = layer.advise(x, outputs=context[:, :1], conditions=False)
        expected = layer.fuse_logits(policy.actor(obs), advice).logits
    updated = policy.distribution(obs, x, context=context.clone())
    assert updated.logits.requires_grad  # through the actor
    assert torch.equal(updated.logits.detach(), expected)
    torch.testing.assert_close(expected, the_long_way(policy, obs, x))  # 64 rows: stacked


def test_rules_that_learn_are_run_again_in_the_update() -> None:
    policy = cartpole_policy(FusionConfig(), learn_fuzzy=True)
    layer = policy.layer
    assert layer.learns()
    x = random_features(layer.system, 8, seed=1)
    obs = torch.randn(8, 4)
    stale = torch.zeros((8, policy.context_width))  # outputs of earlier values: not read
    logits = policy.distribution(obs, x, context=stale).logits
    assert logits.requires_grad
    with torch.no_grad():
        expected = layer.fuse_logits(policy.actor(obs), layer.advise(x)).logits
    torch.testing.assert_close(logits.detach(), expected, rtol=1e-6, atol=1e-6)
    logits.sum().backward()
    assert any(p.grad is not None for p in layer.fuzzy_parameters())


def test_ppo_stores_the_bias_and_its_first_ratio_is_one() -> None:
    # The warm start (a zero head) held by a critic warm-up: the update's log-probs are the
    # rollout's to the bit, so PPO's first ratio is exactly 1.
    policy = cartpole_policy(FusionConfig(), residual=True)
    policy.warmup(True)
    agent = PPO(
        ENV,
        PPOConfig(total_steps=64, n_envs=2, n_steps=32, n_epochs=1, minibatch_size=64),
        policy=policy,
        feature_names=policy.layer.binding.features,
    )
    with agent.random.active(), torch.inference_mode():
        agent.collect()
    buf = agent.buffer
    assert buf.context is not None and buf.context.shape == (32, 2, 3)
    data = buf.flat()
    dist = policy.distribution(data["obs"], data["features"], context=data["context"])
    assert torch.equal(dist.log_prob(data["actions"]).detach(), data["log_probs"])

"""Encoders, policies and critics: shapes, the distributions they define, the log-prob maths."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from torch.distributions import Categorical, Normal, TransformedDistribution
from torch.distributions.transforms import AffineTransform, TanhTransform

from fuzzc.agents.networks import (
    CategoricalPolicy,
    CNNEncoder,
    EnsembleLinear,
    GaussianPolicy,
    GumbelCategorical,
    MLPEncoder,
    SquashedGaussianPolicy,
    TwinQCritic,
    ValueCritic,
    make_encoder,
    squash_log_prob,
)


class PixelCartPole(gym.ObservationWrapper):
    """CartPole-v1 observed through its rendered frame, downsampled 10x (40 x 60 x 3 uint8)."""

    def __init__(self) -> None:
        super().__init__(gym.make("CartPole-v1", render_mode="rgb_array"))
        self.observation_space = spaces.Box(0, 255, (40, 60, 3), np.uint8)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(self.env.render()[::10, ::10])


def test_mlp_encoder_flattens_and_reports_its_width() -> None:
    encoder = MLPEncoder((2, 3), hidden=(16, 8))
    out = encoder(torch.randn(5, 2, 3))
    assert out.shape == (5, 8) and encoder.out_dim == 8
    assert torch.all(out.abs() <= 1.0)  # tanh


def test_make_encoder_picks_a_cnn_for_images_and_an_mlp_otherwise() -> None:
    assert isinstance(make_encoder(spaces.Box(-1, 1, (4,))), MLPEncoder)
    assert isinstance(make_encoder(spaces.Box(0, 255, (4, 64, 32), np.uint8)), CNNEncoder)
    with pytest.raises(ValueError, match="Box"):
        make_encoder(spaces.Discrete(3))


def test_cnn_encoder_reads_a_rendered_frame() -> None:
    env = PixelCartPole()
    frame, _ = env.reset(seed=0)
    assert frame.shape == (40, 60, 3) and frame.dtype == np.uint8 and frame.std() > 0
    encoder = make_encoder(env.observation_space, hidden=(32,))
    assert isinstance(encoder, CNNEncoder) and encoder.channels_last
    frames = torch.from_numpy(np.stack([frame, env.step(1)[0]]))
    out = encoder(frames)
    assert out.shape == (2, 32) and torch.isfinite(out).all()
    # Scaling: uint8 pixels and the same pixels as floats in [0, 1] give the same features.
    assert torch.allclose(encoder(frames.float() / 255.0), out, atol=1e-6)
    env.close()


def test_cnn_encoder_channels_first_and_gradients_reach_the_convolutions() -> None:
    encoder = CNNEncoder((4, 64, 32), out_dim=16)  # highway-env's stacked grayscale layout
    assert not encoder.channels_last
    out = encoder(torch.randint(0, 256, (3, 4, 64, 32), dtype=torch.uint8))
    out.sum().backward()
    first = encoder.conv[0]
    assert out.shape == (3, 16) and first.weight.grad is not None
    assert first.weight.grad.abs().sum() > 0


def test_gumbel_categorical_samples_with_the_distributions_probabilities() -> None:
    torch.manual_seed(0)
    policy = CategoricalPolicy(MLPEncoder((1,), hidden=()), 3)
    with torch.no_grad():
        policy.logits.weight.zero_()
        policy.logits.bias.copy_(torch.log(torch.tensor([0.2, 0.5, 0.3])))
    dist = policy.distribution(torch.zeros(40_000, 1))
    counts = torch.bincount(dist.sample(), minlength=3).double() / 40_000
    # Three standard errors of a proportion near 0.5 at n = 40,000 is 0.0075.
    assert torch.allclose(counts, torch.tensor([0.2, 0.5, 0.3], dtype=torch.float64), atol=0.0075)
    assert torch.allclose(dist.log_prob(torch.tensor([1])), torch.tensor(math.log(0.5)))
    assert torch.equal(dist.mode[:2], torch.tensor([1, 1]))


def test_gumbel_categorical_is_torchs_categorical() -> None:
    logits = torch.randn(5, 4) * 3
    ours, torchs = GumbelCategorical(logits), Categorical(logits=logits)
    action = torch.tensor([0, 3, 1, 2, 3])
    assert ours.batch_shape == torchs.batch_shape and ours.event_shape == torchs.event_shape
    assert torch.allclose(ours.logits, torchs.logits, atol=1e-6)
    assert torch.allclose(ours.probs, torchs.probs, atol=1e-6)
    assert torch.allclose(ours.log_prob(action), torchs.log_prob(action), atol=1e-6)
    assert torch.allclose(ours.entropy(), torchs.entropy(), atol=1e-6)
    assert torch.equal(ours.mode, torchs.mode)
    # Shapes other than one action per row take torch's own broadcasting path.
    grid = torch.tensor([[0], [1]]).expand(2, 5)
    assert torch.allclose(ours.log_prob(grid), torchs.log_prob(grid), atol=1e-6)
    assert ours.sample((3,)).shape == (3, 5)


def test_gaussian_policy_has_state_independent_spread_and_summed_log_prob() -> None:
    policy = GaussianPolicy(MLPEncoder((3,)), action_dim=2, log_std_init=-0.5)
    obs = torch.randn(4, 3)
    dist = policy.distribution(obs)
    assert torch.allclose(dist.stddev, torch.full((4, 2), math.exp(-0.5)))
    action = dist.sample()
    by_hand = Normal(policy(obs), math.exp(-0.5)).log_prob(action).sum(-1)
    assert dist.log_prob(action).shape == (4,)
    assert torch.allclose(dist.log_prob(action), by_hand)
    assert torch.equal(dist.mode, policy(obs))


def test_squash_log_prob_matches_torchs_transformed_distribution() -> None:
    torch.manual_seed(1)
    mean, log_std = torch.randn(64, 3), torch.randn(64, 3) * 0.5
    scale, bias = torch.tensor([2.0, 0.5, 1.0]), torch.tensor([0.0, 1.0, -3.0])
    noise = torch.randn(64, 3)
    pre_tanh = mean + log_std.exp() * noise
    action = bias + scale * torch.tanh(pre_tanh)
    ours = squash_log_prob(noise, pre_tanh, log_std, scale.log())
    reference = TransformedDistribution(
        Normal(mean, log_std.exp()), [TanhTransform(), AffineTransform(bias, scale)]
    )
    expected = reference.log_prob(action).sum(-1)
    # The reference inverts tanh numerically (atanh of the action), so compare where that is
    # well conditioned.
    inside = (torch.tanh(pre_tanh).abs() < 0.99).all(-1)
    assert inside.sum() > 40
    assert torch.allclose(ours[inside], expected[inside], atol=1e-4)


def test_squash_log_prob_integrates_to_the_probability_of_an_interval() -> None:
    """A numeric check of the density itself: the probability that the squashed action lands in
    [x, x + h] (from the Gaussian's CDF) divided by h matches exp(log_prob) at the midpoint."""
    mean, std, scale, bias = 0.3, 0.8, 2.0, 0.5
    gaussian = Normal(torch.tensor(mean, dtype=torch.float64), torch.tensor(std))
    for x in (-1.2, 0.0, 0.9, 2.3):
        h = 1e-4

        def u(a: float) -> torch.Tensor:
            return torch.atanh(torch.tensor((a - bias) / scale, dtype=torch.float64))

        probability = gaussian.cdf(u(x + h)) - gaussian.cdf(u(x))
        mid = u(x + h / 2)
        noise = (mid - mean) / std
        log_prob = squash_log_prob(
            noise.reshape(1, 1),
            mid.reshape(1, 1),
            torch.tensor([[math.log(std)]], dtype=torch.float64),
            torch.tensor([math.log(scale)], dtype=torch.float64),
        )
        assert math.isclose(float(probability) / h, float(log_prob.exp()), rel_tol=1e-5)


def test_squashed_policy_samples_inside_the_bounds_with_gradients() -> None:
    low, high = np.array([-2.0, 0.0], np.float32), np.array([2.0, 1.0], np.float32)
    policy = SquashedGaussianPolicy(MLPEncoder((3,), activation="relu"), low, high)
    obs = torch.randn(256, 3)
    action, log_prob = policy.sample(obs)
    assert action.shape == (256, 2) and log_prob.shape == (256,)
    assert torch.all(action >= torch.from_numpy(low)) and torch.all(
        action <= torch.from_numpy(high)
    )
    (action.sum() + log_prob.sum()).backward()
    assert policy.mean.weight.grad is not None and policy.log_std.weight.grad is not None
    deterministic = policy.deterministic(obs)
    mean, _ = policy(obs)
    assert torch.allclose(
        deterministic, torch.tensor([0.0, 0.5]) + torch.tensor([2.0, 0.5]) * mean.tanh()
    )


def test_ensemble_linear_is_independent_linear_layers() -> None:
    layer = EnsembleLinear(2, 3, 4)
    x = torch.randn(5, 3)
    out = layer(x)
    for member in range(2):
        expected = x @ layer.weight[member] + layer.bias[member]
        assert torch.allclose(out[member], expected, atol=1e-6)
    assert layer.weight.abs().max() <= 1 / math.sqrt(3)  # nn.Linear's uniform bound


def test_twin_q_critic_members_are_separate_networks() -> None:
    low, high = np.array([-2.0], np.float32), np.array([2.0], np.float32)
    critic = TwinQCritic(torch.nn.Identity(), 3, low, high, hidden=(8, 8))
    obs, action = torch.randn(6, 3), torch.rand(6, 1) * 4 - 2
    q = critic(obs, action)
    assert q.shape == (2, 6) and not torch.allclose(q[0], q[1])
    q[0].sum().backward()  # member 0's loss moves only member 0's weights
    for layer in critic.layers:
        assert layer.weight.grad[0].abs().sum() > 0
        assert layer.weight.grad[1].abs().sum() == 0


def test_value_critic_returns_one_value_per_row() -> None:
    critic = ValueCritic(MLPEncoder((4,)))
    assert critic(torch.randn(7, 4)).shape == (7,)

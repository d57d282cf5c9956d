"""The hand-written fast paths of the networks give what autograd's reference gives."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from torch import Tensor

from fuzzc.agents.networks import EnsembleLinear, MLPEncoder, TwinQCritic


def reference(x: Tensor, weight: Tensor, bias: Tensor) -> Tensor:
    """The ensemble as one batched product, the layer's former arithmetic."""
    if x.dim() == 2:
        x = x.unsqueeze(0).expand(weight.shape[0], -1, -1)
    return torch.baddbmm(bias, x, weight)


@pytest.mark.parametrize("shared", [True, False])
def test_ensemble_linear_values_and_gradients_match_the_batched_product(shared: bool) -> None:
    torch.manual_seed(0)
    layer = EnsembleLinear(2, 5, 7)
    x = torch.randn(9, 5) if shared else torch.randn(2, 9, 5)
    x.requires_grad_(True)
    upstream = torch.randn(2, 9, 7)
    out = layer(x)
    (out * upstream).sum().backward()
    grads = (x.grad, layer.weight.grad, layer.bias.grad)

    x_ref = x.detach().clone().requires_grad_(True)
    weight = layer.weight.detach().clone().requires_grad_(True)
    bias = layer.bias.detach().clone().requires_grad_(True)
    out_ref = reference(x_ref, weight, bias)
    (out_ref * upstream).sum().backward()
    assert out.shape == (2, 9, 7)
    assert torch.allclose(out, out_ref, atol=1e-6)
    for got, want in zip(grads, (x_ref.grad, weight.grad, bias.grad), strict=True):
        assert got is not None and got.shape == want.shape
        assert torch.allclose(got, want, atol=1e-5)


def test_ensemble_linear_held_constant_gives_the_input_gradient_only() -> None:
    torch.manual_seed(1)
    layer = EnsembleLinear(2, 4, 3).requires_grad_(False)
    x = torch.randn(6, 4, requires_grad=True)
    layer(x).square().sum().backward()
    assert layer.weight.grad is None and layer.bias.grad is None
    x_ref = x.detach().clone().requires_grad_(True)
    reference(x_ref, layer.weight, layer.bias).square().sum().backward()
    assert torch.allclose(x.grad, x_ref.grad, atol=1e-5)


def test_ensemble_linear_runs_without_a_graph() -> None:
    layer = EnsembleLinear(3, 2, 2)
    x = torch.randn(4, 2)
    with torch.no_grad():
        out = layer(x)
    with torch.inference_mode():
        inference = layer(x)
    assert not out.requires_grad and torch.equal(out, inference)
    assert torch.allclose(out, reference(x, layer.weight, layer.bias), atol=1e-6)


@pytest.mark.parametrize("activation", ["relu", "tanh", "elu"])
def test_mlp_encoder_in_place_activations_change_no_value_or_gradient(activation: str) -> None:
    torch.manual_seed(2)
    encoder = MLPEncoder((3,), (8, 8), activation)
    functions = {"relu": torch.relu, "tanh": torch.tanh, "elu": torch.nn.functional.elu}
    obs = torch.randn(5, 3, requires_grad=True)
    out = encoder(obs)
    out.sum().backward()
    got = [obs.grad] + [p.grad for p in encoder.parameters()]

    encoder.zero_grad()
    obs_ref = obs.detach().clone().requires_grad_(True)
    x = obs_ref
    for layer in encoder.layers:
        x = functions[activation](layer(x))
    x.sum().backward()
    want = [obs_ref.grad] + [p.grad for p in encoder.parameters()]
    assert torch.equal(out, x)
    for g, w in zip(got, want, strict=True):
        assert g is not None and torch.equal(g, w)


def chained(critic: TwinQCritic, obs: Tensor, action: Tensor, activation: str) -> Tensor:
    """The twin critic layer by layer through autograd, the batched product per layer."""
    functions = {"relu": torch.relu, "tanh": torch.tanh, "elu": torch.nn.functional.elu}
    x = torch.cat([obs, (action - critic.action_bias) / critic.action_scale], dim=-1)
    for layer in critic.layers[:-1]:
        x = functions[activation](reference(x, layer.weight, layer.bias))
    last = critic.layers[-1]
    return reference(x, last.weight, last.bias).squeeze(-1)


@pytest.mark.parametrize("activation", ["relu", "tanh", "elu"])
@pytest.mark.parametrize("frozen", [False, True])
def test_twin_q_critic_values_and_gradients_match_autograd_layer_by_layer(
    activation: str, frozen: bool
) -> None:
    torch.manual_seed(4)
    low, high = np.array([-2.0, 0.0], np.float32), np.array([2.0, 1.0], np.float32)
    critic = TwinQCritic(torch.nn.Identity(), 3, low, high, (6, 5), activation)
    critic.requires_grad_(not frozen)
    obs = torch.randn(7, 3)
    action = torch.rand(7, 2) * torch.tensor([4.0, 1.0]) + torch.tensor([-2.0, 0.0])
    action.requires_grad_(True)
    upstream = torch.randn(2, 7)
    q = critic(obs, action)
    (q * upstream).sum().backward()
    got = [action.grad] + [p.grad for p in critic.parameters()]

    twin = copy.deepcopy(critic)
    for p in twin.parameters():
        p.grad = None
    action_ref = action.detach().clone().requires_grad_(True)
    q_ref = chained(twin, obs, action_ref, activation)
    (q_ref * upstream).sum().backward()
    want = [action_ref.grad] + [p.grad for p in twin.parameters()]
    assert q.shape == (2, 7) and torch.allclose(q, q_ref, atol=1e-6)
    for g, w in zip(got, want, strict=True):
        if frozen and w is None:
            assert g is None
            continue
        assert g is not None and torch.allclose(g, w, atol=1e-5)
    assert (got[1] is None) == frozen


def test_twin_q_critic_trains_its_own_encoder_through_the_input_gradient() -> None:
    torch.manual_seed(5)
    encoder = MLPEncoder((3,), (4,), "relu", orthogonal=False)
    low, high = np.array([-1.0], np.float32), np.array([1.0], np.float32)
    critic = TwinQCritic(encoder, encoder.out_dim, low, high, (6,))
    critic(torch.randn(5, 3), torch.rand(5, 1)).sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder.parameters())

"""The networks PPO and SAC are built from: observation encoders, policies and critics.

Encoders turn a batch of observations into a flat vector of `out_dim` numbers:
    MLPEncoder   any non-image Box (flattened), hidden layers of the given sizes
    CNNEncoder   an image Box of rank 3, channels first (C, H, W) or last (H, W, C); uint8
                 pixels are scaled to [0, 1]
    make_encoder(space, hidden, activation) picks one: rank-3 Box -> CNN, otherwise MLP.

Policies, each an `nn.Module` whose `forward` returns the head's raw proposal (what a fusion
layer combines with the fuzzy output) and which builds the distribution of the action from it:
    CategoricalPolicy       PPO, Discrete actions: forward -> logits
    GaussianPolicy          PPO, Box actions: forward -> mean; `log_std` a state-independent
                            parameter
    SquashedGaussianPolicy  SAC, Box actions: forward -> (mean, log_std) before the tanh;
                            `sample` -> (action in the space's units, log-prob)
The interfaces the learners call (`distribution`, `sample`, `deterministic`) are documented in
ppo.py and sac.py; every method takes `(obs, features)`, features being None unless the learner
was given feature names.

Critics: ValueCritic (PPO, V(s)) and TwinQCritic (SAC, two Q(s, a) networks held as one
ensemble: one weight tensor per layer, one call per layer, a matrix product per member).

Initialisation follows the implementations compared against: orthogonal weights for PPO
(gain sqrt(2) in hidden layers, 0.01 on the policy head, 1 on the value head), PyTorch's default
uniform initialisation for SAC.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from torch import Tensor, nn
from torch.distributions import Categorical, Distribution, Independent, Normal

ACTIVATIONS: dict[str, Callable[[Tensor], Tensor]] = {
    "tanh": torch.tanh,
    "relu": torch.relu,
    "elu": nn.functional.elu,
}
# The same functions, writing over their input: where the input is a layer's fresh output that
# nothing else holds (its backward needs only the layer's input and weights, and these two
# activations' backward needs only their own output), the copy is saved: one pass over memory
# less per layer, bit for bit the same values and gradients. (ELU's in-place backward works
# from its output and differs in the last bits from ELU's own: it stays as it is.)
INPLACE_ACTIVATIONS: dict[str, Callable[[Tensor], Tensor]] = {
    "tanh": torch.tanh_,
    "relu": torch.relu_,
    "elu": nn.functional.elu,
}
LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


def activation_function(name: str, inplace: bool = False) -> Callable[[Tensor], Tensor]:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; expected one of {', '.join(ACTIVATIONS)}")
    return INPLACE_ACTIVATIONS[name] if inplace else ACTIVATIONS[name]


def orthogonal_(layer: nn.Linear | nn.Conv2d, gain: float) -> nn.Linear | nn.Conv2d:
    nn.init.orthogonal_(layer.weight, gain)
    if layer.bias is not None:
        nn.init.zeros_(layer.bias)
    return layer


class MLPEncoder(nn.Module):
    """Flattened observation -> hidden layers; `out_dim` is the last hidden size.

    The forward pass calls the linear and activation functions directly rather than through
    nn.Sequential: on the small batches of a rollout step, module-call overhead is a large
    share of the cost.
    """

    def __init__(
        self,
        in_shape: Sequence[int],
        hidden: Sequence[int] = (64, 64),
        activation: str = "tanh",
        orthogonal: bool = True,
    ) -> None:
        super().__init__()
        self.in_shape = tuple(int(n) for n in in_shape)
        size = int(np.prod(self.in_shape)) if self.in_shape else 1
        self.activation = activation_function(activation, inplace=True)
        layers = []
        for width in hidden:
            linear = nn.Linear(size, width)
            layers.append(orthogonal_(linear, math.sqrt(2)) if orthogonal else linear)
            size = width
        self.layers = nn.ModuleList(layers)
        self.out_dim = size

    def forward(self, obs: Tensor) -> Tensor:
        x = obs.reshape(obs.shape[0], -1) if obs.dim() != 2 else obs
        x = x.float() if x.dtype != torch.float32 else x
        for layer in self.layers:
            x = self.activation(nn.functional.linear(x, layer.weight, layer.bias))
        return x


class CNNEncoder(nn.Module):
    """A small convolutional encoder for image observations (Nature-DQN shaped, narrower).

    Three convolutions (kernel 8/4/3, stride 4/2/1, or stride 2/1/1 for images under 64 pixels
    a side) with ReLU, then one linear layer to `out_dim`. uint8 input is scaled by 1/255.
    """

    def __init__(
        self,
        in_shape: Sequence[int],
        out_dim: int = 256,
        channels: Sequence[int] = (16, 32, 32),
        channels_last: bool | None = None,
    ) -> None:
        super().__init__()
        shape = tuple(int(n) for n in in_shape)
        if len(shape) != 3:
            raise ValueError(f"CNNEncoder needs a rank-3 image shape, got {shape}")
        # Frames rendered by Gymnasium are (H, W, C) with C in 1..4; stacked grayscale frames
        # (highway-env) are (C, H, W). Guess from where the small axis is unless told.
        if channels_last is None:
            channels_last = shape[-1] <= 4 < shape[0]
        self.channels_last = channels_last
        c, h, w = (shape[2], shape[0], shape[1]) if channels_last else shape
        strides = (4, 2, 1) if min(h, w) >= 64 else (2, 1, 1)
        layers: list[nn.Module] = []
        for kernel, stride, width in zip((8, 4, 3), strides, channels, strict=True):
            layers += [orthogonal_(nn.Conv2d(c, width, kernel, stride), math.sqrt(2)), nn.ReLU()]
            c = width
        self.conv = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            flat = self.conv(torch.zeros(1, shape[2] if channels_last else shape[0], h, w))
        self.head = nn.Sequential(
            orthogonal_(nn.Linear(flat.shape[1], out_dim), math.sqrt(2)), nn.ReLU()
        )
        self.in_shape = shape
        self.out_dim = out_dim

    def forward(self, obs: Tensor) -> Tensor:
        x = obs.float() / 255.0 if obs.dtype == torch.uint8 else obs.float()
        if self.channels_last:
            x = x.permute(0, 3, 1, 2)
        return self.head(self.conv(x))


def is_image(space: spaces.Space) -> bool:
    return isinstance(space, spaces.Box) and len(space.shape) == 3


def make_encoder(
    space: spaces.Space,
    hidden: Sequence[int] = (64, 64),
    activation: str = "tanh",
    orthogonal: bool = True,
) -> MLPEncoder | CNNEncoder:
    """A CNN (then `hidden` as its output width) for rank-3 images, otherwise an MLP."""
    if not isinstance(space, spaces.Box):
        raise ValueError(f"observations must be a Box space, got {space}")
    if is_image(space):
        return CNNEncoder(space.shape, out_dim=hidden[-1] if hidden else 256)
    return MLPEncoder(space.shape, hidden, activation, orthogonal)


class GumbelCategorical(Categorical):
    """torch's Categorical from logits, built and sampled with fewer kernels.

    Normalisation is one `log_softmax` (torch's constructor subtracts a `logsumexp`, a composite
    of five kernels: 17 against 1 microseconds on a rollout step's batch); sampling is the
    Gumbel-max trick, argmax(logits + Gumbel noise), instead of `torch.multinomial`; `log_prob`
    of one action per row is one gather. The distribution is the same (tests compare it with
    torch's Categorical). Arguments are not validated.
    """

    def __init__(self, logits: Tensor) -> None:
        # What Categorical.__init__ sets, with the cheaper normalisation.
        self.logits = torch.log_softmax(logits, dim=-1)
        self._param = self.logits
        self._num_events = self.logits.shape[-1]
        Distribution.__init__(self, self.logits.shape[:-1], validate_args=False)

    def sample(self, sample_shape: torch.Size | tuple[int, ...] = ()) -> Tensor:
        if sample_shape:
            return super().sample(sample_shape)
        uniform = torch.rand_like(self.logits)
        # -log(-log(0)) is -inf: a zero draw never picks its category, the correct limit.
        return (self.logits - (-uniform.log()).log()).argmax(-1)

    def log_prob(self, value: Tensor) -> Tensor:
        if value.shape != self.batch_shape:
            return super().log_prob(value)
        return self.logits.gather(-1, value.long().unsqueeze(-1)).squeeze(-1)


class CategoricalPolicy(nn.Module):
    """Discrete actions: encoder -> logits -> Categorical."""

    def __init__(self, encoder: nn.Module, n_actions: int) -> None:
        super().__init__()
        self.encoder = encoder
        self.logits = orthogonal_(nn.Linear(encoder.out_dim, n_actions), 0.01)

    def forward(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        return self.logits(self.encoder(obs))

    def distribution(self, obs: Tensor, features: Tensor | None = None) -> Distribution:
        return GumbelCategorical(self(obs, features))


class GaussianPolicy(nn.Module):
    """Box actions: encoder -> mean; a state-independent log standard deviation per dimension.

    The distribution is over the unclipped action; the learner clips into the space's bounds
    only what it sends to the environment.
    """

    def __init__(self, encoder: nn.Module, action_dim: int, log_std_init: float = 0.0) -> None:
        super().__init__()
        self.encoder = encoder
        self.mean = orthogonal_(nn.Linear(encoder.out_dim, action_dim), 0.01)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(log_std_init)))

    def forward(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        return self.mean(self.encoder(obs))

    def distribution(self, obs: Tensor, features: Tensor | None = None) -> Distribution:
        mean = self(obs, features)
        std = self.log_std.exp().expand_as(mean)
        return Independent(Normal(mean, std, validate_args=False), 1, validate_args=False)


def squash_log_prob(noise: Tensor, pre_tanh: Tensor, log_std: Tensor, log_scale: Tensor) -> Tensor:
    """Log-density of `scale * tanh(u) + bias` where u = mean + exp(log_std) * noise.

    The Gaussian part uses the noise directly ((u - mean) / std == noise); the tanh Jacobian
    log(1 - tanh(u)^2) is written as 2 * (log 2 - u - softplus(-2u)), exact and finite for
    any u, where the usual log(1 - tanh(u)^2 + 1e-6) is biased near the bounds.
    """
    gaussian = -0.5 * noise.square() - log_std - LOG_SQRT_2PI
    jacobian = 2.0 * (math.log(2.0) - pre_tanh - nn.functional.softplus(-2.0 * pre_tanh))
    return (gaussian - jacobian - log_scale).sum(-1)


class SquashedGaussianPolicy(nn.Module):
    """SAC's actor: a Gaussian squashed by tanh, then scaled into the Box's bounds.

    `sample` draws by reparameterisation (gradients reach the network) and returns the action
    in the space's units with its log-density, Jacobian of the tanh and of the scaling included.
    """

    def __init__(
        self,
        encoder: nn.Module,
        low: np.ndarray,
        high: np.ndarray,
        log_std_bounds: tuple[float, float] = (-20.0, 2.0),
    ) -> None:
        super().__init__()
        action_dim = int(np.prod(np.shape(low)))
        self.encoder = encoder
        self.mean = nn.Linear(encoder.out_dim, action_dim)
        self.log_std = nn.Linear(encoder.out_dim, action_dim)
        low_t = torch.as_tensor(np.asarray(low, dtype=np.float32)).reshape(-1)
        high_t = torch.as_tensor(np.asarray(high, dtype=np.float32)).reshape(-1)
        self.register_buffer("action_scale", (high_t - low_t) / 2.0)
        self.register_buffer("action_bias", (high_t + low_t) / 2.0)
        self.register_buffer("log_scale", torch.log((high_t - low_t) / 2.0))
        self.log_std_bounds = (float(log_std_bounds[0]), float(log_std_bounds[1]))

    def forward(self, obs: Tensor, features: Tensor | None = None) -> tuple[Tensor, Tensor]:
        hidden = self.encoder(obs)
        log_std = self.log_std(hidden).clamp(*self.log_std_bounds)
        return self.mean(hidden), log_std

    def sample(self, obs: Tensor, features: Tensor | None = None) -> tuple[Tensor, Tensor]:
        mean, log_std = self(obs, features)
        noise = torch.randn_like(mean)
        pre_tanh = mean + log_std.exp() * noise
        action = self.action_bias + self.action_scale * torch.tanh(pre_tanh)
        return action, squash_log_prob(noise, pre_tanh, log_std, self.log_scale)

    def deterministic(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        mean, _ = self(obs, features)
        return self.action_bias + self.action_scale * torch.tanh(mean)


class ValueCritic(nn.Module):
    """V(s): encoder -> one linear unit; returns shape (N,)."""

    def __init__(self, encoder: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.head = orthogonal_(nn.Linear(encoder.out_dim, 1), 1.0)

    def forward(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        return self.head(self.encoder(obs)).squeeze(-1)


def _activation_backward_(grad: Tensor, output: Tensor, activation: str) -> Tensor:
    """grad times the activation's derivative, from its output, written over grad: the kernels
    autograd's own backward runs (ReLU's and tanh's bit for bit), without a new tensor."""
    aten = torch.ops.aten
    if activation == "relu":
        return aten.threshold_backward.grad_input(grad, output, 0.0, grad_input=grad)
    if activation == "tanh":
        return aten.tanh_backward.grad_input(grad, output, grad_input=grad)
    return aten.elu_backward.grad_input(grad, 1.0, 1.0, 1.0, True, output, grad_input=grad)


class _EnsembleMLP(torch.autograd.Function):
    """A whole ensemble MLP (hidden layers with an activation, then a linear output layer) as
    one autograd node, member after member: y[k] = x[k] @ weight[k] + bias[k] per layer.

    One `torch.baddbmm` per layer computes the same, but on this CPU's MKL its batched product
    (and the `bmm`s of its backward) took 1.4 to 1.8 times as long as the members' separate
    products, and its bias goes through an expanded copy first. Here each member runs all its
    layers before the next starts (its weights and activations stay in cache between layers),
    the backward multiplies the gradients by the activation's derivative in place (autograd's
    `threshold_backward` writes a new tensor per layer), and there is one graph node per pass
    instead of one per layer and activation. Only the gradients asked for are computed (none
    for weights held constant; none for an input that needs none).
    """

    @staticmethod
    def forward(ctx: Any, x: Tensor, activation: str, *params: Tensor) -> Tensor:
        weights, biases = params[0::2], params[1::2]
        act = INPLACE_ACTIVATIONS[activation]
        members = weights[0].shape[0]
        shared = x.dim() == 2
        out = x.new_empty(members, x.shape[-2], weights[-1].shape[2])
        inputs = []  # inputs[k][layer]: member k's input to that layer
        for k in range(members):
            h = x if shared else x[k]
            seen = [h]
            for weight, bias in zip(weights[:-1], biases[:-1], strict=True):
                h = act(torch.addmm(bias[k], h, weight[k]))
                seen.append(h)
            torch.addmm(biases[-1][k], h, weights[-1][k], out=out[k])
            inputs.append(seen)
        ctx.save_for_backward(x, *weights)
        ctx.inputs = inputs
        ctx.activation = activation
        return out

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor | None, ...]:
        x, *weights = ctx.saved_tensors
        needs = ctx.needs_input_grad
        need_x = needs[0]
        members = weights[0].shape[0]
        shared = x.dim() == 2
        grad_weights = [
            torch.empty_like(w) if needs[2 + 2 * i] else None for i, w in enumerate(weights)
        ]
        grad_biases = [
            w.new_empty(members, 1, w.shape[2]) if needs[3 + 2 * i] else None
            for i, w in enumerate(weights)
        ]
        grad_x = None if shared or not need_x else x.new_empty(x.shape)
        for k in range(members):
            g = grad[k]
            seen = ctx.inputs[k]
            for i in range(len(weights) - 1, -1, -1):
                h = seen[i]
                grad_weight, grad_bias = grad_weights[i], grad_biases[i]
                if grad_weight is not None:
                    torch.mm(h.t(), g, out=grad_weight[k])
                if grad_bias is not None:
                    torch.sum(g, 0, keepdim=True, out=grad_bias[k])
                if i == 0 and not need_x:
                    break
                g = torch.mm(g, weights[i][k].t())
                if i > 0:
                    _activation_backward_(g, h, ctx.activation)
            else:  # reached the input: g is this member's share of its gradient
                if not shared:
                    grad_x[k] = g
                elif grad_x is None:
                    grad_x = g
                else:
                    grad_x.add_(g)
        grads: list[Tensor | None] = [grad_x, None]
        for grad_weight, grad_bias in zip(grad_weights, grad_biases, strict=True):
            grads += [grad_weight, grad_bias]
        return tuple(grads)


class EnsembleLinear(nn.Module):
    """`members` independent linear layers held as one (members, in, out) weight.

    Input (members, N, in) or (N, in) (shared by every member); output (members, N, out).
    Initialised like `nn.Linear` (uniform in +-1/sqrt(in)) member by member. Computed member
    by member (`_EnsembleMLP` with this one layer), which measured faster than one batched
    product here.
    """

    def __init__(self, members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(
            torch.empty(members, in_features, out_features).uniform_(-bound, bound)
        )
        self.bias = nn.Parameter(torch.empty(members, 1, out_features).uniform_(-bound, bound))

    def forward(self, x: Tensor) -> Tensor:
        # One layer: no activation is applied (the name only fills the argument).
        return _EnsembleMLP.apply(x, "relu", self.weight, self.bias)


class TwinQCritic(nn.Module):
    """Two Q(s, a) networks as one ensemble: forward -> (2, N).

    The observation goes through `encoder` (shared by both members: nn.Flatten-like identity for
    vectors, a CNN for images), is joined with the action rescaled to [-1, 1], then each member's
    MLP of `hidden` sizes ends in one unit.
    """

    def __init__(
        self,
        encoder: nn.Module,
        obs_dim: int,
        low: np.ndarray,
        high: np.ndarray,
        hidden: Sequence[int] = (256, 256),
        activation: str = "relu",
        members: int = 2,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        low_t = torch.as_tensor(np.asarray(low, dtype=np.float32)).reshape(-1)
        high_t = torch.as_tensor(np.asarray(high, dtype=np.float32)).reshape(-1)
        self.register_buffer("action_scale", (high_t - low_t) / 2.0)
        self.register_buffer("action_bias", (high_t + low_t) / 2.0)
        activation_function(activation)  # refuses an unknown name here, not at the first call
        self.activation_name = activation
        layers = []
        size = obs_dim + low_t.numel()
        for width in (*hidden, 1):
            layers.append(EnsembleLinear(members, size, width))
            size = width
        self.layers = nn.ModuleList(layers)

    def forward(self, obs: Tensor, action: Tensor, features: Tensor | None = None) -> Tensor:
        scaled = (action - self.action_bias) / self.action_scale
        x = torch.cat([self.encoder(obs), scaled], dim=-1)
        params = [t for layer in self.layers for t in (layer.weight, layer.bias)]
        return _EnsembleMLP.apply(x, self.activation_name, *params).squeeze(-1)


class Flatten(nn.Module):
    """The identity encoder for vector observations: (N, *shape) -> (N, prod(shape)) float."""

    def __init__(self, in_shape: Sequence[int]) -> None:
        super().__init__()
        self.out_dim = int(np.prod(tuple(in_shape))) if tuple(in_shape) else 1

    def forward(self, obs: Tensor) -> Tensor:
        x = obs.reshape(obs.shape[0], -1) if obs.dim() != 2 else obs
        return x.float() if x.dtype != torch.float32 else x

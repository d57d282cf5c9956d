"""The rollout's shortcuts change no number: deferred contributions, a shield that never acts,
frozen rules' one pass, advice carried to the next step only while the rules stay as they were."""

from __future__ import annotations

import gymnasium as gym
import torch

from fuzzc.agents.controller import Binding
from fuzzc.agents.fusion import FusionConfig, FuzzyLayer
from fuzzc.agents.hybrid import FusedPolicy
from fuzzc.agents.networks import CategoricalPolicy, GaussianPolicy, MLPEncoder
from fuzzc.api import parse_text

from .test_fast_paths import FIELDS, advice_both_ways
from .test_fusion import random_features, roles_layer

ONE = Binding(("a",), (0,))
PUSH = """
system push
input a [-1, 1]
    term neg triangle(-1, -1, 0.5)
    term pos triangle(-0.5, 1, 1)
end
output p [0, 1] to action 0
    term left constant(0)
    term right constant(1)
    defuzzifier weighted_average takagi_sugeno
    default 0.5
end
rules r role advisory additive
    if a is neg then p is left
    if a is pos then p is right
end
safety
    p in [0, 1]
end
"""


def _gaussian_policy(layer: FuzzyLayer) -> FusedPolicy:
    actor = GaussianPolicy(MLPEncoder((2,), (8,)), 2)
    policy = FusedPolicy(actor, layer, residual=False)
    torch.nn.init.normal_(actor.mean.weight)  # a proposal the rules do move
    return policy


def test_deferred_contributions_sum_to_the_eager_ones() -> None:
    deferred = _gaussian_policy(roles_layer(learn=False))
    eager = _gaussian_policy(roles_layer(learn=False))
    eager.load_state_dict(deferred.state_dict())
    seen: list[torch.Tensor] = []
    measure = eager._measure

    def counting(change: torch.Tensor) -> None:  # as evaluate_agent wraps it
        seen.append(change)
        measure(change)

    eager._measure = counting  # type: ignore[method-assign]
    with torch.inference_mode():
        for seed in range(7):
            x = random_features(deferred.layer.system, 3 + seed % 2, seed=seed)
            deferred.distribution(x, x)
            eager.distribution(x, x)
    assert len(seen) == 7 and len(deferred.tally.pending) == 7
    assert not any(isinstance(item, torch.Tensor) for item in deferred.tally.pending)
    assert deferred.contribution_size() > 0.0
    assert deferred.contribution_size() == eager.contribution_size()
    assert deferred.tally.contributions == eager.tally.contributions == 2 * (4 * 3 + 3 * 4)


def test_discrete_contributions_deferred_are_the_changed_argmaxes() -> None:
    layer = FuzzyLayer(parse_text(PUSH), ONE, gym.spaces.Discrete(2), FusionConfig())
    policy = FusedPolicy(CategoricalPolicy(MLPEncoder((1,), (8,)), 2), layer, residual=False)
    x = torch.tensor([[-0.9], [0.9], [0.1]])
    with torch.inference_mode():
        dist = policy.distribution(x, x)
        own = policy.actor(x).argmax(dim=-1)
    changed = int((dist.probs.argmax(dim=-1) != own).sum())
    assert policy.contribution_size() == changed / 3


def test_a_shield_that_never_acts_passes_discrete_samples_through() -> None:
    layer = FuzzyLayer(parse_text(PUSH), ONE, gym.spaces.Discrete(2), FusionConfig())
    assert layer.shield_never_acts
    policy = FusedPolicy(CategoricalPolicy(MLPEncoder((1,), (8,)), 2), layer)
    x = torch.tensor([[-0.9], [0.9], [0.2]])
    action = torch.tensor([0, 1, 1])
    with torch.inference_mode():
        executed, penalty = policy.execute(action, x, x)
        shield = layer.shield(action.reshape(-1, 1).float(), layer.advise(x))
    assert torch.equal(executed, shield.executed[:, 0].to(torch.int64)) and penalty is None
    assert not shield.interventions and policy.tally.steps == 3
    narrow = FuzzyLayer(
        parse_text(PUSH.replace("p in [0, 1]", "p <= 0.5")),
        ONE,
        gym.spaces.Discrete(2),
        FusionConfig(),
    )
    assert not narrow.shield_never_acts  # that limit does move an action
    assert not roles_layer(learn=False).shield_never_acts  # Box actions are clipped


def test_frozen_rules_fold_the_conditions_into_their_one_pass() -> None:
    layer = roles_layer(learn=True)
    assert layer._fast and layer._fast[0].module.output_names[-1] != "safety condition 0"
    layer.freeze()
    assert not layer.learns()
    assert layer._fast[0].module.output_names[-1] == "safety condition 0"
    x = random_features(layer.system, 300, seed=11)
    fast, slow = advice_both_ways(layer, x)
    for name in FIELDS:
        assert torch.equal(getattr(fast, name), getattr(slow, name)), name


def test_advice_for_the_next_observation_is_redone_after_the_rules_move() -> None:
    policy = _gaussian_policy(roles_layer(learn=True))
    layer = policy.layer
    x = random_features(layer.system, 200, seed=4)
    with torch.inference_mode():
        kept = policy.context(x, x).clone()  # made for the next step, with a stamp
        carried = policy.tally.advice[2]
        assert policy.advise(x, x) is carried  # the rules have not moved: reused
        policy.tally.advice = None
        policy.context(x, x)  # made for the next step again; then an update moves the rules
    optimizer = torch.optim.Adam(layer.fuzzy_parameters(), lr=0.2)
    dist = layer.fuse_gaussian(torch.zeros((200, 2)), torch.zeros(2), layer.advise(x))
    (-dist.log_prob(torch.full((200, 2), 1.5)).mean()).backward()
    optimizer.step()
    with torch.inference_mode():
        again = policy.advise(x, x)  # the same tensors, but the rules moved
        fresh = layer.advise(x)
    assert not torch.equal(again.outputs, kept)
    for name in FIELDS:
        assert torch.equal(getattr(again, name), getattr(fresh, name)), name


def test_a_frozen_layer_keeps_its_parameters_to_learn_listed() -> None:
    layer = roles_layer(learn=True)
    listed = len(layer.fuzzy_parameters())
    layer.freeze()
    assert len(layer.fuzzy_parameters()) == listed > 0
    assert not any(p.requires_grad for p in layer.parameters())

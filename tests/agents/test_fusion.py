"""Fusion of an actor with compiled rules: distributions, warm start, roles and hard limits."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import fuzzc.agents.envs  # noqa: F401  (registers fuzzc/)
from fuzzc.agents.controller import Binding, RuleController
from fuzzc.agents.fusion import (
    ADVISORY_FUSIONS,
    FusionConfig,
    FuzzyLayer,
    FuzzyRegulariser,
    SelectorDistribution,
    learned_system,
    rule_actions,
)
from fuzzc.api import load_system, parse_text, to_text
from fuzzc.errors import FuzzcError

RULES = Path(__file__).resolve().parents[2] / "rules"

# Every role at once: advisory rules on both actions, a gating block on u, a supervisory block on
# v, and hard limits, one of them conditional. `learn` on the system: every parameter may move.
ROLES = """
system roles learn
input a [-1, 1]
    term neg triangle(-1, -1, 0.5)
    term pos triangle(-0.5, 1, 1)
end
input b [0, 1]
    term low z_shape(0.2, 0.6)
    term high s_shape(0.4, 0.8)
end
output u [-2, 2] to action 0
    term down constant(-1)
    term up constant(1)
    defuzzifier weighted_average takagi_sugeno
    default 0
end
output v [-2, 2] to action 1
    term left constant(-1.5)
    term right constant(1.5)
    defuzzifier weighted_average takagi_sugeno
    default 0
end
rules advise role advisory additive
    if a is neg then u is up
    if a is pos then u is down
    if b is high then v is right
end
rules gate role gating
    if b is high and a is pos then u is down
end
rules guard role supervisory
    if b is low then v is left
end
safety
    u in [-1.5, 1.5]
    v <= 1.0
    near: if a is very pos then u <= 0
end
"""
SPACE = gym.spaces.Box(-2.0, 2.0, (2,), dtype=np.float32)
BINDING = Binding(("a", "b"), (0, 1))


def roles_layer(fusion: str = "additive", learn: bool = True, **settings_: object) -> FuzzyLayer:
    config = FusionConfig(fusion=fusion, **settings_)  # type: ignore[arg-type]
    text = ROLES if learn else ROLES.replace("system roles learn", "system roles")
    return FuzzyLayer(parse_text(text), BINDING, SPACE, config)


def random_features(system, n: int, seed: int) -> torch.Tensor:  # type: ignore[no-untyped-def]
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor([v.minimum for v in system.inputs])
    hi = torch.tensor([v.maximum for v in system.inputs])
    return lo + (hi - lo) * torch.rand((n, len(system.inputs)), generator=g)


# ------------------------------------------------------------------------------- warm start


@pytest.mark.parametrize(
    ("file", "env_id"),
    [
        ("control.fz", "fuzzc/DriftCartPole-v0"),
        ("control_force.fz", "fuzzc/DriftCartPoleContinuous-v0"),
        ("pendulum.fz", "fuzzc/DriftPendulum-v0"),
        ("steer.fz", "fuzzc/LaneKeep-v0"),
        ("cluster.fz", "fuzzc/ClusterAlloc-v0"),
    ],
)
def test_step_zero_acts_like_the_rule_controller(file: str, env_id: str) -> None:
    # A zero actor, lambda = 1: the executed action is the one `fuzzc run` takes.
    system = load_system(RULES / file)
    space = gym.make(env_id).action_space
    layer = FuzzyLayer.build(system, env_id, space)
    controller = RuleController.build(system, env_id, space)
    x = random_features(system, 200, seed=1)
    ours = rule_actions(layer, x)
    theirs = controller.outputs(x)
    if layer.discrete:
        expected = torch.tensor(
            [float(controller._to_action(row) - layer.action_start) for row in theirs.numpy()]
        )
        assert torch.equal(ours[:, 0], expected)
    else:
        expected = torch.tensor(np.stack([controller._to_action(r) for r in theirs.numpy()]))
        torch.testing.assert_close(ours, expected, rtol=0, atol=1e-6)


def test_supervisory_rules_override_where_they_fire() -> None:
    layer = roles_layer(learn=False)
    # b = 0: `b is low` fires fully, so v is the guard's `left` (-1.5), then capped by v <= 1.
    # b = 0.9: it does not fire (z_shape is 0 above 0.6), so v is the actor's own sample.
    x = torch.tensor([[0.0, 0.0], [0.0, 0.9]])
    advice = layer.advise(x)
    assert advice.override[:, 1].tolist() == [True, False]
    sample = torch.tensor([[0.3, 0.7], [0.3, 0.7]])
    shield = layer.shield(sample, advice)
    assert shield.executed[:, 1].tolist() == pytest.approx([-1.5, 0.7])
    assert shield.overridden[:, 1].tolist() == [True, False]
    record = [r for r in shield.interventions if r["row"] == 0 and r["action"] == 1]
    assert record == [
        {"row": 0, "action": 1, "by": "supervisory guard", "change": pytest.approx(-2.2)}
    ]


def test_gating_moves_the_mean_towards_the_safe_action() -> None:
    layer = roles_layer(learn=False)  # a learnable set's knots start a little apart
    # a = 1, b = 1: `b is high and a is pos` fires at 1, so u's mean is the gate's `down` (-1)
    # whatever the actor proposes; at b = 0 the gate is shut and the advisory rule alone acts.
    x = torch.tensor([[1.0, 1.0], [1.0, 0.0]])
    advice = layer.advise(x)
    assert advice.gate[:, 0].tolist() == pytest.approx([1.0, 0.0])
    mean = torch.tensor([[5.0, 0.0], [5.0, 0.0]])
    dist = layer.fuse_gaussian(mean, torch.zeros(2), advice)
    # Row 1: actor 5 + lambda * F, F = `a is pos` -> down = -1.
    assert dist.mean[:, 0].tolist() == pytest.approx([-1.0, 4.0])


def test_conditional_limit_holds_only_while_its_condition_does() -> None:
    layer = roles_layer()
    # `a is very pos` = pos(a)^2 >= 0.5, pos(a) = (a + 0.5) / 1.5: from a = 0.5607 on.
    x = torch.tensor([[0.55, 0.9], [0.57, 0.9]])
    shield = layer.shield(torch.tensor([[1.2, 0.0], [1.2, 0.0]]), layer.advise(x))
    assert shield.executed[:, 0].tolist() == pytest.approx([1.2, 0.0])
    assert [r["by"] for r in shield.interventions] == ["near"]


# ------------------------------------------------------------------ distributions, gradients


@pytest.mark.parametrize("fusion", ADVISORY_FUSIONS)
def test_gradients_reach_the_actor_and_the_rules(fusion: str) -> None:
    layer = roles_layer(fusion)
    x = random_features(layer.system, 64, seed=2)
    mean = torch.zeros((64, 2), requires_grad=True)
    log_std = torch.full((2,), -0.5, requires_grad=True)
    advice = layer.advise(x)
    dist = layer.fuse_gaussian(mean, log_std, advice)
    action = dist.rsample()
    # What PPO differentiates (a log-prob) and what SAC does (a function of the sample).
    loss = -dist.log_prob(action.detach()).mean() + (action**2).mean()
    loss.backward()
    assert mean.grad is not None and mean.grad.abs().sum() > 0
    moved = [p for p in layer.fuzzy_parameters() if p.grad is not None and p.grad.abs().sum() > 0]
    assert moved, "no gradient reached the fuzzy parameters"
    assert all(torch.isfinite(p.grad).all() for p in moved)


def test_additive_log_prob_is_the_shifted_gaussian() -> None:
    layer = roles_layer("additive", weight=0.5)
    x = torch.tensor([[-1.0, 0.0]])  # u: F = up = 1; b low: v not advised (no `b is high`)
    advice = layer.advise(x)
    mean, log_std = torch.tensor([[0.2, 0.1]]), torch.tensor([0.0, -1.0])
    dist = layer.fuse_gaussian(mean, log_std, advice)
    value = torch.tensor([[0.9, 0.4]])
    # v: b = 0 fires no advisory rule, its default 0 is advice: mean 0.1 + 0.5 * 0.
    expected = torch.distributions.Normal(torch.tensor([0.7, 0.1]), log_std.exp())
    got = float(dist.log_prob(value).detach())
    assert got == pytest.approx(float(expected.log_prob(value).sum()))


def test_multiplicative_scales_mean_and_spread() -> None:
    layer = roles_layer("multiplicative", weight=0.5)
    x = torch.tensor([[-1.0, 1.0]])  # u: F = 1 -> factor 1.5; v: F = right = 1.5 -> 1.75
    dist = layer.fuse_gaussian(torch.tensor([[2.0, 1.0]]), torch.zeros(2), layer.advise(x))
    assert dist.mean.tolist()[0] == pytest.approx([3.0, 1.75])
    assert dist.stddev.tolist()[0] == pytest.approx([1.5, 1.75])


def test_mixture_starts_near_the_rules_and_learns_a_gate() -> None:
    layer = roles_layer("mixture", learn=False)
    x = torch.tensor([[-1.0, 1.0]])
    advice = layer.advise(x)
    assert advice.alpha is not None and advice.alpha.tolist()[0] == pytest.approx([0.05, 0.05])
    dist = layer.fuse_gaussian(torch.tensor([[9.0, 9.0]]), torch.zeros(2), advice)
    # alpha * mu + (1 - alpha) * F with F = (1, 1.5); the gate on u is shut (a = -1: `a is pos`
    # is 0).
    assert dist.mean.tolist()[0] == pytest.approx([0.05 * 9 + 0.95 * 1.0, 0.05 * 9 + 0.95 * 1.5])
    assert any(p is layer.gate.weight for p in layer.fuzzy_parameters())


def test_selector_density_is_a_proper_mixture() -> None:
    p = torch.tensor([0.3])
    dist = SelectorDistribution(
        p,
        torch.tensor([[1.0]]),
        torch.tensor([[0.5]]),
        torch.tensor([[-1.0]]),
        torch.tensor([[0.2]]),
    )
    grid = torch.linspace(-6, 6, 24001).reshape(-1, 1, 1)
    density = dist.log_prob(grid).exp().flatten()
    assert float(torch.trapezoid(density, dx=12 / 24000)) == pytest.approx(1.0, abs=1e-5)
    # 0.3 * N(1, 0.5) + 0.7 * N(-1, 0.2) at 0.5:
    expected = 0.3 * math.exp(-0.5) / (0.5 * math.sqrt(2 * math.pi)) + 0.7 * math.exp(
        -0.5 * (1.5 / 0.2) ** 2
    ) / (0.2 * math.sqrt(2 * math.pi))
    assert float(dist.log_prob(torch.tensor([[0.5]])).exp()) == pytest.approx(expected)
    samples = dist.sample(torch.Size([20000]))
    assert float((samples > 0).float().mean()) == pytest.approx(0.3, abs=0.02)


@pytest.mark.parametrize("estimator", ["gumbel", "reinforce"])
def test_selector_estimators(estimator: str) -> None:
    layer = roles_layer("selector", selector_estimator=estimator)
    x = random_features(layer.system, 256, seed=3)
    mean = torch.full((256, 2), 1.0)
    dist = layer.fuse_gaussian(mean, torch.zeros(2), layer.advise(x))
    (dist.rsample() ** 2).mean().backward()
    grad = layer.selector.bias.grad
    # Gumbel-softmax: a pathwise gradient reaches the selector; REINFORCE leaves it to log_prob.
    assert (grad is not None and float(grad.abs().sum()) > 0) == (estimator == "gumbel")
    p = float(torch.sigmoid(layer.selector.bias).detach())
    assert p == pytest.approx(0.05)  # the rules' action at step 0 with probability 0.95


def test_discrete_bias_prefers_the_rounded_rule_action() -> None:
    system = load_system(RULES / "control.fz")
    layer = FuzzyLayer.build(system, "fuzzc/DriftCartPole-v0", gym.spaces.Discrete(2))
    x = random_features(system, 100, seed=4)
    advice = layer.advise(x)
    dist = layer.fuse_logits(torch.zeros((100, 2)), advice)
    expected = advice.advisory[:, 0].clamp(0, 1).round()
    assert torch.equal(dist.probs.argmax(dim=1).float(), expected)
    # With sharpness 4, an output of 0.9 puts 1 / (1 + e^-3.2) = 0.961 on `right`.
    assert float(torch.sigmoid(torch.tensor(4 * (0.81 - 0.01)))) == pytest.approx(0.9608, abs=1e-4)


def test_multiplicative_is_refused_for_discrete_actions() -> None:
    system = load_system(RULES / "control.fz")
    with pytest.raises(FuzzcError, match="multiplicative fusion needs continuous actions"):
        FuzzyLayer.build(
            system,
            "fuzzc/DriftCartPole-v0",
            gym.spaces.Discrete(2),
            FusionConfig(fusion="multiplicative"),
        )


# ------------------------------------------------------------------------- what may learn


def test_only_marked_parameters_move_and_guarded_outputs_stay() -> None:
    text = ROLES.replace("system roles learn", "system roles").replace(
        "term neg triangle(-1, -1, 0.5)", "term neg triangle(-1, -1, 0.5) learn"
    )
    layer = FuzzyLayer(parse_text(text), BINDING, SPACE, FusionConfig())
    before = {k: v.clone() for k, v in layer.module.state_dict().items()}
    names = {n for n, p in layer.module.named_parameters() if p.requires_grad}
    assert names and all(n.startswith("inputs.a.neg.") for n in names), names
    optimizer = torch.optim.SGD(layer.fuzzy_parameters(), lr=0.5)
    x = random_features(layer.system, 64, seed=5)
    dist = layer.fuse_gaussian(torch.zeros((64, 2)), torch.zeros(2), layer.advise(x))
    (-dist.log_prob(torch.full((64, 2), 0.9)).mean()).backward()
    optimizer.step()
    after = layer.module.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith("inputs.a.neg.") for k in changed), changed


def test_supervisory_and_gating_consequents_are_fixed_even_under_system_learn() -> None:
    layer = roles_layer()
    learnable = {n for n, p in layer.module.named_parameters() if p.requires_grad}
    assert any(n.startswith("inputs.") for n in learnable)
    # u is concluded by the gating block, v by the supervisory one: all their copies are fixed.
    assert not [n for n in learnable if n.startswith("outputs.")], learnable
    assert not [n for n in learnable if n.startswith("rules.gate") or n.startswith("rules.guard")]


# ------------------------------------------------------------------------ the hard guarantee


@settings(max_examples=150)
@given(
    fusion=st.sampled_from(ADVISORY_FUSIONS),
    seed=st.integers(0, 2**16),
    scale=st.floats(0.0, 3.0),
    a=st.floats(-3.0, 3.0),
    b=st.floats(-1.0, 2.0),
    mean=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
    log_std=st.floats(-4.0, 3.0),
)
def test_no_executed_action_breaks_a_hard_limit(
    fusion: str,
    seed: int,
    scale: float,
    a: float,
    b: float,
    mean: tuple[float, float],
    log_std: float,
) -> None:
    layer = roles_layer(fusion, weight_schedule="learned", weight=1.0)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():  # whatever learning did to the rules and the fusion
        for p in layer.fuzzy_parameters():
            p.add_(scale * torch.randn(p.shape, generator=g))
    x = torch.tensor([[a, b]])
    advice = layer.advise(x)
    dist = layer.fuse_gaussian(torch.tensor([mean]), torch.full((2,), log_std), advice)
    torch.manual_seed(seed)
    sample = dist.sample()
    u, v = layer.shield(sample, advice).executed[0].tolist()
    assert -1.5 <= u <= 1.5 and v <= 1.0 and -2.0 <= v <= 2.0
    # `near`, on the declared sets: pos(a) = (a + 0.5) / 1.5 on [-0.5, 1], so very pos >= 0.5
    # iff a >= 1.5 * sqrt(0.5) - 0.5.
    if 1.5 * math.sqrt(0.5) - 0.5 + 1e-6 <= a <= 1.0:
        assert u <= 0.0


@settings(max_examples=60)
@given(seed=st.integers(0, 2**16), position=st.floats(-3.0, 3.0), logits=st.floats(-20, 20))
def test_no_discrete_action_breaks_a_hard_limit(seed: int, position: float, logits: float) -> None:
    text = (
        RULES / "control.fz"
    ).read_text() + "\nsafety\n    edge: if position is right then push <= 0\nend\n"
    text = text.replace("safety\n    push in [0, 1]\nend\n", "")
    system = parse_text(text)
    layer = FuzzyLayer.build(
        system, "fuzzc/DriftCartPole-v0", gym.spaces.Discrete(2), FusionConfig(fusion="mixture")
    )
    with torch.no_grad():
        layer.gate.bias.fill_(abs(logits) % 1.5)
    x = torch.tensor([[0.05, 0.5, position, 0.0]])
    advice = layer.advise(x)
    dist = layer.fuse_logits(torch.tensor([[logits, -logits]]), advice)
    torch.manual_seed(seed)
    executed = layer.shield(dist.sample().reshape(-1, 1).float(), advice).executed
    assert executed.item() in (0.0, 1.0)
    # `position is right` = s_shape(0, 1.5) >= 0.5 from the midpoint 0.75 on (clamped above 2.4).
    if position >= 0.75 + 1e-6:
        assert executed.item() == 0.0


# ---------------------------------------------------------------- regulariser and export


def test_untrained_layer_exports_the_file_as_written() -> None:
    system = load_system(RULES / "nav.fz")
    layer = FuzzyLayer.build(
        system, "fuzzc/DynamicNav-v0", gym.make("fuzzc/DynamicNav-v0").action_space
    )
    assert learned_system(layer) == system


def test_learned_inputs_and_advisory_consequents_come_back_out() -> None:
    text = ROLES.replace("system roles learn", "system roles").replace(
        "rules advise role advisory additive\n    if a is neg then u is up",
        "rules advise role advisory additive\n    if a is neg then u is up with 0.8 learn",
    )
    text = text.replace("term pos triangle(-0.5, 1, 1)", "term pos triangle(-0.5, 1, 1) learn")
    system = parse_text(text)
    layer = FuzzyLayer(system, BINDING, SPACE, FusionConfig())
    regulariser = FuzzyRegulariser(layer, beta=1.0, eta=1.0)
    # Untouched sets cost nothing; the one learnable weight costs eta * mean|w| / max|w|
    # (fuzzc.learning.losses.rule_sparsity, relative to the largest): 0.8 / 0.8.
    assert float(regulariser().detach()) == pytest.approx(1.0, abs=1e-6)
    with torch.no_grad():
        for parameter in layer.module.parameters():
            parameter.add_(0.3)
    learned = learned_system(layer)
    pos = learned.inputs[0].terms[1]
    assert pos.params != system.inputs[0].terms[1].params
    assert learned.rule_blocks[0].rules[0].weight != 0.8
    assert learned.inputs[1] == system.inputs[1] and learned.outputs == system.outputs
    # The exported file reads back to a module that acts as the trained layer does.
    again = FuzzyLayer(parse_text(to_text(learned)), BINDING, SPACE, FusionConfig())
    x = random_features(system, 50, seed=6)
    torch.testing.assert_close(
        again.advise(x).advisory, layer.advise(x).advisory.detach(), rtol=0, atol=1e-5
    )


# --------------------------------------------------------------------- SAC's fused draws


@pytest.mark.parametrize("fusion", ["additive", "multiplicative", "mixture"])
def test_sac_draws_carry_the_change_of_variables(fusion: str) -> None:
    # A Gaussian draw pushed through each fusion is again Gaussian: the corrected log-density
    # must be that Gaussian's. x = (-1, 1): F = (1, 1.5), the gate on u shut, v advised.
    layer = roles_layer(fusion, learn=False, weight=0.5)
    advice = layer.advise(torch.tensor([[-1.0, 1.0]] * 400))
    m, s = torch.tensor([0.3, -0.2]), torch.tensor([0.4, 0.7])
    draw = m + s * torch.randn((400, 2), generator=torch.Generator().manual_seed(7))
    base = torch.distributions.Normal(m, s).log_prob(draw).sum(-1)
    centre = torch.tensor([0.1, 0.1])
    action, log_prob = layer.fuse_sample(draw, base, advice, centre)
    f = torch.tensor([1.0, 1.5])
    if fusion == "additive":
        loc, scale = m - centre + 0.5 * f, s
    elif fusion == "multiplicative":
        loc, scale = m * (1 + 0.5 * f), s * (1 + 0.5 * f)
    else:
        alpha = torch.tensor(0.05)
        loc, scale = alpha * m + (1 - alpha) * f, alpha * s
    expected = torch.distributions.Normal(loc, scale).log_prob(action).sum(-1)
    torch.testing.assert_close(log_prob, expected, rtol=1e-5, atol=1e-4)


def test_sac_refuses_the_selector() -> None:
    layer = roles_layer("selector")
    advice = layer.advise(torch.zeros((1, 2)))
    with pytest.raises(FuzzcError, match="selector fusion needs PPO"):
        layer.fuse_sample(torch.zeros((1, 2)), torch.zeros(1), advice, torch.zeros(2))

"""The hot path's shortcuts give what the long way gives: rule degrees without a trace, the
shield's batched clips, rules' values followed after an optimiser step, stored rule outputs."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest
import torch

import fuzzc.agents.envs  # noqa: F401  (registers fuzzc/)
from fuzzc.agents.controller import Binding
from fuzzc.agents.fusion import FusionConfig, FuzzyLayer, FuzzyRegulariser
from fuzzc.agents.hybrid import FusedPolicy
from fuzzc.agents.networks import GaussianPolicy, MLPEncoder
from fuzzc.agents.ppo import PPO, PPOConfig
from fuzzc.api import parse_text

from .test_fusion import BINDING, ROLES, SPACE, random_features, roles_layer

RULES = Path(__file__).resolve().parents[2] / "rules"
FIELDS = ("advisory", "advised", "gate", "safe", "override", "supervisory", "conditions")


def advice_both_ways(layer: FuzzyLayer, x: torch.Tensor) -> tuple[object, object]:
    with torch.no_grad():
        fast = layer.advise(x)
        kept, layer._fast = layer._fast, []  # the module with its trace, as before the shortcut
        try:
            slow = layer.advise(x)
        finally:
            layer._fast = kept
    return fast, slow


def nav_layer() -> FuzzyLayer:
    """rules/nav.fz with nothing marked `learn` (then the safety conditions join the pass)."""
    env = gym.make("fuzzc/DynamicNav-v0")
    from fuzzc.analysis.verify import fixed

    system = fixed(parse_text((RULES / "nav.fz").read_text()))  # every `learn` mark dropped
    assert system.learn is None or not system.learn.enabled
    return FuzzyLayer.build(
        system, "fuzzc/DynamicNav-v0", env.action_space, None, env.observation_space
    )


@pytest.mark.parametrize("learn", [True, False])
def test_degrees_without_a_trace_are_the_traces_bit_for_bit(learn: bool) -> None:
    layer = roles_layer(learn=learn)
    assert layer._fast, "the layer takes the no-trace path"
    x = random_features(layer.system, 400, seed=3)  # a batch: both use the stacked plan
    fast, slow = advice_both_ways(layer, x)
    for name in FIELDS:
        assert torch.equal(getattr(fast, name), getattr(slow, name)), name
    assert bool(fast.override.any()) and bool((fast.gate > 0).any())  # the roles do act here


def test_nav_rules_take_one_forward_and_agree_with_the_trace() -> None:
    layer = nav_layer()
    assert layer._fast and layer._degree_columns  # supervisory degrees and conditions folded in
    assert layer._fast[0].module.output_names[-1] == "safety condition 0"
    x = random_features(layer.system, 300, seed=4)
    fast, slow = advice_both_ways(layer, x)
    for name in FIELDS:
        assert torch.equal(getattr(fast, name), getattr(slow, name)), name
    # A few rows go one by one through the one-row path (float64, rounded once): the same
    # decisions, values within a float32 ulp or two.
    fast, slow = advice_both_ways(layer, x[:3])
    for name in ("advised", "override", "conditions"):
        assert torch.equal(getattr(fast, name), getattr(slow, name)), name
    for name in ("advisory", "supervisory", "gate"):
        torch.testing.assert_close(getattr(fast, name), getattr(slow, name), rtol=0, atol=1e-6)


@pytest.mark.filterwarnings("ignore:.*hold NaN:RuntimeWarning")
def test_nan_inputs_take_the_traced_path() -> None:
    layer = roles_layer()
    x = torch.tensor([[float("nan"), 0.9], [0.5, 0.9]])
    fast, slow = advice_both_ways(layer, x)
    assert torch.isnan(fast.gate[0, 0])  # NaN says NaN, as the trace does
    for name in FIELDS:
        u, v = getattr(fast, name), getattr(slow, name)
        torch.testing.assert_close(u, v, rtol=0, atol=0, equal_nan=True, msg=name)


def test_the_no_grad_path_sees_the_values_after_an_optimiser_step() -> None:
    layer = roles_layer()  # everything learns
    x = random_features(layer.system, 200, seed=6)
    optimizer = torch.optim.Adam(layer.fuzzy_parameters(), lr=0.2)
    with torch.no_grad():
        before = layer.advise(x).advisory.clone()  # builds (and caches) the plan
    dist = layer.fuse_gaussian(torch.zeros((200, 2)), torch.zeros(2), layer.advise(x))
    (-dist.log_prob(torch.full((200, 2), 1.5)).mean()).backward()
    optimizer.step()
    fast, slow = advice_both_ways(layer, x)
    assert not torch.equal(fast.advisory, before)  # the step moved the rules, and it shows
    for name in FIELDS:
        assert torch.equal(getattr(fast, name), getattr(slow, name)), name


def test_a_load_that_changes_fixed_rules_retires_the_shortcut() -> None:
    layer = roles_layer(learn=False)
    state = layer.state_dict()
    key = next(k for k in state if k.startswith("module.inputs."))
    state[key] = state[key] + 0.25
    layer.load_state_dict(state)
    x = random_features(layer.system, 50, seed=8)
    fast, slow = advice_both_ways(layer, x)
    assert layer._fast[0].retired  # the conditions read these sets: the trace path again
    for name in FIELDS:
        assert torch.equal(getattr(fast, name), getattr(slow, name)), name


@pytest.mark.parametrize("fusion", ["additive", "mixture"])
def test_the_batched_shield_is_the_recorded_one(fusion: str) -> None:
    layer = roles_layer(fusion)
    x = random_features(layer.system, 500, seed=9)
    g = torch.Generator().manual_seed(10)
    actions = 4 * torch.rand((500, 2), generator=g) - 2  # inside and outside every limit
    actions[:100] = 0.0  # rows no limit touches where nothing overrides
    with torch.no_grad():
        advice = layer.advise(x)
        for rows in (slice(0, 100), slice(0, 500), slice(3, 4)):
            part = type(advice)(**{k: v[rows] if isinstance(v, torch.Tensor) and v.dim() else v
                                   for k, v in vars(advice).items()})  # fmt: skip
            quick = layer.shield(actions[rows], part)
            recorded = layer._shield_recorded(actions[rows], part)
            assert torch.equal(quick.executed, recorded.executed)
            assert torch.equal(quick.overridden, recorded.overridden)
            assert torch.equal(quick.clipped, recorded.clipped)
            assert quick.interventions == recorded.interventions


def test_ppo_updates_from_the_stored_rule_outputs() -> None:
    text = ROLES.replace("system roles learn", "system roles")
    layer = FuzzyLayer(parse_text(text), BINDING, SPACE, FusionConfig())
    actor = GaussianPolicy(MLPEncoder((2,), (16,)), 2)
    policy = FusedPolicy(actor, layer)
    seen: list[torch.Tensor | None] = []
    forward = layer.outputs

    def counting(x: torch.Tensor) -> torch.Tensor:
        seen.append(x)
        return forward(x)

    layer.outputs = counting  # type: ignore[method-assign]
    agent = PPO(
        lambda: _TwoFeatures(),
        PPOConfig(total_steps=64, n_envs=2, n_steps=32, n_epochs=2, minibatch_size=32),
        policy=policy,
        feature_names=("a", "b"),
    )
    agent.learn()
    # One forward per rollout step, none in the update (4 minibatch steps): its rows are the
    # stored ones (4 role columns, 2 degrees), nothing in these rules learns.
    assert len(seen) == 32 and all(x.shape[0] == 2 for x in seen)
    assert agent.buffer.context is not None and agent.buffer.context.shape == (32, 2, 6)


class _TwoFeatures(gym.Env):
    """Two features a and b in info, a 2-d action; episodes of 10 steps."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,))
    action_space = SPACE

    def reset(self, *, seed: int | None = None, options: object = None):  # type: ignore[override]
        super().reset(seed=seed)
        self.t = 0
        return self._obs()

    def _obs(self):  # type: ignore[no-untyped-def]
        obs = self.np_random.uniform(-1, 1, 2).astype("float32")
        return obs, {"features": {"a": float(obs[0]), "b": abs(float(obs[1]))}}

    def step(self, action):  # type: ignore[no-untyped-def]
        self.t += 1
        obs, info = self._obs()
        return obs, -float((action**2).sum()), False, self.t >= 10, info


def test_sac_draws_the_actor_loss_from_the_stored_rule_outputs() -> None:
    from fuzzc.agents.networks import SquashedGaussianPolicy
    from fuzzc.agents.sac import SAC, SACConfig

    text = ROLES.replace("system roles learn", "system roles")
    layer = FuzzyLayer(parse_text(text), BINDING, SPACE, FusionConfig())
    actor = SquashedGaussianPolicy(MLPEncoder((2,), (16,), orthogonal=False), SPACE.low, SPACE.high)
    policy = FusedPolicy(actor, layer)
    seen: list[int] = []
    forward = layer.outputs

    def counting(x: torch.Tensor) -> torch.Tensor:
        seen.append(x.shape[0])
        return forward(x)

    layer.outputs = counting  # type: ignore[method-assign]
    config = SACConfig(total_steps=40, batch_size=16, learning_starts=20, hidden=(16, 16))
    agent = SAC(lambda: _TwoFeatures(), config, policy=policy, feature_names=("a", "b"))
    agent.learn()
    # One row per acting step, for its next observation (kept for the target's draw and reused
    # by the next step's action), plus the first observation and the first of each of the 3
    # episodes after the first 10-step one; the 20 updates run no rules: the actor loss's and
    # the targets' draws take the stored outputs.
    assert seen.count(1) == 40 + 1 + 3 and seen.count(16) == 0
    state = agent.buffer.state_dict()
    assert torch.equal(state["context"], agent.buffer.context[:40])  # checkpoints keep them
    assert agent.buffer.next_context is not None
    assert torch.equal(state["next_context"], agent.buffer.next_context[:40])
    # Where an episode goes on, a transition's next observation is the next one's observation:
    # the same rule outputs, computed once.
    assert torch.equal(agent.buffer.next_context[:9], agent.buffer.context[1:10])


def test_the_regulariser_runs_only_where_the_rules_learn() -> None:
    fixed = FusedPolicy(GaussianPolicy(MLPEncoder((2,), (8,)), 2), roles_layer(learn=False))
    learns = FusedPolicy(GaussianPolicy(MLPEncoder((2,), (8,)), 2), roles_layer(learn=True))
    calls: list[int] = []
    for policy in (fixed, learns):
        regulariser = policy.regulariser
        assert regulariser is not None

        def counted(r=regulariser) -> torch.Tensor:  # type: ignore[no-untyped-def]
            calls.append(1)
            return FuzzyRegulariser.__call__(r)

        policy.regulariser = counted  # type: ignore[assignment]
    assert float(fixed.regularization()) == 0.0 and not calls  # nothing to learn: skipped
    learns.regularization()
    assert len(calls) == 1
    learns.warmup(True)  # held by a critic warm-up: no gradient to give either
    learns.regularization()
    assert len(calls) == 1


def test_an_output_that_drives_no_action_leaves_the_columns_in_place() -> None:
    # w comes first and drives nothing: every other column of the module sits one further on.
    text = ROLES.replace("system roles learn", "system roles").replace(
        "output u [-2, 2] to action 0",
        "output w [0, 1]\n    term hi constant(1)\n    defuzzifier weighted_average takagi_sugeno\n"
        "    default 0\nend\noutput u [-2, 2] to action 0",
    )
    text = text.replace("    if b is high then v is right\n", "    if b is high then v is right\n"
                        "    if a is pos then w is hi\n")  # fmt: skip
    layer = FuzzyLayer(parse_text(text), Binding(("a", "b"), (None, 0, 1)), SPACE, FusionConfig())
    assert layer.module.output_names[0] == "w@advisory"
    x = random_features(layer.system, 200, seed=11)
    with torch.no_grad():
        y = layer.module(x)
    names = list(layer.module.output_names)
    fast, slow = advice_both_ways(layer, x)
    for advice in (fast, slow):
        assert torch.equal(advice.advisory[:, 0], y[:, names.index("u@advisory")])
        assert torch.equal(advice.advisory[:, 1], y[:, names.index("v@advisory")])
        assert torch.equal(advice.safe[:, 0], y[:, names.index("u@gating")])
        assert torch.equal(advice.supervisory[:, 1], y[:, names.index("v@supervisory")])
    for name in FIELDS:
        assert torch.equal(getattr(fast, name), getattr(slow, name)), name

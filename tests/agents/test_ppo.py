"""PPO: GAE by hand, the rollout buffer, truncation, learning, hooks, determinism, resuming."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit
from torch import Tensor, nn

from fuzzc.agents.buffers import RolloutBuffer, compute_gae
from fuzzc.agents.common import load_checkpoint
from fuzzc.agents.networks import CategoricalPolicy, CNNEncoder, MLPEncoder
from fuzzc.agents.ppo import PPO, PPOConfig

# rl-baselines3-zoo's CartPole-v1 settings, the ones the benchmark uses.
CARTPOLE = {
    "n_envs": 8,
    "n_steps": 32,
    "n_epochs": 20,
    "minibatch_size": 256,
    "gamma": 0.98,
    "gae_lambda": 0.8,
    "learning_rate": 1e-3,
    "ent_coef": 0.0,
}


class Counter(gym.Env):
    """Reward 1 per step; observation [t / 10]. Terminates at step `end` if `terminate`,
    otherwise runs until a TimeLimit wrapper truncates it."""

    observation_space = spaces.Box(0.0, 10.0, (1,), np.float32)
    action_space = spaces.Discrete(2)

    def __init__(self, end: int = 5, terminate: bool = False) -> None:
        self.end, self.terminate, self.t = end, terminate, 0
        self.received: list[int] = []

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.received.append(int(action))
        self.t += 1
        return (
            np.array([self.t / 10], np.float32),
            1.0,
            self.terminate and self.t == self.end,
            False,
            {},
        )


class Target(gym.Env):
    """One-step task with a continuous action: reward -(action - target)^2, target observed."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-2.0, 2.0, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.target = self.np_random.uniform(-1, 1, size=1).astype(np.float32)
        return self.target, {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = -float((np.asarray(action)[0] - self.target[0]) ** 2)
        return self.target, reward, True, False, {}


class Sides(gym.Env):
    """One-step task seen as a 24 x 24 image: the lit half (left or right) is the right action."""

    observation_space = spaces.Box(0, 255, (24, 24, 1), np.uint8)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.side = int(self.np_random.integers(2))
        return lit(self.side), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        reward = float(int(action) == self.side)
        return self.reset()[0], reward, True, False, {}


def lit(side: int) -> np.ndarray:
    image = np.zeros((24, 24, 1), np.uint8)
    image[:, side * 12 : (side + 1) * 12] = 255
    return image


class ConstantCritic(nn.Module):
    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = nn.Parameter(torch.tensor(value))

    def forward(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        return self.value.expand(obs.shape[0])


def parameters(agent: PPO) -> list[Tensor]:
    return [p.detach().clone() for p in [*agent.policy.parameters(), *agent.critic.parameters()]]


# ---- GAE and the buffer -----------------------------------------------------------------------
def test_gae_matches_a_hand_computed_example() -> None:
    # One environment, three steps; the episode ends after step 1 (index 1).
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    ends = torch.tensor([[0.0], [1.0], [0.0]])
    next_value = torch.tensor([2.0])
    gamma, lam = 0.9, 0.8
    # By hand: delta2 = 3 + 0.9*2 - 1.5 = 3.3;          A2 = 3.3
    #          delta1 = 2 + 0 - 1.0 = 1.0 (episode end); A1 = 1.0
    #          delta0 = 1 + 0.9*1.0 - 0.5 = 1.4;         A0 = 1.4 + 0.9*0.8*1.0 = 2.12
    advantages, returns = compute_gae(rewards, values, ends, next_value, gamma, lam)
    assert torch.allclose(advantages, torch.tensor([[2.12], [1.0], [3.3]]))
    assert torch.allclose(returns, torch.tensor([[2.62], [2.0], [4.8]]))


def test_gae_with_lambda_one_is_the_discounted_return_minus_the_value() -> None:
    rewards = torch.ones(4, 2)
    values = torch.zeros(4, 2)
    ends = torch.zeros(4, 2)
    advantages, _ = compute_gae(rewards, values, ends, torch.zeros(2), gamma=0.5, gae_lambda=1.0)
    assert torch.allclose(advantages[:, 0], torch.tensor([1.875, 1.75, 1.5, 1.0]))


def test_rollout_buffer_shapes_and_flat_order() -> None:
    buffer = RolloutBuffer(3, 2, (4,), (), action_dtype=torch.int64, feature_dim=5)
    assert buffer.obs.shape == (3, 2, 4) and buffer.actions.dtype == torch.int64
    assert buffer.features is not None and buffer.features.shape == (3, 2, 5)
    buffer.obs[1, 0] = 7.0
    flat = buffer.flat()
    assert flat["obs"].shape == (6, 4) and flat["actions"].shape == (6,)
    assert torch.equal(flat["obs"][2], torch.full((4,), 7.0))  # row = t * n_envs + env
    assert flat["obs"].data_ptr() == buffer.obs.data_ptr()  # a view, not a copy


# ---- truncation -----------------------------------------------------------------------------
@pytest.mark.parametrize("terminate", [False, True])
def test_time_limit_truncation_bootstraps_from_the_final_observation(terminate: bool) -> None:
    def make() -> gym.Env:
        return TimeLimit(Counter(end=5, terminate=terminate), max_episode_steps=5)

    cfg = PPOConfig(total_steps=16, n_envs=2, n_steps=8, gamma=0.9)
    agent = PPO(make, cfg, critic=ConstantCritic(3.0))
    with torch.no_grad():
        agent.collect()
    rewards, ends = agent.buffer.rewards[:, 0], agent.buffer.episode_ends[:, 0]
    assert ends.tolist() == [0, 0, 0, 0, 1, 0, 0, 0]
    # Truncated: the reward also carries gamma * V(final obs) = 0.9 * 3; terminated: it doesn't.
    cut = 1.0 + 0.9 * 3.0 if not terminate else 1.0
    assert rewards.tolist() == pytest.approx([1, 1, 1, 1, cut, 1, 1, 1])
    # The observation after the episode's end is the next episode's first one (SAME_STEP).
    assert agent.buffer.obs[5, 0].item() == 0.0
    agent.close()


# ---- learning -----------------------------------------------------------------------------
def test_ppo_learns_cartpole_in_ten_thousand_steps() -> None:
    # Measured at seeds 0-5: 170, 486, 265, 352, 175, 140 (random play: about 22).
    agent = PPO("CartPole-v1", PPOConfig(total_steps=10_240, seed=0, **CARTPOLE))
    before = agent.evaluate(10).mean()
    rows: list[dict[str, Any]] = []
    agent.learn(rows.append)
    after = agent.evaluate(10).mean()
    assert before < 50
    assert after > 100
    assert len(rows) == 40 and rows[-1]["step"] == 10_240
    assert rows[-1]["learning_rate"] == pytest.approx(1e-3 / 40)  # annealed
    assert rows[-1]["episodes"] > 40
    agent.close()


def test_ppo_learns_a_continuous_action() -> None:
    cfg = PPOConfig(
        total_steps=8_192, n_envs=4, n_steps=64, n_epochs=8, minibatch_size=64,
        learning_rate=3e-3, ent_coef=0.0, seed=0,
    )  # fmt: skip
    agent = PPO(Target, cfg)
    untrained = agent.evaluate(50).mean()
    agent.learn()
    trained = agent.evaluate(50).mean()
    # Acting on the mean: untrained about -E[t^2] = -1/3; trained close to 0.
    assert untrained < -0.2
    assert trained > -0.02
    assert agent.policy.log_std.exp().item() < 0.6  # the spread shrank from 1
    agent.close()


def test_ppo_learns_from_pixels_through_the_cnn() -> None:
    cfg = PPOConfig(
        total_steps=1_024, n_envs=4, n_steps=32, n_epochs=4, minibatch_size=64,
        learning_rate=1e-3, hidden=(32,), seed=0,
    )  # fmt: skip
    agent = PPO(Sides, cfg)
    assert isinstance(agent.policy.encoder, CNNEncoder)
    assert agent.buffer.obs.dtype == torch.uint8
    images = torch.from_numpy(np.stack([lit(0), lit(1)]))

    def right_action_probability() -> Tensor:
        with torch.no_grad():
            return agent.policy.distribution(images).probs[[0, 1], [0, 1]]

    assert torch.allclose(right_action_probability(), torch.tensor(0.5), atol=0.01)
    agent.learn()
    assert torch.all(right_action_probability() > 0.95)  # measured 0.998 to 1.0 at seeds 0-2
    agent.close()


# ---- hooks and features ----------------------------------------------------------------------
class Shielded(nn.Module):
    """A wrapped policy: the base distribution, an execute hook that always pushes right and
    costs 0.5 per step, and a second parameter group."""

    def __init__(self) -> None:
        super().__init__()
        self.base = CategoricalPolicy(MLPEncoder((1,)), 2)
        self.extra = nn.Parameter(torch.zeros(3))
        self.penalties = 0

    def distribution(self, obs: Tensor, features: Tensor | None = None) -> Any:
        return self.base.distribution(obs, features)

    def execute(
        self, action: Tensor, obs: Tensor, features: Tensor | None
    ) -> tuple[Tensor, Tensor]:
        self.penalties += 1
        return torch.ones_like(action), torch.full(action.shape, -0.5)

    def param_groups(self, lr: float) -> list[dict[str, Any]]:
        return [
            {"params": list(self.base.parameters())},
            {"params": [self.extra], "lr": lr / 10},
        ]


def test_the_buffer_stores_the_sample_and_the_environment_gets_the_executed_action() -> None:
    envs: list[Counter] = []

    def make() -> gym.Env:
        envs.append(Counter(end=1000))
        return envs[-1]

    policy = Shielded()
    agent = PPO(make, PPOConfig(total_steps=64, n_envs=1, n_steps=64, seed=0), policy=policy)
    assert [g["lr"] for g in agent.optimizer.param_groups] == [2.5e-4, 2.5e-5, 2.5e-4]
    with torch.no_grad():
        agent.collect()
    stored = agent.buffer.actions[:, 0]
    assert set(stored.tolist()) == {0, 1}  # the policy's own samples
    assert set(envs[0].received) == {1}  # what the shield executed
    assert torch.allclose(agent.buffer.rewards, torch.full((64, 1), 0.5))
    assert policy.penalties == 64
    # The log-prob stored is the sample's under the policy's distribution.
    with torch.no_grad():
        dist = policy.distribution(agent.buffer.obs[:, 0])
        assert torch.allclose(agent.buffer.log_probs[:, 0], dist.log_prob(stored))
    agent.close()


def test_named_features_reach_the_buffer() -> None:
    names = ("pole_angle", "cart_velocity")
    cfg = PPOConfig(total_steps=32, n_envs=2, n_steps=16, seed=0)
    agent = PPO("fuzzc/DriftCartPole-v0", cfg, feature_names=names)
    with torch.no_grad():
        agent.collect()
    features, obs = agent.buffer.features, agent.buffer.obs
    assert features is not None and features.shape == (16, 2, 2)
    # DriftCartPole's observation is (x, x_dot, theta, theta_dot).
    assert torch.allclose(features[..., 0], obs[..., 2])
    assert torch.allclose(features[..., 1], obs[..., 1])
    agent.close()


# ---- configuration errors ---------------------------------------------------------------------
def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="less than one rollout"):
        PPOConfig(total_steps=100, n_envs=4, n_steps=128)
    with pytest.raises(ValueError, match="n_epochs must be at least 1"):
        PPOConfig(n_epochs=0)

    class MultiAction(Counter):
        action_space = spaces.MultiDiscrete([2, 2])

    with pytest.raises(ValueError, match="Discrete or Box"):
        PPO(MultiAction, PPOConfig(total_steps=8, n_envs=1, n_steps=8))


# ---- determinism, async, checkpoints, resuming --------------------------------------------------
SMALL = {"total_steps": 2_048, "n_envs": 4, "n_steps": 64, "n_epochs": 2, "minibatch_size": 64}


def run(cfg: PPOConfig, **learn: Any) -> tuple[PPO, list[dict[str, Any]]]:
    agent = PPO("CartPole-v1", cfg)
    rows: list[dict[str, Any]] = []
    agent.learn(rows.append, **learn)
    agent.close()
    return agent, rows


def comparable(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in row.items() if k != "steps_per_second"} for row in rows]


def test_same_seed_same_run_other_seed_other_run() -> None:
    a, rows_a = run(PPOConfig(seed=3, **SMALL))
    b, rows_b = run(PPOConfig(seed=3, **SMALL))
    c, _ = run(PPOConfig(seed=4, **SMALL))
    # Two learners alive at once draw from their own streams: building the second before the
    # first learns changes neither run, and a callback's draws change nothing either.
    d, e = (
        PPO("CartPole-v1", PPOConfig(seed=3, **SMALL)),
        PPO("CartPole-v1", PPOConfig(seed=3, **SMALL)),
    )
    d.learn(lambda row: torch.rand(3))
    e.learn()
    assert all(torch.equal(x, y) for x, y in zip(parameters(a), parameters(d), strict=True))
    assert all(torch.equal(x, y) for x, y in zip(parameters(a), parameters(e), strict=True))
    assert all(torch.equal(x, y) for x, y in zip(parameters(a), parameters(b), strict=True))
    assert str(comparable(rows_a)) == str(comparable(rows_b))  # nan-safe comparison
    assert not all(torch.equal(x, y) for x, y in zip(parameters(a), parameters(c), strict=True))


def test_async_envs_give_the_same_run_as_sync_envs() -> None:
    sync, _ = run(PPOConfig(seed=1, **{**SMALL, "total_steps": 512}))
    asynchronous, _ = run(PPOConfig(seed=1, async_envs=True, **{**SMALL, "total_steps": 512}))
    pairs = zip(parameters(sync), parameters(asynchronous), strict=True)
    assert all(torch.equal(x, y) for x, y in pairs)


def test_checkpoint_loads_with_weights_only_and_refuses_another_config(tmp_path: Path) -> None:
    agent, _ = run(PPOConfig(seed=0, **{**SMALL, "total_steps": 512}), checkpoint=tmp_path / "c.pt")
    state = torch.load(tmp_path / "c.pt", weights_only=True)
    assert state["algo"] == "ppo" and state["iteration"] == 2
    assert torch.equal(state["policy"]["logits.weight"], agent.policy.logits.weight)
    other = PPO("CartPole-v1", PPOConfig(seed=1, **{**SMALL, "total_steps": 512}))
    with pytest.raises(ValueError, match="another PPOConfig"):
        other.load(tmp_path / "c.pt")
    other.close()


CHILD = """
import sys, time
from fuzzc.agents.ppo import PPO, PPOConfig
cfg = PPOConfig(seed=5, **{small})
agent = PPO("CartPole-v1", cfg)
def report(row):
    print(row["step"], flush=True)
    time.sleep(0.15)  # slow enough for the parent to kill it mid-run
agent.learn(report, checkpoint=sys.argv[1], checkpoint_every=512)
"""


def test_a_killed_run_resumes_to_the_unbroken_runs_result(tmp_path: Path) -> None:
    checkpoint = tmp_path / "run.pt"
    child = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(CHILD.format(small=SMALL)), str(checkpoint)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert child.stdout is not None
    for line in child.stdout:
        if int(line) >= 1_280:  # past the checkpoint at 1,024, before the one at 1,536
            os.kill(child.pid, signal.SIGKILL)
            break
    child.wait()
    assert child.returncode == -signal.SIGKILL
    assert load_checkpoint(checkpoint)["iteration"] == 4  # the last checkpoint: 1,024 steps

    cfg = PPOConfig(seed=5, **SMALL)
    resumed = PPO("CartPole-v1", cfg).load(checkpoint)
    rows_resumed: list[dict[str, Any]] = []
    resumed.learn(rows_resumed.append, checkpoint=checkpoint, checkpoint_every=512)
    unbroken, rows_unbroken = run(cfg, checkpoint=tmp_path / "other.pt", checkpoint_every=512)

    assert [r["step"] for r in rows_resumed] == list(range(1_280, 2_049, 256))
    assert str(comparable(rows_resumed)) == str(comparable(rows_unbroken[4:]))
    pairs = zip(parameters(resumed), parameters(unbroken), strict=True)
    assert all(torch.equal(x, y) for x, y in pairs)
    assert math.isfinite(rows_resumed[-1]["value_loss"])


def test_a_checkpoint_saved_before_groups_were_merged_loads_into_the_merged_optimiser(
    tmp_path: Path,
) -> None:
    # Until 2026-12-15 a fused PPO kept the actor, the rules and the critic in three groups;
    # now the actor and the critic (same settings) share one. Such a run must still resume.
    from fuzzc.agents.train import TrainConfig, build_agent
    from fuzzc.api import load_system

    rules = load_system(Path(__file__).resolve().parents[2] / "rules" / "control.fz")
    config = TrainConfig(
        env_id="fuzzc/DriftCartPole-v0",
        out=tmp_path / "run",
        algo="ppo",
        steps=128,
        n_envs=2,
        fuzzy_lr=1e-4,
        learner={"n_steps": 64},
    )
    first = build_agent(config, rules).learner
    first.learn()
    state = first.state_dict()
    merged = state["optimizer"]
    assert len(merged["param_groups"]) == 2  # actor + critic, then the rules
    n_actor = sum(1 for p in first.policy.actor.parameters() if p.requires_grad)
    both, fuzzy = merged["param_groups"]
    actor, critic = both["params"][:n_actor], both["params"][n_actor:]
    order = [*actor, *fuzzy["params"], *critic]  # the old layout's flat order
    new_index = {old: i for i, old in enumerate(order)}
    settings = {k: v for k, v in both.items() if k != "params"}
    old_groups = [
        {**settings, "params": [new_index[i] for i in actor]},
        {**{k: v for k, v in fuzzy.items() if k != "params"},
         "params": [new_index[i] for i in fuzzy["params"]]},
        {**settings, "params": [new_index[i] for i in critic]},
    ]  # fmt: skip
    old = {"state": {new_index[i]: s for i, s in merged["state"].items()},
           "param_groups": old_groups}  # fmt: skip
    torch.save({**state, "optimizer": old}, tmp_path / "old.pt")

    second = build_agent(config, rules).learner
    second.load(tmp_path / "old.pt")
    params = [p for group in first.optimizer.param_groups for p in group["params"]]
    loaded = [p for group in second.optimizer.param_groups for p in group["params"]]
    assert len(params) == len(loaded)
    for p, q in zip(params, loaded, strict=True):
        a, b = first.optimizer.state[p], second.optimizer.state[q]
        assert torch.equal(a["exp_avg"], b["exp_avg"]) and torch.equal(a["step"], b["step"])

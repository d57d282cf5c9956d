"""The shipped rule files are real controllers on shift-free settings (small budgets here;
the full figures come from `fuzzc run` with more episodes)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fuzzc.agents.episodes import run_rules
from fuzzc.api import parse_text

RULES = Path(__file__).resolve().parents[2] / "rules"


def load(name: str):  # type: ignore[no-untyped-def]
    path = RULES / name
    return parse_text(path.read_text(), str(path))


# Pass marks sit at the measured figure less the spread over seed sets (episodes e from seed S
# are seeds S..S+e-1), measured with `run_rules` as in these tests:
# - cart-pole, 4 episodes: 500.0 steps (the limit) for seeds 0, 100, 200;
# - navigation, 40 episodes, the supervisory block acting as a role: success 0.825 (seed 0, the
#   README's figure), over ten seed sets (0, 40, 80, 100, 140, 200, 300, ..., 600) 0.80 to 0.975,
#   mean 0.88 (every block blended as one controller, `roles=False`: 0.90 at seed 0, 0.775 to
#   0.925, mean 0.86);
# - cluster, 10 episodes: SLA violations 0.69% (seed 0, the README's 0.7%), over nine seed sets
#   0.38% to 0.90%;
# - pendulum, 4 episodes: failure 0.0 and upright fraction 0.80 to 0.90 over eight seed sets;
# - lane keeping, 4 episodes: failure 0.0, mean |offset| 0.145 to 0.230 m over eight seed sets;
# - highway, one 10-step episode: no crash, mean speed 21.8 to 25.0 m/s over four seeds.


def test_cartpole_rules_balance_for_the_whole_episode() -> None:
    summary = run_rules(load("control.fz"), episodes=4, seed=100).summary()
    assert summary["length"][0] == 500.0 and summary["failure"][0] == 0.0


def test_navigation_rules_reach_the_goal_as_often_as_measured() -> None:
    summary = run_rules(load("nav.fz"), episodes=40, seed=100).summary()
    assert summary["success"][0] >= 0.8  # 0.90 for this seed set (0.925 blended)


def test_cluster_rules_keep_sla_violations_near_the_measured_rate() -> None:
    summary = run_rules(load("cluster.fz"), episodes=10, seed=100).summary()
    assert summary["sla_violation_rate"][0] < 0.012  # 0.83% for this seed set


@pytest.mark.parametrize(
    ("name", "metric", "low", "high"),
    [
        ("control_force.fz", "length", 500.0, 500.0),
        ("pendulum.fz", "upright_fraction", 0.75, 1.0),
        ("steer.fz", "mean_abs_offset", 0.0, 0.3),
    ],
)
def test_control_rules_never_fail(name: str, metric: str, low: float, high: float) -> None:
    summary = run_rules(load(name), episodes=4, seed=100).summary()
    assert summary["failure"][0] == 0.0
    assert low <= summary[metric][0] <= high


def test_highway_rules_drive_one_episode_without_crashing() -> None:
    pytest.importorskip("highway_env")
    # highway-env steps at tens per second here: a 10-step episode keeps this test short.
    report = run_rules(
        load("highway.fz"), episodes=1, seed=100, env_kwargs={"config": {"duration": 10}}
    )
    assert report.summary()["length"][0] == 10
    assert report.summary()["crash"][0] == 0.0
    assert report.summary()["mean_speed"][0] > 20.0  # 21.8 for this seed


CONTROLLERS = {
    "control.fz": "fuzzc/DriftCartPole-v0",
    "control_force.fz": "fuzzc/DriftCartPoleContinuous-v0",
    "nav.fz": "fuzzc/DynamicNav-v0",
    "cluster.fz": "fuzzc/ClusterAlloc-v0",
    "pendulum.fz": "fuzzc/DriftPendulum-v0",
    "steer.fz": "fuzzc/LaneKeep-v0",
    "highway.fz": "fuzzc/Highway-v0",
}


@pytest.mark.parametrize("name", CONTROLLERS)
def test_rule_files_pass_the_checker_without_warnings(name: str) -> None:
    check = pytest.importorskip("fuzzc.language.check")
    system = load(name)
    assert system.environment == CONTROLLERS[name]
    assert [d.render() for d in check.check(system)] == []


def test_highway_rules_bring_a_turned_car_back_to_its_lane() -> None:
    pytest.importorskip("highway_env")
    import gymnasium as gym

    from fuzzc.agents.controller import RuleController

    env = gym.make("fuzzc/Highway-v0")
    controller = RuleController.build(load("highway.fz"), "fuzzc/Highway-v0", env.action_space)
    env.reset(seed=0)
    env.unwrapped.sim.vehicle.heading = 0.04  # about 2 degrees off the lane
    info = env.unwrapped._info("")
    offsets = []
    for _ in range(8):
        _, _, terminated, _, info = env.step(controller.act(info["features"]))
        assert not terminated
        offsets.append(abs(info["features"]["lane_offset"]))
    env.close()
    assert max(offsets) < 1.0 and offsets[-1] < 0.3

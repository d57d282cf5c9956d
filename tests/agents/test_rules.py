"""The shipped rule files are real controllers on shift-free settings (small budgets here;
the full figures come from `fuzzc run` with more episodes)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fuzzc.agents.controller import run_rules
from fuzzc.api import parse_text

RULES = Path(__file__).resolve().parents[2] / "rules"


def load(name: str):  # type: ignore[no-untyped-def]
    path = RULES / name
    return parse_text(path.read_text(), str(path))


def test_cartpole_rules_balance_for_200_steps() -> None:
    report = run_rules(load("control.fz"), episodes=4, seed=100)
    assert report.summary()["length"][0] >= 200


def test_navigation_rules_reach_the_goal_in_half_the_episodes() -> None:
    report = run_rules(load("nav.fz"), episodes=8, seed=100)
    assert report.summary()["success"][0] >= 0.5


def test_cluster_rules_keep_sla_violations_below_30_percent() -> None:
    report = run_rules(load("cluster.fz"), episodes=2, seed=100)
    assert report.summary()["sla_violation_rate"][0] < 0.3


@pytest.mark.parametrize(
    ("name", "limit"),
    [("steer.fz", 0.0), ("pendulum.fz", 0.5), ("control_force.fz", 0.0)],
)
def test_control_rules_rarely_fail(name: str, limit: float) -> None:
    report = run_rules(load(name), episodes=4, seed=100)
    assert report.summary()["failure"][0] <= limit


def test_highway_rules_drive_one_episode_without_crashing() -> None:
    pytest.importorskip("highway_env")
    # highway-env steps at tens per second here: a 10-step episode keeps this test short.
    report = run_rules(
        load("highway.fz"), episodes=1, seed=100, env_kwargs={"config": {"duration": 10}}
    )
    assert report.summary()["length"][0] == 10
    assert report.summary()["crash"][0] == 0.0
    assert report.summary()["mean_speed"][0] > 15.0


CONTROLLERS = (
    "control.fz",
    "control_force.fz",
    "nav.fz",
    "cluster.fz",
    "pendulum.fz",
    "steer.fz",
    "highway.fz",
)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_rule_files_pass_the_checker_without_warnings(name: str) -> None:
    check = pytest.importorskip("fuzzc.language.check")
    system = load(name)
    assert system.environment is not None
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

"""Rules-only control: bindings, the safety section, action conversion, and real controllers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from gymnasium import spaces

from fuzzc.agents.controller import RuleController, bind, with_conditions
from fuzzc.agents.episodes import ShiftSplit, run_rules
from fuzzc.api import parse_text
from fuzzc.errors import FuzzcError

FORCE = """
system clipped
environment "fuzzc/DriftCartPoleContinuous-v0"
input angle [-1, 1] from pole_angle
    term low   z_shape(-1, 1)
    term high  s_shape(-1, 1)
end
output force [-1, 1] to action 0
    term full  constant(1)
    defuzzifier weighted_average takagi_sugeno
    default 0
end
rules push role advisory additive
    if angle is any then force is full
end
safety
    force <= 0.8
    gentle: if angle is high then force <= 0.2
end
"""


def test_conditional_constraint_applies_from_degree_one_half() -> None:
    system = parse_text(FORCE)
    controller = RuleController.build(system, "fuzzc/DriftCartPoleContinuous-v0")
    # s_shape(-1, 1) is 0.5 at 0: just below it the limit is off, at and above it is on.
    y = controller.outputs(torch.tensor([[-0.9], [-0.05], [0.0], [0.9]]))
    np.testing.assert_allclose(y[:, 0].numpy(), [0.8, 0.8, 0.2, 0.2])


def test_condition_degrees_come_from_the_compiler() -> None:
    from fuzzc.compiler.compile import compile_system

    system = parse_text(FORCE)
    module = compile_system(with_conditions(system))
    y = module(torch.tensor([[-1.0], [0.0], [0.5], [1.0]]))
    assert y.shape == (4, 2)
    np.testing.assert_allclose(y[:, 1].detach().numpy(), [0.0, 0.5, 0.875, 1.0], atol=1e-6)


def test_unknown_feature_is_located_with_a_hint() -> None:
    system = parse_text(FORCE.replace("from pole_angle", "from pole_angel"), "f.fz")
    with pytest.raises(FuzzcError) as err:
        bind(system, "fuzzc/DriftCartPoleContinuous-v0")
    assert "pole_angel" in err.value.message and err.value.span.line == 4
    assert "pole_angle" in err.value.hint


def test_action_index_beyond_the_environment_is_refused() -> None:
    system = parse_text(FORCE.replace("to action 0", "to action 1"), "f.fz")
    with pytest.raises(FuzzcError, match="1 action dimension"):
        bind(system, "fuzzc/DriftCartPoleContinuous-v0")


def test_unknown_environment_suggests_the_closest() -> None:
    with pytest.raises(FuzzcError) as err:
        bind(parse_text(FORCE), "fuzzc/DriftCartpole-v0")
    assert "DriftCartPole-v0" in err.value.hint


def test_discrete_actions_are_rounded_and_clipped() -> None:
    controller = RuleController.build(
        parse_text(FORCE), "fuzzc/DriftCartPoleContinuous-v0", action_space=spaces.Discrete(2)
    )
    assert controller._to_action(np.array([0.8])) == 1
    assert controller._to_action(np.array([0.3])) == 0
    assert controller._to_action(np.array([-3.0])) == 0
    assert isinstance(controller.act({"pole_angle": 0.0, "other": 1.0}), int)


def test_box_actions_are_clipped_into_the_space() -> None:
    space = spaces.Box(-0.5, 0.5, shape=(1,), dtype=np.float32)
    controller = RuleController.build(
        parse_text(FORCE), "fuzzc/DriftCartPoleContinuous-v0", action_space=space
    )
    action = controller.act({"pole_angle": -1.0})
    assert action.dtype == np.float32 and action.tolist() == [0.5]


def test_safety_on_an_unknown_output_is_refused() -> None:
    system = parse_text(FORCE.replace("    force <= 0.8", "    forse <= 0.8"), "f.fz")
    with pytest.raises(FuzzcError) as err:
        RuleController.build(system, "fuzzc/DriftCartPoleContinuous-v0")
    assert "forse" in err.value.message and err.value.hint == "did you mean 'force'?"


def test_run_needs_an_environment_and_episodes() -> None:
    system = parse_text(FORCE.replace('environment "fuzzc/DriftCartPoleContinuous-v0"', ""))
    with pytest.raises(FuzzcError, match="--env"):
        run_rules(system, episodes=1)
    with pytest.raises(FuzzcError, match="--episodes"):
        run_rules(parse_text(FORCE), episodes=0)


def test_run_is_reproducible_and_reports_every_episode() -> None:
    system = parse_text(FORCE)
    first = run_rules(system, episodes=3, seed=4)
    second = run_rules(system, episodes=3, seed=4)
    np.testing.assert_equal(first.episodes, second.episodes)  # NaN equals NaN here
    assert len(first.episodes) == 3
    mean, std, count = first.summary()["failure"]
    assert mean == 1.0 and std == 0.0 and count == 3  # pushing right always drops the pole


def test_shift_split_separates_rewards_at_the_first_shifted_step() -> None:
    split = ShiftSplit()
    for reward, level, event in [
        (1.0, 0.0, ""),
        (3.0, 0.0, ""),
        (0.0, 0.0, "push"),
        (2.0, 0.0, ""),
    ]:
        split.add(reward, {"drift_level": level, "shift_event": event})
    assert split.metrics() == {"reward_before_shift": 2.0, "reward_after_shift": 1.0}
    unshifted = ShiftSplit()
    unshifted.add(1.0, {"drift_level": 0.0, "shift_event": ""})
    assert math.isnan(unshifted.metrics()["reward_after_shift"])


def test_runs_with_a_shift_report_before_and_after() -> None:
    system = parse_text(FORCE)
    report = run_rules(system, episodes=1, shift="drift", env_kwargs={"max_steps": 5})
    assert "reward_after_shift" in report.episodes[0]
    assert "reward_after_shift" not in run_rules(system, episodes=1).episodes[0]
    with pytest.raises(FuzzcError, match="--shift"):
        run_rules(system, episodes=1, shift="sudden")


def test_act_vector_drives_a_vector_env() -> None:
    import gymnasium as gym

    system = parse_text(FORCE)
    envs = gym.make_vec("fuzzc/DriftCartPoleContinuous-v0", num_envs=3)
    controller = RuleController.build(
        system, "fuzzc/DriftCartPoleContinuous-v0", envs.single_action_space
    )
    _, info = envs.reset(seed=0)
    actions = controller.act_vector(info["features"])
    assert actions.shape == (3, 1) and envs.action_space.contains(actions.astype(np.float32))
    envs.step(actions.astype(np.float32))
    envs.close()


def test_run_leaves_the_torch_thread_count_as_it_was() -> None:
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        run_rules(parse_text(FORCE), episodes=1, env_kwargs={"max_steps": 3})
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_apply_safety_clips_in_order_and_passes_gradients_where_unclipped() -> None:
    from fuzzc.agents.controller import Limit, apply_safety

    y = torch.tensor([[0.9, -2.0], [0.1, 0.5]], requires_grad=True)
    degrees = torch.tensor([[0.7], [0.2]])
    limits = [Limit(0, -1.0, 0.5, 0), Limit(1, -1.0, 1.0, None), Limit(1, -0.5, 1.0, None)]
    out = apply_safety(y, degrees, limits)
    assert out.tolist() == [[0.5, -0.5], [pytest.approx(0.1), 0.5]]
    out.sum().backward()
    assert y.grad.tolist() == [[0.0, 0.0], [1.0, 1.0]]


def test_on_step_reports_steps_and_finished_episodes() -> None:
    seen: list[tuple[int, int]] = []
    run_rules(parse_text(FORCE), episodes=2, seed=0, on_step=lambda s, f: seen.append((s, f)))
    assert seen[0][0] == 1 and [s for s, _ in seen] == list(range(1, len(seen) + 1))
    assert seen[-1][1] == 2 and all(a[1] <= b[1] for a, b in zip(seen, seen[1:], strict=False))

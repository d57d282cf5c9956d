"""Re-measure the experiments' calibration: each task of tasks.toml, rules alone, without and
with its shift (and, with --drl, a DRL-only run at the task's budget).

    python benchmarks/calibrate.py                       # every task, 20 episodes x 2 seed sets
    python benchmarks/calibrate.py --select nav cluster --episodes 40
    python benchmarks/calibrate.py --kinds none drift abrupt both
    python benchmarks/calibrate.py --drl --drl-steps 10000   # also train DRL-only once per task
    python benchmarks/calibrate.py --reference               # and hand-written reference laws

The reference laws (cart-pole, pendulum, lane keeping) are not learners and not rule files: they
show that a calibrated task can still be solved by a better controller than the shipped rules.
The calibration is documented in docs/environments.md ("Calibration for the experiments"); the
task tables' format in docs/experiments.md. Each rules-alone figure is the mean over one seed
set's episodes (episode i reset with seed S + i); two seed sets show how far 20 episodes move.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import tomllib

ROOT = Path(__file__).resolve().parent.parent
TASKS = ROOT / "examples" / "experiments" / "tasks.toml"


def read_tasks(path: Path) -> dict[str, dict[str, Any]]:
    """The `[tasks.<name>]` tables, rule paths made absolute (they are relative to the file)."""
    with path.open("rb") as handle:
        tasks = tomllib.load(handle).get("tasks", {})
    for task in tasks.values():
        if "rules" in task:
            task["rules"] = (path.parent / task["rules"]).resolve()
    return tasks


def metric_names(task: dict[str, Any]) -> list[str]:
    names = list(task.get("metrics", [task["metric"]]))
    return names if task["metric"] in names else [task["metric"], *names]


def fmt(value: float) -> str:
    return "-" if value is None or math.isnan(value) else f"{value:.3f}"


def rules_alone(
    task: dict[str, Any], kind: str, episodes: int, seed: int
) -> tuple[dict[str, float], float]:
    """Mean of each metric over `episodes` rules-only episodes, and the steps per second."""
    from fuzzc.agents.episodes import run_rules
    from fuzzc.language.source import load_system

    system = load_system(task["rules"])
    start = time.perf_counter()
    report = run_rules(
        system, task["env"], episodes=episodes, seed=seed, shift=kind,
        env_kwargs=task.get("env_kwargs", {}),
    )  # fmt: skip
    elapsed = time.perf_counter() - start
    summary = report.summary()
    steps = sum(e["length"] for e in report.episodes)
    return {name: summary.get(name, (math.nan,))[0] for name in metric_names(task)}, steps / elapsed


def cartpole_law(features: dict[str, float], env: Any) -> Any:
    """Bang-bang on a linear state feedback: push towards sign(K . state)."""
    f = features
    s = (
        0.5 * f["cart_position"]
        + 1.0 * f["cart_velocity"]
        + 20.0 * f["pole_angle"]
        + 3.0 * f["angular_velocity"]
    )
    return int(s > 0.0)


def pendulum_law(features: dict[str, float], env: Any) -> Any:
    """Energy pumping with the true length, a stiffer PD law (gain 12 against the rules' 6)
    within 0.6 rad of the top."""
    import numpy as np

    angle, velocity = features["angle"], features["angular_velocity"]
    if abs(angle) < 0.6:
        torque = -12.0 * angle - 2.5 * velocity
    else:
        energy = env.length * velocity**2 / (3.0 * env.gravity) + math.cos(angle)
        torque = (1.0 if velocity >= 0.0 else -1.0) if energy < 1.0 else 0.0
    return np.array([min(max(torque, -1.0), 1.0)], dtype=np.float32)


def lanekeep_law(features: dict[str, float], env: Any) -> Any:
    """The rules' tracking law with twice the offset gain and heading gain 4 (not 3)."""
    import numpy as np

    f = features
    steer = (
        -0.6 * f["lateral_offset"]
        - 4.0 * f["heading_error"]
        - 0.5 * f["yaw_rate"]
        + 27.0 * f["curvature"]
    )
    return np.array([min(max(steer, -1.0), 1.0)], dtype=np.float32)


REFERENCE_LAWS = {
    "fuzzc/DriftCartPole-v0": cartpole_law,
    "fuzzc/DriftPendulum-v0": pendulum_law,
    "fuzzc/LaneKeep-v0": lanekeep_law,
}


def reference_alone(task: dict[str, Any], kind: str, episodes: int, seed: int) -> dict[str, float]:
    """Mean of each metric over `episodes` episodes of the task's reference law."""
    import gymnasium as gym

    import fuzzc.agents.envs  # noqa: F401  (registers fuzzc/)
    from fuzzc.agents.envs.shifts import with_shift

    law = REFERENCE_LAWS[task["env"]]
    totals: dict[str, list[float]] = {}
    for i in range(episodes):
        env = gym.make(task["env"], **with_shift(task.get("env_kwargs", {}), kind))
        _, info = env.reset(seed=seed + i)
        while True:
            _, _, terminated, truncated, info = env.step(law(info["features"], env.unwrapped))
            if terminated or truncated:
                break
        for name in metric_names(task):
            value = info["metrics"].get(name, math.nan)
            if not math.isnan(value):
                totals.setdefault(name, []).append(value)
        env.close()
    return {
        name: sum(totals[name]) / len(totals[name]) if totals.get(name) else math.nan
        for name in metric_names(task)
    }


def drl_alone(
    task: dict[str, Any], steps: int, seed: int, episodes: int, kinds: list[str]
) -> tuple[dict[str, dict[str, float]], float]:
    """Train DRL-only once (no rules) and evaluate it under each kind; and training steps/s."""
    from fuzzc.agents.train import TrainConfig, evaluate_agent, load_run, train

    with tempfile.TemporaryDirectory() as tmp:
        config = TrainConfig(
            env_id=task["env"],
            out=Path(tmp) / "run",
            algo=task.get("algo", "ppo"),
            steps=steps,
            seed=seed,
            n_envs=task.get("n_envs", 4),
            shift=task.get("train_shift", "none"),
            eval_episodes=1,
            learner=task.get("learner", {}),
            env_kwargs=task.get("env_kwargs", {}),
        )
        start = time.perf_counter()
        train(config)
        elapsed = time.perf_counter() - start
        config, agent = load_run(config.out)
        results = {}
        for kind in kinds:
            evaluation = evaluate_agent(agent, config, episodes, 20_000 + 1_000 * seed, kind)
            metrics = evaluation["metrics"]
            results[kind] = {
                name: (metrics[name]["mean"] if metrics.get(name, {}).get("mean") is not None
                       else math.nan)
                for name in metric_names(task)
            }  # fmt: skip
    return results, steps / elapsed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=Path, default=TASKS, help="the tasks TOML")
    parser.add_argument("--select", nargs="*", help="task names (default: all)")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per seed set")
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1000], help="seed sets")
    parser.add_argument("--kinds", nargs="*", help="shift kinds (default: none and the task's)")
    parser.add_argument("--drl", action="store_true", help="also one DRL-only run per task")
    parser.add_argument("--drl-steps", type=int, help="its budget (default: the task's steps)")
    parser.add_argument("--drl-seed", type=int, default=0)
    parser.add_argument(
        "--reference", action="store_true", help="also the hand-written reference law, if any"
    )
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)  # as the experiment's workers run
    tasks = read_tasks(args.tasks)
    names = args.select or list(tasks)
    unknown = [n for n in names if n not in tasks]
    if unknown:
        print(f"{args.tasks}: no task {unknown[0]!r} (tasks: {', '.join(tasks)})", file=sys.stderr)
        return 2
    load = os.getloadavg()
    print(f"# calibrate: {' '.join(sys.argv)}")
    print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, {os.cpu_count()} CPUs")  # fmt: skip
    print(f"# rules alone: {args.episodes} episodes per seed set, seed sets {args.seeds}")
    print()
    print("| task | who | shift | " + "metric (seed sets) |" + " steps/s |")
    print("|---|---|---|---|---|")
    for name in names:
        task = tasks[name]
        kinds = args.kinds or ["none", task.get("shift", "both")]
        for kind in kinds:
            cells: dict[str, list[str]] = {}
            speeds = []
            for seed in args.seeds:
                means, speed = rules_alone(task, kind, args.episodes, seed)
                speeds.append(speed)
                for metric, value in means.items():
                    cells.setdefault(metric, []).append(fmt(value))
            text = ", ".join(f"{m} {' / '.join(v)}" for m, v in cells.items())
            print(f"| {name} | rules | {kind} | {text} | {sum(speeds) / len(speeds):.0f} |")
            sys.stdout.flush()
        if args.reference and task["env"] in REFERENCE_LAWS:
            for kind in kinds:
                cells = {}
                for seed in args.seeds:
                    for metric, value in reference_alone(task, kind, args.episodes, seed).items():
                        cells.setdefault(metric, []).append(fmt(value))
                text = ", ".join(f"{m} {' / '.join(v)}" for m, v in cells.items())
                print(f"| {name} | reference law | {kind} | {text} | |")
                sys.stdout.flush()
        if args.drl:
            steps = args.drl_steps or task["steps"]
            results, speed = drl_alone(task, steps, args.drl_seed, args.episodes, kinds)
            for kind, means in results.items():
                text = ", ".join(f"{m} {fmt(v)}" for m, v in means.items())
                who = f"{task.get('algo', 'ppo')} {steps} steps, seed {args.drl_seed}"
                print(f"| {name} | {who} | {kind} | {text} | {speed:.0f} (training) |")
                sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

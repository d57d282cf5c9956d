"""Steps per second of every fuzzc environment next to Gymnasium's CartPole-v1, same run.

    python benchmarks/bench_envs.py [--steps 20000] [--repeats 5] [--highway-steps 60]

Single process, environments made with `gymnasium.make` (so with Gymnasium's usual wrappers),
actions sampled beforehand so that sampling is not timed, resets counted in the time. The
environments are timed in turn, `repeats` rounds; the table shows each median and its ratio to
CartPole-v1's.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
from rich.console import Console
from rich.table import Table

import fuzzc.agents.envs  # noqa: F401  (registers fuzzc/)

BASELINE = "CartPole-v1"
FAST = (
    "fuzzc/DynamicNav-v0",
    "fuzzc/ClusterAlloc-v0",
    "fuzzc/DriftCartPole-v0",
    "fuzzc/DriftCartPoleContinuous-v0",
    "fuzzc/DriftPendulum-v0",
    "fuzzc/LaneKeep-v0",
)
TARGET = 20_000  # steps/s the issue asks of navigation, cluster and cart-pole


def steps_per_second(env_id: str, steps: int, seed: int = 0, **kwargs: object) -> float:
    env = gym.make(env_id, **kwargs)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--highway-steps", type=int, default=60, help="0 skips highway")
    parser.add_argument("--shift", default="both", help="shift kind for the fuzzc envs")
    args = parser.parse_args()

    env_ids = (BASELINE, *FAST)
    runs: dict[str, list[float]] = {env_id: [] for env_id in env_ids}
    # Round-robin over the environments, so a change in machine load hits all of them alike.
    for repeat in range(args.repeats):
        for env_id in env_ids:
            extra = {} if env_id == BASELINE else {"shift": args.shift}
            runs[env_id].append(steps_per_second(env_id, args.steps, seed=repeat, **extra))
    rows = [(env_id, statistics.median(rates)) for env_id, rates in runs.items()]
    if args.highway_steps > 0:
        runs = [steps_per_second("fuzzc/Highway-v0", args.highway_steps, seed=r) for r in range(3)]
        rows.append(("fuzzc/Highway-v0", statistics.median(runs)))

    baseline = rows[0][1]
    table = Table(title=f"Environment throughput (single process, shift={args.shift})")
    table.add_column("environment")
    table.add_column("steps/s (median)", justify="right")
    table.add_column(f"x {BASELINE}", justify="right")
    table.add_column(f">= {TARGET:,}", justify="center")
    for env_id, rate in rows:
        needs_target = env_id in FAST[:4]
        verdict = ("yes" if rate >= TARGET else "NO") if needs_target else ""
        table.add_row(env_id, f"{rate:,.0f}", f"{rate / baseline:.2f}", verdict)
    Console().print(table)
    repeats = f"{args.repeats} runs of {args.steps} steps; highway: 3 runs of {args.highway_steps}"
    Console().print(repeats)


if __name__ == "__main__":
    main()

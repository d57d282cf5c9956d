"""The hybrid agent's overhead: training steps per second with and without the fused rules.

    OMP_WAIT_POLICY=PASSIVE python benchmarks/bench_hybrid.py [--steps 4096] [--repeats 3]

Same environment, learner, settings and seed; the only difference is `--rules`. Reported: the
median steps/s of each (whole runs timed with time.perf_counter, environment steps included),
the median of the per-pair ratios hybrid / DRL-only (target: at least 0.9) and whether it is met,
with the load average at the start and the end. Pairs run back to back, alternating which goes
first, so a change in the machine's load hits both alike. `--clock cpu` times the runs by the
process's CPU time instead (what a shared, loaded machine disturbs least; the target is stated
for the wall clock on a quiet machine). `--split N` (PPO) prints the rollout's and the update's
CPU time per vector step of each learner over N alternating iterations. `--profile` prints
where a hybrid run's time goes instead (cProfile, the 25 costliest functions by own time).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from fuzzc.agents.train import TrainConfig, build_agent  # noqa: E402
from fuzzc.api import load_system  # noqa: E402

RULES = Path(__file__).resolve().parents[1] / "rules"
CASES = [
    ("fuzzc/DriftCartPole-v0", "ppo", "control.fz", 4, {}),
    ("fuzzc/DynamicNav-v0", "sac", "nav.fz", 1, {"learning_starts": 0, "batch_size": 256}),
]
TARGET = 0.9  # hybrid steps/s at least this share of the DRL-only agent's


def timed(config: TrainConfig, rules: Path | None, clock=time.perf_counter) -> float:  # type: ignore[no-untyped-def]
    agent = build_agent(config, load_system(rules) if rules else None)
    started = clock()
    agent.learner.learn()
    seconds = clock() - started
    agent.learner.close()
    return config.steps / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4096)
    parser.add_argument("--sac-steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--mode", default="exact", help="how the rules are compiled")
    parser.add_argument("--profile", action="store_true", help="where a hybrid run's time goes")
    parser.add_argument(
        "--no-learn-fuzzy",
        dest="learn_fuzzy",
        action="store_false",
        help="keep the rules as written (where a file marks `learn`, the hybrid also learns them)",
    )
    parser.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="time whole runs by the wall clock (default) or by this process's CPU time, "
        "which other work on a shared machine disturbs far less (sync environments only)",
    )
    parser.add_argument("--algo", choices=("ppo", "sac"), help="only this learner's case")
    parser.add_argument(
        "--split",
        type=int,
        metavar="ITERATIONS",
        help="PPO only: the rollout's and the update's CPU time per vector step, DRL-only and "
        "hybrid alternating iteration by iteration in one process (medians)",
    )
    args = parser.parse_args()
    clock = time.perf_counter if args.clock == "wall" else time.process_time
    torch.set_num_threads(1)
    table = Table(
        title=f"hybrid overhead (median of {args.repeats} pairs; rules "
        f"{'learning' if args.learn_fuzzy else 'as written'}; {args.clock} clock; load at the "
        f"start {os.getloadavg()[0]:.1f})"
    )
    columns = ("env", "algo", "steps", "DRL-only steps/s", "hybrid steps/s", "ratio", "≥ 0.9x")
    for column in columns:
        table.add_column(column, justify="left" if column in ("env", "algo") else "right")
    with tempfile.TemporaryDirectory() as scratch:
        for env_id, algo, rules, n_envs, learner in CASES:
            if args.algo and algo != args.algo:
                continue
            steps = args.sac_steps if algo == "sac" else args.steps
            config = TrainConfig(
                env_id=env_id,
                out=Path(scratch),
                algo=algo,
                steps=steps,
                n_envs=n_envs,
                mode=args.mode,
                learner=learner,
                learn_fuzzy=args.learn_fuzzy,
            )
            if args.profile:
                profile(config, RULES / rules)
                continue
            if args.split:
                if algo == "ppo":
                    split(config, RULES / rules, args.split)
                continue
            plain, fused, ratios = [], [], []
            for repeat in range(args.repeats):
                order = [None, RULES / rules] if repeat % 2 == 0 else [RULES / rules, None]
                speeds = {rules_: timed(config, rules_, clock) for rules_ in order}
                plain.append(speeds[None])
                fused.append(speeds[RULES / rules])
                ratios.append(fused[-1] / plain[-1])
            a, b = statistics.median(plain), statistics.median(fused)
            ratio = statistics.median(ratios)
            met = "yes" if ratio >= TARGET else "no"
            table.add_row(env_id, algo, str(steps), f"{a:,.0f}", f"{b:,.0f}", f"{ratio:.2f}x", met)
    if not args.profile and not args.split:
        Console(width=160).print(table)
        print(f"load average at the end {os.getloadavg()[0]:.1f}")


def split(config: TrainConfig, rules: Path, iterations: int) -> None:
    """Per vector step, by CPU time: rollout and update of each learner, one iteration of each
    in turn (the order alternating), and the median of the per-iteration ratios."""
    steps = config.n_envs * 128 * (iterations + 1)
    config = replace(config, steps=max(config.steps, steps))
    learners = {
        name: build_agent(config, load_system(rules) if name == "hybrid" else None).learner
        for name in ("DRL-only", "hybrid")
    }
    times: dict[str, dict[str, list[float]]] = {n: {"rollout": [], "update": []} for n in learners}
    ratios = []
    for i in range(iterations):
        total = {}
        for name in list(learners) if i % 2 == 0 else list(learners)[::-1]:
            learner = learners[name]
            per_step = learner.rollout_steps / config.n_envs
            with learner.random.active():
                started = time.process_time()
                with torch.inference_mode():
                    learner.collect()
                collected = time.process_time()
                learner.update(learner.config.clip_coef)
                done = time.process_time()
            times[name]["rollout"].append((collected - started) / per_step * 1e6)
            times[name]["update"].append((done - collected) / per_step * 1e6)
            total[name] = done - started
        ratios.append(total["DRL-only"] / total["hybrid"])
    for name, parts in times.items():
        print(
            f"{name}: rollout {statistics.median(parts['rollout']):.0f} us, update "
            f"{statistics.median(parts['update']):.0f} us per vector step (CPU time, median)"
        )
    print(
        f"{config.env_id} {config.algo}: hybrid / DRL-only speed {statistics.median(ratios):.2f}x "
        f"(median of {iterations} iterations each; load {os.getloadavg()[0]:.1f})"
    )


def profile(config: TrainConfig, rules: Path) -> None:
    import cProfile
    import pstats

    agent = build_agent(config, load_system(rules))
    profiler = cProfile.Profile()
    profiler.enable()
    agent.learner.learn()
    profiler.disable()
    agent.learner.close()
    print(f"{config.env_id} {config.algo} with {rules.name}, {config.steps} steps:")
    pstats.Stats(profiler).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()

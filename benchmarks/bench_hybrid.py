"""The hybrid agent's overhead: training steps per second with and without the fused rules.

    OMP_WAIT_POLICY=PASSIVE python benchmarks/bench_hybrid.py [--steps 4096] [--repeats 3]

Same environment, learner, settings and seed; the only difference is `--rules`. Reported: the
median steps/s of each (whole runs timed with time.perf_counter, environment steps included),
the median of the per-pair ratios hybrid / DRL-only (target: at least 0.9) and whether it is met,
with the load average at the start and the end. Pairs run back to back, alternating which goes
first, so a change in the machine's load hits both alike. `--profile` prints where a hybrid
run's time goes instead (cProfile, the 25 costliest functions by own time).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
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


def timed(config: TrainConfig, rules: Path | None) -> float:
    agent = build_agent(config, load_system(rules) if rules else None)
    started = time.perf_counter()
    agent.learner.learn()
    seconds = time.perf_counter() - started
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
    args = parser.parse_args()
    torch.set_num_threads(1)
    table = Table(
        title=f"hybrid overhead (median of {args.repeats} pairs; rules "
        f"{'learning' if args.learn_fuzzy else 'as written'}; load at the start "
        f"{os.getloadavg()[0]:.1f})"
    )
    columns = ("env", "algo", "steps", "DRL-only steps/s", "hybrid steps/s", "ratio", "≥ 0.9x")
    for column in columns:
        table.add_column(column, justify="left" if column in ("env", "algo") else "right")
    with tempfile.TemporaryDirectory() as scratch:
        for env_id, algo, rules, n_envs, learner in CASES:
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
            plain, fused, ratios = [], [], []
            for repeat in range(args.repeats):
                order = [None, RULES / rules] if repeat % 2 == 0 else [RULES / rules, None]
                speeds = {rules_: timed(config, rules_) for rules_ in order}
                plain.append(speeds[None])
                fused.append(speeds[RULES / rules])
                ratios.append(fused[-1] / plain[-1])
            a, b = statistics.median(plain), statistics.median(fused)
            ratio = statistics.median(ratios)
            met = "yes" if ratio >= TARGET else "no"
            table.add_row(env_id, algo, str(steps), f"{a:,.0f}", f"{b:,.0f}", f"{ratio:.2f}x", met)
    if not args.profile:
        Console(width=160).print(table)
        print(f"load average at the end {os.getloadavg()[0]:.1f}")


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

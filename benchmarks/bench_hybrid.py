"""The hybrid agent's overhead: training steps per second with and without the fused rules.

    OMP_WAIT_POLICY=PASSIVE python benchmarks/bench_hybrid.py [--steps 4096] [--repeats 3]

Same environment, learner, settings and seed; the only difference is `--rules`. Reported: the
median steps/s of each (whole runs timed with time.perf_counter, environment steps included),
and the ratio hybrid / DRL-only (target: at least 0.9). Pairs run interleaved, so a change in
the machine's load hits both alike.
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
    args = parser.parse_args()
    torch.set_num_threads(1)
    table = Table(
        title=f"hybrid overhead (median of {args.repeats}; load {os.getloadavg()[0]:.1f})"
    )
    for column in ("env", "algo", "steps", "DRL-only steps/s", "hybrid steps/s", "ratio"):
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
            )
            plain, fused = [], []
            for _ in range(args.repeats):
                plain.append(timed(config, None))
                fused.append(timed(config, RULES / rules))
            a, b = statistics.median(plain), statistics.median(fused)
            table.add_row(env_id, algo, str(steps), f"{a:,.0f}", f"{b:,.0f}", f"{b / a:.2f}x")
    Console(width=160).print(table)


if __name__ == "__main__":
    main()

"""Every role and fusion through `fuzzc train`, on the shipped rule files, at tiny budgets.

    python benchmarks/train_matrix.py [--steps 1024] [--out build/matrix]

Not a learning benchmark: it shows that each combination the issue names trains end to end
(rules compiled, fused, trained, exported, evaluated) or is refused with its reason, and prints
one row per run: the evaluation's return, the shield's share of steps and the seconds taken.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from fuzzc.agents.train import TrainConfig, train  # noqa: E402
from fuzzc.errors import FuzzcError  # noqa: E402

RULES = Path(__file__).resolve().parents[1] / "rules"
CASES = [
    ("fuzzc/DriftCartPole-v0", "ppo", "control.fz"),
    ("fuzzc/DriftPendulum-v0", "sac", "pendulum.fz"),
    ("fuzzc/DynamicNav-v0", "ppo", "nav.fz"),
    ("fuzzc/DynamicNav-v0", "sac", "nav.fz"),
    ("fuzzc/ClusterAlloc-v0", "ppo", "cluster.fz"),
]
VARIANTS = [
    (None, "additive"),
    (None, "multiplicative"),
    (None, "mixture"),
    (None, "selector"),
    ("gating", None),
    ("supervisory", None),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1024)
    parser.add_argument("--out", type=Path, default=Path("build/matrix"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    table = Table(title=f"fuzzc train: every role and fusion, {args.steps} steps each")
    for column in ("env", "algo", "rules", "role", "fusion", "result", "return", "shield", "s"):
        table.add_column(column, justify="right" if column in ("return", "shield", "s") else "left")
    for env_id, algo, rules in CASES:
        for role, fusion in VARIANTS:
            name = f"{env_id.split('/')[-1]}-{algo}-{role or 'advisory'}-{fusion or 'none'}"
            learner = {"learning_starts": 256, "batch_size": 64} if algo == "sac" else {}
            config = TrainConfig(
                env_id=env_id,
                out=args.out / name,
                algo=algo,
                rules=RULES / rules,
                role=role,
                fusion=fusion,
                steps=args.steps,
                n_envs=1 if algo == "sac" else 4,
                eval_episodes=3,
                learner=learner,
            )
            started = time.perf_counter()
            row = [env_id, algo, rules, role or "advisory", fusion or "-"]
            try:
                summary = train(config, force=True, argv=["benchmarks/train_matrix.py"])
            except FuzzcError as err:
                table.add_row(*row, f"refused: {err.message}", "", "", "")
                continue
            seconds = time.perf_counter() - started
            metrics = summary.evaluation["metrics"]
            table.add_row(
                *row,
                "trained",
                f"{metrics['return']['mean']:.2f}",
                f"{summary.evaluation['intervention_share']:.3f}",
                f"{seconds:.1f}",
            )
    Console(width=200).print(table)


if __name__ == "__main__":
    main()

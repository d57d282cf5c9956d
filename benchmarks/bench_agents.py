"""DRL-only learners against Stable-Baselines3: returns within a budget, and steps per second.

    OMP_WAIT_POLICY=PASSIVE python benchmarks/bench_agents.py                 # both, 5 seeds
    python benchmarks/bench_agents.py --algo ppo --seeds 5
    python benchmarks/bench_agents.py --algo sac --seeds 2 --impl ours --steps 5000

PPO on CartPole-v1 must reach a mean evaluation return of at least 475 within 50,000 steps in at
least 4 of 5 seeds; SAC on Pendulum-v1 at least -200 within 20,000 steps in at least 4 of 5.
Each seed trains fuzzc's learner and then Stable-Baselines3's with the same settings (the
rl-baselines3-zoo ones for these environments: network sizes, activations, initialisation,
hyperparameters, number of environments), one after the other so both see the same machine
load, and the table prints both learners' steps per second and their ratio (target: ours at
least 1.5x theirs, returns no worse).

Stable-Baselines3 is a benchmark-only dependency (`pip install stable-baselines3`), never a
runtime one; without it, `--impl ours` still runs.

Evaluation: every `--eval-every` steps (at the end of the first iteration at or past each
multiple) and at the end, `--eval-episodes` deterministic episodes on fresh environments seeded
10,000 + 100 * seed + i, the same for both learners, through the same function
(fuzzc.agents.common.evaluate). "Reached" is the first evaluation at or above the target.
Steps per second count training only: construction and evaluation time are left out for both.
Both run on one thread (torch.set_num_threads(1)), with passive OpenMP waiting.

Speed on a shared machine: a full run takes minutes, and the load other work puts on the machine
changes between one learner's run and the other's. `--speed-rounds K` adds K short paired runs
(`--speed-steps`, default 10,240 for PPO and 2,000 for SAC), alternating which learner goes
first, and prints the median of the per-round ratios, which such drift disturbs far less.
`--seeds 0` runs only those. `--interleaved N` (SAC) goes further: both learners side by side,
one step each in turns, N timed steps each, and the ratio of their low percentiles (see
`interleaved_sac_speed`).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads OpenMP

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import asdict, dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from fuzzc.agents.common import evaluate  # noqa: E402
from fuzzc.agents.ppo import PPO, PPOConfig  # noqa: E402
from fuzzc.agents.sac import SAC, SACConfig  # noqa: E402


@dataclass(frozen=True)
class Task:
    algo: str
    env_id: str
    steps: int
    target: float
    eval_every: int


TASKS = {
    "ppo": Task("ppo", "CartPole-v1", 50_000, 475.0, 5_000),
    "sac": Task("sac", "Pendulum-v1", 20_000, -200.0, 2_000),
}

# rl-baselines3-zoo's CartPole-v1 PPO: 8 envs, 32 steps, batch 256, 20 epochs, gamma 0.98,
# lambda 0.8, no entropy bonus, rate 1e-3 and clip range 0.2 both annealed linearly. Networks:
# SB3's default MlpPolicy (separate 64-64 tanh actor and critic, orthogonal initialisation,
# Adam eps 1e-5, value coefficient 0.5, gradient norm 0.5), which ours mirrors.
PPO_SETTINGS = {
    "n_envs": 8,
    "n_steps": 32,
    "minibatch_size": 256,
    "n_epochs": 20,
    "gamma": 0.98,
    "gae_lambda": 0.8,
    "learning_rate": 1e-3,
    "clip_coef": 0.2,
    "ent_coef": 0.0,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
    "hidden": (64, 64),
    "activation": "tanh",
}

# rl-baselines3-zoo's Pendulum-v1 SAC: rate 1e-3, otherwise SB3's defaults: 256-256 ReLU actor
# and twin critics, batch 256, tau 0.005, gamma 0.99, 100 random steps, one update per step,
# alpha tuned from 1 towards -dim(A).
SAC_SETTINGS = {
    "learning_rate": 1e-3,
    "buffer_size": 1_000_000,
    "batch_size": 256,
    "learning_starts": 100,
    "tau": 0.005,
    "gamma": 0.99,
    "updates_per_step": 1,
    "hidden": (256, 256),
    "alpha": 1.0,
}


@dataclass
class Result:
    algo: str
    impl: str
    seed: int
    steps: int
    train_seconds: float
    evaluations: list[tuple[int, float]] = field(default_factory=list)

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.train_seconds

    @property
    def best(self) -> float:
        return max(r for _, r in self.evaluations)

    @property
    def final(self) -> float:
        return self.evaluations[-1][1]

    def reached(self, target: float) -> int | None:
        return next((s for s, r in self.evaluations if r >= target), None)


class Evaluations:
    """Evaluates at the first report at or past each multiple of `every`; times itself."""

    def __init__(self, task: Task, seed: int, episodes: int, every: int) -> None:
        self.task, self.episodes, self.every = task, episodes, every
        self.eval_seed = 10_000 + 100 * seed
        self.next = every
        self.results: list[tuple[int, float]] = []
        self.seconds = 0.0

    def maybe(self, step: int, act: Callable[[torch.Tensor, Any], torch.Tensor]) -> None:
        if step >= self.next:
            self.now(step, act)
            while self.next <= step:
                self.next += self.every

    def now(self, step: int, act: Callable[[torch.Tensor, Any], torch.Tensor]) -> None:
        started = time.perf_counter()
        returns = evaluate(act, self.task.env_id, self.episodes, self.eval_seed)
        self.results.append((step, float(np.mean(returns))))
        self.seconds += time.perf_counter() - started


# ---------------------------------------------------------------------------------- fuzzc
def run_ours(task: Task, seed: int, steps: int, episodes: int, every: int) -> Result:
    if task.algo == "ppo":
        agent: PPO | SAC = PPO(
            task.env_id, PPOConfig(total_steps=steps, anneal_clip=True, seed=seed, **PPO_SETTINGS)
        )
    else:
        agent = SAC(task.env_id, SACConfig(total_steps=steps, seed=seed, **SAC_SETTINGS))
    evals = Evaluations(task, seed, episodes, every)
    started = time.perf_counter()
    if isinstance(agent, PPO):
        agent.learn(lambda m: evals.maybe(m["step"], agent.act))
    else:
        agent.learn(lambda m: evals.maybe(m["step"], agent.act), report_every=min(every, 1_000))
    elapsed = time.perf_counter() - started - evals.seconds
    if not evals.results or evals.results[-1][0] != agent.step:
        evals.now(agent.step, agent.act)
    agent.close()
    return Result(task.algo, "ours", seed, agent.step, elapsed, evals.results)


# ---------------------------------------------------------------------- Stable-Baselines3
def sb3_sac(env_id: str, seed: int) -> Any:
    """Stable-Baselines3's SAC with SAC_SETTINGS (the same as ours), on one environment."""
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.env_util import make_vec_env

    s = SAC_SETTINGS
    return SB3SAC(
        "MlpPolicy",
        make_vec_env(env_id, n_envs=1, seed=seed),
        learning_rate=s["learning_rate"],
        buffer_size=s["buffer_size"],
        batch_size=s["batch_size"],
        learning_starts=s["learning_starts"],
        tau=s["tau"],
        gamma=s["gamma"],
        train_freq=1,
        gradient_steps=s["updates_per_step"],
        ent_coef=f"auto_{s['alpha']}",
        policy_kwargs={"net_arch": list(s["hidden"])},
        seed=seed,
        device="cpu",
    )


def run_sb3(task: Task, seed: int, steps: int, episodes: int, every: int) -> Result:
    from stable_baselines3 import PPO as SB3PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    evals = Evaluations(task, seed, episodes, every)

    def act(obs: torch.Tensor, features: Any) -> torch.Tensor:
        return torch.as_tensor(model.predict(obs.numpy(), deterministic=True)[0])

    class AfterEachUpdate(BaseCallback):
        # A rollout starts right after the previous update: the policy evaluated there is the
        # one fuzzc's learner reports after its update.
        def _on_rollout_start(self) -> None:
            evals.maybe(self.num_timesteps, act)

        def _on_step(self) -> bool:
            return True

    if task.algo == "ppo":
        s = PPO_SETTINGS
        # Same number of whole iterations as ours (SB3 would otherwise run a partial extra one).
        steps = steps // (s["n_envs"] * s["n_steps"]) * s["n_envs"] * s["n_steps"]
        model: Any = SB3PPO(
            "MlpPolicy",
            make_vec_env(task.env_id, n_envs=s["n_envs"], seed=seed),
            n_steps=s["n_steps"],
            batch_size=s["minibatch_size"],
            n_epochs=s["n_epochs"],
            gamma=s["gamma"],
            gae_lambda=s["gae_lambda"],
            learning_rate=lambda progress: progress * s["learning_rate"],
            clip_range=lambda progress: progress * s["clip_coef"],
            ent_coef=s["ent_coef"],
            vf_coef=s["vf_coef"],
            max_grad_norm=s["max_grad_norm"],
            policy_kwargs={
                "net_arch": {"pi": list(s["hidden"]), "vf": list(s["hidden"])},
                "activation_fn": torch.nn.Tanh,
            },
            seed=seed,
            device="cpu",
        )
    else:
        model = sb3_sac(task.env_id, seed)
    torch.set_num_threads(1)
    started = time.perf_counter()
    model.learn(total_timesteps=steps, callback=AfterEachUpdate())
    elapsed = time.perf_counter() - started - evals.seconds
    if not evals.results or evals.results[-1][0] != model.num_timesteps:
        evals.now(model.num_timesteps, act)
    model.get_env().close()
    return Result(task.algo, "sb3", seed, model.num_timesteps, elapsed, evals.results)


# ------------------------------------------------------------------------------- reporting
def _load() -> str:
    """The 1, 5 and 15 minute load averages: on a shared machine each figure needs its load."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def print_row(result: Result, target: float) -> None:
    reached = result.reached(target)
    print(
        f"{result.algo:<5}{result.impl:<6}{result.seed:>5}{result.best:>10.1f}{result.final:>10.1f}"
        f"{reached if reached is not None else '-':>11}{result.train_seconds:>10.1f}"
        f"{result.steps_per_second:>10.0f}   load {_load()}",
        flush=True,
    )


def summarise(task: Task, results: list[Result], steps: int) -> dict[str, Any]:
    summary: dict[str, Any] = {"algo": task.algo, "env": task.env_id, "target": task.target}
    by_impl: dict[str, list[Result]] = {}
    for r in results:
        by_impl.setdefault(r.impl, []).append(r)
    print(f"\n{task.algo} on {task.env_id}, {steps:,} steps, target {task.target:g}:")
    for impl, rs in by_impl.items():
        passed = sum(r.reached(task.target) is not None for r in rs)
        speed = statistics.median(r.steps_per_second for r in rs)
        summary[impl] = {
            "seeds_reaching_target": passed,
            "seeds": len(rs),
            "median_steps_per_second": speed,
            "mean_best_return": float(np.mean([r.best for r in rs])),
            "mean_final_return": float(np.mean([r.final for r in rs])),
        }
        print(
            f"  {impl:<5} {passed}/{len(rs)} seeds reach the target (need 4 of 5); mean best "
            f"{summary[impl]['mean_best_return']:.1f}, mean final "
            f"{summary[impl]['mean_final_return']:.1f}; median {speed:,.0f} steps/s"
        )
    if "ours" in by_impl and "sb3" in by_impl:
        theirs = {r.seed: r for r in by_impl["sb3"]}
        ratios = [
            r.steps_per_second / theirs[r.seed].steps_per_second
            for r in by_impl["ours"]
            if r.seed in theirs
        ]
        ratio = (
            summary["ours"]["median_steps_per_second"] / summary["sb3"]["median_steps_per_second"]
        )
        summary["speed_ratio_of_medians"] = ratio
        summary["per_seed_ratios"] = ratios
        summary["median_per_seed_ratio"] = statistics.median(ratios)
        # Each seed's two runs are adjacent in time, so their ratio sees one machine load; the
        # medians over seeds mix loads that drift over the minutes the runs take.
        print(
            f"  speed ours / sb3: median of per-seed ratios {statistics.median(ratios):.2f}x "
            f"({', '.join(f'{x:.2f}' for x in ratios)}); ratio of medians {ratio:.2f}x; "
            "target >= 1.5x"
        )
    return summary


SPEED_STEPS = {"ppo": 10_240, "sac": 2_000}


def paired_speed(task: Task, rounds: int, steps: int) -> dict[str, Any]:
    """Short runs of both learners, alternating which goes first; the median per-round ratio."""
    print(f"{task.algo} speed, {rounds} paired rounds of {steps:,} steps (seed = round):")
    ratios = []
    for seed in range(rounds):
        order = [run_ours, run_sb3] if seed % 2 == 0 else [run_sb3, run_ours]
        speeds = {}
        for run in order:
            result = run(task, seed, steps, 1, 10**12)  # one evaluation, after the timing
            speeds[result.impl] = result.steps_per_second
        ratios.append(speeds["ours"] / speeds["sb3"])
        print(
            f"  round {seed}: ours {speeds['ours']:,.0f} steps/s, sb3 {speeds['sb3']:,.0f}, "
            f"ratio {ratios[-1]:.2f} (load {_load()})",
            flush=True,
        )
    median = statistics.median(ratios)
    print(f"  median ratio ours / sb3: {median:.2f}x (target >= 1.5x; load {_load()})")
    return {"algo": task.algo, "steps": steps, "ratios": ratios, "median_ratio": median}


def interleaved_sac_speed(steps: int, warmup: int = 500) -> dict[str, Any]:
    """SAC only: both learners built side by side, warmed up `warmup` steps, then stepped one
    environment step (and its update) at a time in turns, `steps` times each, each step timed.

    Load on a shared machine drifts over seconds; here both learners see the same drift within
    milliseconds of each other, and the low percentiles of each one's step times approach its
    cost on an idle machine. Stable-Baselines3's step is what its `learn` loop does per step
    (`collect_rollouts` for one step, then `train` for one gradient step), called directly.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class Nothing(BaseCallback):
        def _on_step(self) -> bool:
            return True

    s = SAC_SETTINGS
    ours = SAC("Pendulum-v1", SACConfig(total_steps=warmup + steps + 1, seed=0, **s))
    with ours.random.active():
        while ours.step < warmup:
            with torch.inference_mode():
                ours.collect()
            if ours.step > s["learning_starts"]:
                ours.update()

    def our_step() -> None:
        with ours.random.active():
            with torch.inference_mode():
                ours.collect()
            ours.update()

    model: Any = sb3_sac("Pendulum-v1", 0)
    torch.set_num_threads(1)
    model.learn(total_timesteps=warmup)
    _, callback = model._setup_learn(10**9, Nothing(), reset_num_timesteps=False)
    callback.on_training_start(locals(), globals())

    def their_step() -> None:
        model.collect_rollouts(
            model.env,
            callback=callback,
            train_freq=model.train_freq,
            replay_buffer=model.replay_buffer,
            action_noise=None,
            learning_starts=0,
            log_interval=None,
        )
        model.train(gradient_steps=s["updates_per_step"], batch_size=s["batch_size"])

    times: dict[str, list[float]] = {"ours": [], "sb3": []}
    runs = [("ours", our_step), ("sb3", their_step)]
    for i in range(steps):
        for name, run in runs if i % 2 == 0 else runs[::-1]:
            started = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - started)
    model.get_env().close()
    ours.close()

    def percentile(values: list[float], q: float) -> float:
        ordered = sorted(values)
        return ordered[round(q * (len(ordered) - 1))]

    print(f"sac interleaved speed, {steps:,} steps each after {warmup:,} of warm-up:")
    summary: dict[str, Any] = {"algo": "sac", "steps": steps, "warmup": warmup}
    for q in (0.1, 0.25, 0.5):
        mine, theirs = percentile(times["ours"], q), percentile(times["sb3"], q)
        summary[f"p{round(q * 100)}"] = {"ours_ms": mine * 1e3, "sb3_ms": theirs * 1e3}
        print(
            f"  p{round(q * 100):<3} ours {mine * 1e3:.2f} ms/step ({1 / mine:,.0f} steps/s), "
            f"sb3 {theirs * 1e3:.2f} ms/step ({1 / theirs:,.0f} steps/s): "
            f"ratio {theirs / mine:.2f}x"
        )
    per_pair = statistics.median(b / a for a, b in zip(times["ours"], times["sb3"], strict=True))
    summary["median_per_pair_ratio"] = per_pair
    print(f"  median per-pair ratio ours / sb3 {per_pair:.2f}x (target >= 1.5x; load {_load()})")
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=["ppo", "sac", "both"], default="both")
    parser.add_argument("--impl", choices=["both", "ours", "sb3"], default="both")
    parser.add_argument("--seeds", type=int, default=5, help="how many seeds (default 5)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None, help="override the step budget")
    parser.add_argument("--eval-every", type=int, default=None)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--speed-rounds", type=int, default=0, help="short paired speed runs")
    parser.add_argument("--speed-steps", type=int, default=None)
    parser.add_argument(
        "--interleaved",
        type=int,
        default=0,
        metavar="N",
        help="SAC only: N steps of each learner in turns, each timed (see interleaved_sac_speed)",
    )
    args = parser.parse_args()
    if args.seeds < 0 or (args.steps is not None and args.steps < 1) or args.speed_rounds < 0:
        parser.error("--seeds and --speed-rounds must be >= 0, --steps at least 1")
    if args.seeds == 0 and args.speed_rounds == 0 and args.interleaved == 0:
        parser.error("nothing to run: --seeds 0 needs --speed-rounds or --interleaved")
    if args.interleaved < 0 or (args.interleaved and args.algo != "sac"):
        parser.error("--interleaved takes a positive number of steps and --algo sac")
    torch.set_num_threads(1)

    algos = ["ppo", "sac"] if args.algo == "both" else [args.algo]
    impls = ["ours", "sb3"] if args.impl == "both" else [args.impl]
    report: dict[str, Any] = {
        "torch": torch.__version__,
        "load_average_at_start": os.getloadavg(),
        "summaries": [],
        "runs": [],
    }
    for algo in algos:
        task = TASKS[algo]
        steps = args.steps or task.steps
        every = args.eval_every or task.eval_every
        if args.seeds:
            header = f"{'algo':<5}{'impl':<6}{'seed':>5}{'best':>10}{'final':>10}"
            print(f"{header}{'reached_at':>11}{'train_s':>10}{'steps/s':>10}")
            results = []
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                for impl in impls:
                    run = run_ours if impl == "ours" else run_sb3
                    result = run(task, seed, steps, args.eval_episodes, every)
                    print_row(result, task.target)
                    results.append(result)
            report["summaries"].append(summarise(task, results, steps))
            report["runs"] += [asdict(r) for r in results]
            print()
        if args.speed_rounds:
            report["speed"] = report.get("speed", []) + [
                paired_speed(task, args.speed_rounds, args.speed_steps or SPEED_STEPS[algo])
            ]
            print()
    if args.interleaved:
        report["interleaved"] = interleaved_sac_speed(args.interleaved)
        print()
    report["load_average_at_end"] = os.getloadavg()
    print(f"load average at start {report['load_average_at_start']}, at end {os.getloadavg()}")
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()

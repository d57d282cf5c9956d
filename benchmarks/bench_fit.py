"""ANFIS benchmark (Jang 1993, example 1): fit z = sinc(x) * sinc(y), fuzzy rules vs an MLP.

    python benchmarks/bench_fit.py [--epochs 1000] [--seeds 0 1 2] [--lr 0.1] [--mlp-lr 0.03]

Training data: the paper's 121 points on an 11 x 11 grid of [-10, 10]^2; test data: a 40 x 40 grid
of cell midpoints, none of them a training point (examples/sinc/make_data.py). The fuzzy model is
examples/sinc/sinc.fz (16 first-order Takagi-Sugeno rules, 4 bells per input, 72 parameters),
trained by `fuzzc.api.fit` in smooth mode with its default regularisers; the baseline is an MLP
2-18-1 with tanh (73 parameters). Both use Adam on the full batch for the same number of epochs
with no validation split (the paper trains on all 121 points) and keep their best training
epoch. Learning rates: the best training RMSE of a sweep over {0.01, 0.03, 0.1} at 1000 epochs
(fuzzy 0.1, MLP 0.03). Each model runs once per seed, timed with time.perf_counter; the table
shows medians and the ratio of the fuzzy model's numbers to the MLP's from the same run. The
fuzzy fit starts from the rules' fixed parameters, so its seed only changes the order of the
rows (and with it the rounding of the full-batch sums, which compounds over epochs); the MLP's
seed also draws its initial weights. One torch thread.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import statistics
import time
from pathlib import Path

import torch
from rich.console import Console
from rich.table import Table

from fuzzc.api import load_system
from fuzzc.learning.fit import FitConfig, fit, make_dataset

ROOT = Path(__file__).resolve().parents[1]
SINC = ROOT / "examples" / "sinc"


def _sinc_data():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("make_data", SINC / "make_data.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.training_grid(), module.test_grid()


def rmse(prediction: torch.Tensor, target: torch.Tensor) -> float:
    return math.sqrt(float(torch.mean((prediction.reshape(-1) - target.reshape(-1)) ** 2)))


def run_fuzzy(train, test, epochs: int, lr: float, seed: int) -> dict[str, float]:  # type: ignore[no-untyped-def]
    system = load_system(SINC / "sinc.fz")
    data = make_dataset(system, ["x", "y", "z"], train.tolist(), ["z"])
    config = FitConfig(epochs=epochs, lr=lr, val_fraction=0.0, patience=epochs, seed=seed)
    start = time.perf_counter()
    result = fit(system, data, config)
    seconds = time.perf_counter() - start
    x_test = torch.tensor(test[:, :2], dtype=torch.float32)
    with torch.no_grad():
        prediction = result.module(x_test)
    parameters = sum(p.numel() for p in result.module.parameters() if p.requires_grad)
    return {
        "train": result.train_rmse,
        "test": rmse(prediction, torch.tensor(test[:, 2])),
        "seconds": seconds,
        "parameters": parameters,
    }


def run_mlp(train, test, epochs: int, lr: float, seed: int, hidden: int = 18) -> dict[str, float]:  # type: ignore[no-untyped-def]
    torch.manual_seed(seed)
    torch.set_num_threads(1)  # as fit runs (--threads 1): fit no longer leaves it set for us
    model = torch.nn.Sequential(
        torch.nn.Linear(2, hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, 1)
    )
    x = torch.tensor(train[:, :2], dtype=torch.float32) / 10.0  # inputs scaled to [-1, 1]
    y = torch.tensor(train[:, 2:], dtype=torch.float32)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    best, best_state = math.inf, None
    start = time.perf_counter()
    for _ in range(epochs):
        loss = torch.mean((model(x) - y) ** 2)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        with torch.no_grad():
            train_mse = float(torch.mean((model(x) - y) ** 2))
        if train_mse < best:
            best, best_state = train_mse, {k: v.clone() for k, v in model.state_dict().items()}
    seconds = time.perf_counter() - start
    assert best_state is not None
    model.load_state_dict(best_state)
    with torch.no_grad():
        prediction = model(torch.tensor(test[:, :2], dtype=torch.float32) / 10.0)
    return {
        "train": math.sqrt(best),
        "test": rmse(prediction, torch.tensor(test[:, 2])),
        "seconds": seconds,
        "parameters": sum(p.numel() for p in model.parameters()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=1000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--lr", type=float, default=0.1, help="Adam step size (fuzzy)")
    parser.add_argument("--mlp-lr", type=float, default=0.03)
    args = parser.parse_args()
    torch.set_num_threads(1)
    train, test = _sinc_data()

    runs: dict[str, list[dict[str, float]]] = {"fuzzy (sinc.fz)": [], "MLP 2-18-1": []}
    for seed in args.seeds:
        runs["fuzzy (sinc.fz)"].append(run_fuzzy(train, test, args.epochs, args.lr, seed))
        runs["MLP 2-18-1"].append(run_mlp(train, test, args.epochs, args.mlp_lr, seed))

    def median(name: str, key: str) -> float:
        return statistics.median(r[key] for r in runs[name])

    table = Table(
        title=f"sinc(x)*sinc(y): 121 training points, 1600 test points, {args.epochs} epochs, "
        f"seeds {args.seeds} (medians)"
    )
    columns = ("model", "params", "train RMSE", "test RMSE", "wall s", "test / MLP", "time / MLP")
    for column in columns:
        table.add_column(column, justify="left" if column == "model" else "right")
    baseline, baseline_time = median("MLP 2-18-1", "test"), median("MLP 2-18-1", "seconds")
    for name in runs:
        table.add_row(
            name,
            str(int(median(name, "parameters"))),
            f"{median(name, 'train'):.4f}",
            f"{median(name, 'test'):.4f}",
            f"{median(name, 'seconds'):.2f}",
            f"{median(name, 'test') / baseline:.2f}",
            f"{median(name, 'seconds') / baseline_time:.2f}",
        )
    console = Console()
    console.print(table)
    for name, results in runs.items():
        per_seed = ", ".join(f"{r['test']:.4f}" for r in results)
        console.print(f"{name}: test RMSE per seed {per_seed}")


if __name__ == "__main__":
    main()

"""Fitting benchmarks: fuzzc fit (each method) against an MLP of about the same size, one run.

    python benchmarks/bench_fit.py [--suite sinc mackey-glass plant plant3 sinc-validation]
        [--seeds 0 1 2] [--methods hybrid adam lbfgs] [--sinc-epochs 300] [--mg-epochs 2000]
        [--lbfgs-epochs 100]

Two problems from Jang's ANFIS paper (1993):

- sinc (example 1): z = sinc(x) * sinc(y); the paper's 121 training points on an 11 x 11 grid
  of [-10, 10]^2, all used for training (no validation split, as in the paper); test: a 40 x 40
  grid of cell midpoints (examples/sinc/make_data.py). Rules: examples/sinc/sinc.fz (16
  first-order rules, 4 bells per input). "adam (old default)" is the setting this benchmark
  used before the hybrid rule (Adam lr 0.1, constant, 1000 epochs). "hybrid (validated)" is
  the setting `--suite sinc-validation` picks without the test points (`SINC_VALIDATED`).
- sinc-validation: model selection for sinc on the 121 training points alone: each candidate
  setting fits 4/5 of them (`fit`'s seeded 20% validation split, seeds 0-4) for up to 1000
  epochs; the score at a budget of E epochs is the validation RMSE, pooled over the five splits,
  of the parameters that a fit without a validation split would return (the epoch of least
  training error among the first E). The test midpoints are never read.
- Mackey-Glass (example 3): the series of examples/mackey_glass/make_data.py, generated the
  way Jang's own program made the paper's data (4th-order Runge-Kutta, step 0.1, tau 17,
  x(0) = 1.2, zero history, the delayed value held over each step); inputs x(t-18), x(t-12),
  x(t-6), x(t), target x(t+6), t = 118 ... 1117: the first 500 rows train (fit's default 20%
  validation split is held out of them), the last 500 test. Rules: `fuzzc init --terms 2` on the
  training rows (2 Gaussians per input, 16 first-order rules, 112 learnable parameters with the
  rule weights). Error: NDEI, the test RMSE over the standard deviation of the test target;
  Jang reports 0.007.

Plant identification (Narendra and Parthasarathy 1990), series-parallel, generated in code:
800 training rows driven by u uniform on [-2, 2], 500 test rows driven by the paper's sinusoids;
rules from `fuzzc init` on the training rows; error: test NDEI.
- plant (example 2): y(k), y(k-1), u(k) -> y(k+1), 2 sets per input (8 rules), MLP 3-10-1;
- plant3 (example 3): y(k), u(k) -> y(k+1) = y/(1+y^2) + u^3, 3 sets per input (9 rules),
  MLP 2-12-1.
(The Box-Jenkins gas furnace series is not here: no package on PyPI that we found ships it.)

Each fuzzy row is `fuzzc.learning.fit` with its defaults except the method (and the epochs);
the MLP (tanh, one hidden layer, inputs standardised) trains with Adam on the full batch on the
same training rows, keeps its best validation epoch, and runs the same number of epochs.
"time to target" is the wall time until the validation RMSE (sinc: the training RMSE, there is
no validation split) first reaches the target given in the table's title. Medians over seeds;
the fuzzy seed changes the validation split and the row order, the MLP's also its weights. One
torch thread, time.perf_counter; the load average is printed before and after each table (the
machine may be shared: compare rows within one table, not across runs).
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import statistics
import time
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

import torch
from rich.console import Console
from rich.table import Table

from fuzzc.api import load_system
from fuzzc.errors import FuzzcError
from fuzzc.ir import FuzzySystem
from fuzzc.language.parser import parse
from fuzzc.learning.fit import FitConfig, fit, make_dataset, split
from fuzzc.learning.init import initial_rules

ROOT = Path(__file__).resolve().parents[1]
SINC = ROOT / "examples" / "sinc"
MACKEY_GLASS = ROOT / "examples" / "mackey_glass"
JANG_NDEI = 0.007
# sinc: what `--suite sinc-validation` picked: the least pooled validation RMSE over 5 splits
# of the training points at a budget of 500 epochs (the most whose wall time stays below the old
# setting's 1000 Adam epochs), among the settings that did not diverge within it
# (docs/learning.md has the table)
SINC_VALIDATED = {"method": "hybrid", "lr": 0.01, "schedule": "jang", "epochs": 500}
SINC_CANDIDATES = {
    "adam lr 0.1 constant (old default)": {"method": "adam", "lr": 0.1, "lr_final": 1.0},
    "hybrid lr 0.01 cosine (fit's default), 300 epochs": {"method": "hybrid", "epochs": 300},
    "hybrid lr 0.01 constant": {"method": "hybrid", "lr": 0.01, "lr_final": 1.0},
    "hybrid lr 0.03 constant": {"method": "hybrid", "lr": 0.03, "lr_final": 1.0},
    "hybrid lr 0.1 constant": {"method": "hybrid", "lr": 0.1, "lr_final": 1.0},
    "hybrid, Jang's step-size rule from 0.01": {"method": "hybrid", "lr": 0.01, "schedule": "jang"},
    "hybrid, Jang's step-size rule from 0.03": {"method": "hybrid", "lr": 0.03, "schedule": "jang"},
}


# ------------------------------------------------------------------------------------ data


def _example(folder: Path) -> ModuleType:
    """An example's make_data.py (the benchmark reads the same generator the example ships)."""
    spec = importlib.util.spec_from_file_location(f"{folder.name}_data", folder / "make_data.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def mackey_glass_rows() -> tuple[list[str], list[list[float]], list[list[float]]]:
    module = _example(MACKEY_GLASS)
    train, test = module.rows()
    return list(module.HEADER), train, test


def plant_rows(
    train_steps: int = 800, test_steps: int = 500, seed: int = 0
) -> tuple[list[str], list[list[float]], list[list[float]]]:
    """Narendra and Parthasarathy (1990), example 2: a second-order plant identified from
    y(k), y(k-1), u(k) -> y(k+1) (series-parallel). Training input: u uniform on [-2, 2];
    test input: u(k) = sin(2 pi k / 25)."""

    def run(inputs: Sequence[float]) -> list[list[float]]:
        y_prev, y, rows = 0.0, 0.0, []
        for u in inputs:
            nxt = y * y_prev * (y + 2.5) / (1 + y * y + y_prev * y_prev) + u
            rows.append([y, y_prev, u, nxt])
            y_prev, y = y, nxt
        return rows

    generator = torch.Generator().manual_seed(seed)
    train_u = (torch.rand(train_steps, generator=generator, dtype=torch.float64) * 4 - 2).tolist()
    test_u = [math.sin(2 * math.pi * k / 25) for k in range(test_steps)]
    return ["y_0", "y_1", "u_0", "y_next"], run(train_u), run(test_u)


def plant3_rows(
    train_steps: int = 800, test_steps: int = 500, seed: int = 0
) -> tuple[list[str], list[list[float]], list[list[float]]]:
    """Narendra and Parthasarathy (1990), example 3: y(k+1) = y(k) / (1 + y(k)^2) + u(k)^3,
    identified from y(k), u(k) -> y(k+1). Training input: u uniform on [-2, 2]; test input:
    u(k) = sin(2 pi k / 25) + sin(2 pi k / 10), as in the paper."""

    def run(inputs: Sequence[float]) -> list[list[float]]:
        y, rows = 0.0, []
        for u in inputs:
            nxt = y / (1 + y * y) + u**3
            rows.append([y, u, nxt])
            y = nxt
        return rows

    generator = torch.Generator().manual_seed(seed)
    train_u = (torch.rand(train_steps, generator=generator, dtype=torch.float64) * 4 - 2).tolist()
    test_u = [
        math.sin(2 * math.pi * k / 25) + math.sin(2 * math.pi * k / 10) for k in range(test_steps)
    ]
    return ["y_0", "u_0", "y_next"], run(train_u), run(test_u)


def sinc_rows() -> tuple[list[str], list[list[float]], list[list[float]]]:
    module = _example(SINC)
    return ["x", "y", "z"], module.training_grid().tolist(), module.test_grid().tolist()


# ---------------------------------------------------------------------------------- models


def rmse(prediction: torch.Tensor, target: torch.Tensor) -> float:
    difference = prediction.reshape(-1).double() - target.reshape(-1).double()
    return math.sqrt(float(torch.mean(difference**2)))


def run_fuzzy(
    system: FuzzySystem,
    header: list[str],
    train: Sequence[Sequence[float]],
    test: Sequence[Sequence[float]],
    config: FitConfig,
    target: float,
) -> dict[str, float]:
    data = make_dataset(system, header, train, [header[-1]])
    reached = [math.inf]
    start = time.perf_counter()

    def on_epoch(epoch: int, total: int, stats: dict[str, float]) -> None:
        if math.isinf(reached[0]) and math.sqrt(stats["val"]) <= target:
            reached[0] = time.perf_counter() - start

    result = fit(system, data, config, on_epoch=on_epoch)
    seconds = time.perf_counter() - start
    x_test = torch.tensor([row[:-1] for row in test])
    y_test = torch.tensor([row[-1] for row in test], dtype=torch.float64)
    with torch.no_grad():
        error = rmse(result.module(x_test)[:, 0], y_test)
    return {
        "test": error,
        "ndei": error / float(y_test.std()),
        "seconds": seconds,
        "to_target": reached[0],
        "epochs": result.epochs,
        "parameters": sum(p.numel() for p in result.module.parameters() if p.requires_grad),
    }


def run_mlp(
    train: Sequence[Sequence[float]],
    test: Sequence[Sequence[float]],
    hidden: int,
    epochs: int,
    lr: float,
    seed: int,
    val_fraction: float,
    target: float,
) -> dict[str, float]:
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    table = torch.tensor(train, dtype=torch.float32)
    train_rows, val_rows = split(len(table), val_fraction, seed) if val_fraction else (None, None)
    fit_rows = table if train_rows is None else table[train_rows]
    val_table = fit_rows if val_rows is None else table[val_rows]
    mean, std = fit_rows[:, :-1].mean(0), fit_rows[:, :-1].std(0).clamp_min(1e-12)
    n_in = table.shape[1] - 1
    model = torch.nn.Sequential(
        torch.nn.Linear(n_in, hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, 1)
    )
    x, y = (fit_rows[:, :-1] - mean) / std, fit_rows[:, -1:]
    x_val, y_val = (val_table[:, :-1] - mean) / std, val_table[:, -1:]
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    best, best_state, reached = math.inf, None, math.inf
    start = time.perf_counter()
    for _ in range(epochs):
        loss = torch.mean((model(x) - y) ** 2)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        with torch.no_grad():
            val_mse = float(torch.mean((model(x_val) - y_val) ** 2))
        if val_mse < best:
            best, best_state = val_mse, {k: v.clone() for k, v in model.state_dict().items()}
        if math.isinf(reached) and math.sqrt(val_mse) <= target:
            reached = time.perf_counter() - start
    seconds = time.perf_counter() - start
    assert best_state is not None
    model.load_state_dict(best_state)
    test_table = torch.tensor(test, dtype=torch.float32)
    with torch.no_grad():
        prediction = model((test_table[:, :-1] - mean) / std)
    y_test = test_table[:, -1].double()
    error = rmse(prediction, y_test)
    return {
        "test": error,
        "ndei": error / float(y_test.std()),
        "seconds": seconds,
        "to_target": reached,
        "epochs": epochs,
        "parameters": sum(p.numel() for p in model.parameters()),
    }


# ----------------------------------------------------------------------------------- suites


def sinc_suite(args: argparse.Namespace, console: Console) -> None:
    header, train, test = sinc_rows()
    system = load_system(SINC / "sinc.fz")
    target = args.sinc_target
    runs: dict[str, list[dict[str, float]]] = {}
    for seed in args.seeds:
        common = {"val_fraction": 0.0, "patience": 10**6, "seed": seed}
        for method in args.methods:
            epochs = args.lbfgs_epochs if method == "lbfgs" else args.sinc_epochs
            config = FitConfig(epochs=epochs, method=method, **common)  # type: ignore[arg-type]
            runs.setdefault(f"fuzzy {method}", []).append(
                run_fuzzy(system, header, train, test, config, target)
            )
        old = FitConfig(epochs=1000, lr=0.1, lr_final=1.0, method="adam", **common)  # type: ignore[arg-type]
        runs.setdefault("fuzzy adam (old default)", []).append(
            run_fuzzy(system, header, train, test, old, target)
        )
        validated = FitConfig(**SINC_VALIDATED, **common)  # type: ignore[arg-type]
        runs.setdefault("fuzzy hybrid (validated: Jang's rule from lr 0.01)", []).append(
            run_fuzzy(system, header, train, test, validated, target)
        )
        runs.setdefault("MLP 2-18-1", []).append(
            run_mlp(train, test, 18, 1000, args.mlp_lr, seed, 0.0, target)
        )
    title = (
        f"sinc(x)*sinc(y): 121 training points, 1600 test points, fuzzy {args.sinc_epochs} "
        f"epochs (lbfgs {args.lbfgs_epochs}, validated {SINC_VALIDATED['epochs']}, old default "
        f"and MLP 1000), seeds {args.seeds} "
        "(medians); "
        f"target: training RMSE <= {target}"
    )
    _table(console, title, runs, "test RMSE", "test")


def sinc_validation_suite(args: argparse.Namespace, console: Console) -> None:
    """Model selection on the training points alone (see the module docstring)."""
    header, train, _ = sinc_rows()  # the test rows are not used here
    system = load_system(SINC / "sinc.fz")
    data = make_dataset(system, header, train, [header[-1]])
    budgets = (300, 500, 1000)
    table = Table(
        title="sinc model selection: validation RMSE (pooled over 5 splits of the 121 training "
        "points, 20% held out, seeds 0-4) at the epoch of least training error within the budget"
    )
    for column in ("setting", *(f"{b} epochs" for b in budgets), "per split (whole run)", "wall s"):
        table.add_column(column, justify="left" if column == "setting" else "right")
    for name, settings in SINC_CANDIDATES.items():
        epochs = int(settings.get("epochs", max(budgets)))  # type: ignore[call-overload]
        scores: dict[int, list[float]] = {b: [] for b in budgets if b <= epochs}
        per_split: list[str] = []
        seconds = []
        for seed in range(5):
            curve: list[tuple[float, float]] = []  # (train MSE, validation MSE) per epoch
            config = FitConfig(
                **{"epochs": epochs, **settings},  # type: ignore[arg-type]
                val_fraction=0.2,
                patience=10**6,
                seed=seed,
            )
            start = time.perf_counter()
            diverged = ""
            try:
                fit(
                    system,
                    data,
                    config,
                    on_epoch=lambda e, t, st, c=curve: c.append((st["train"], st["val"])),
                )
            except FuzzcError:  # the loss became NaN: score what it reached before, and say so
                diverged = f" (NaN at epoch {len(curve) + 1})"
            seconds.append(time.perf_counter() - start)
            for budget in scores:
                if curve[:budget]:
                    scores[budget].append(min(curve[:budget])[1])
            per_split.append(f"{math.sqrt(min(curve)[1]):.4f}{diverged}")
        cells = []
        for budget in budgets:
            values = scores.get(budget)
            cells.append(f"{math.sqrt(statistics.mean(values)):.4f}" if values else "-")
        table.add_row(name, *cells, " ".join(per_split), f"{statistics.median(seconds):.2f}")
    console.print(table)
    console.print(f"load average after this table: {_load()}")


def mackey_glass_suite(args: argparse.Namespace, console: Console) -> None:
    header, train, test = mackey_glass_rows()
    system = parse(initial_rules(header, train, header[-1], terms=2, name="mackey_glass"))
    spread = statistics.pstdev(row[-1] for row in train)
    target = args.mg_target * spread
    runs: dict[str, list[dict[str, float]]] = {}
    for seed in args.seeds:
        for method in args.methods:
            epochs = args.lbfgs_epochs if method == "lbfgs" else args.mg_epochs
            config = FitConfig(epochs=epochs, method=method, seed=seed)
            runs.setdefault(f"fuzzy {method}", []).append(
                run_fuzzy(system, header, train, test, config, target)
            )
        runs.setdefault("MLP 4-16-1", []).append(
            run_mlp(train, test, 16, args.mg_epochs, args.mlp_lr, seed, 0.2, target)
        )
    title = (
        f"Mackey-Glass (tau 17, x(t-18), x(t-12), x(t-6), x(t) -> x(t+6)): 500 training rows "
        f"(20% validation), 500 test rows, {args.mg_epochs} epochs (lbfgs {args.lbfgs_epochs}), "
        f"seeds {args.seeds} "
        f"(medians); target: validation RMSE <= {args.mg_target} x std = {target:.4g}; "
        f"Jang (1993) NDEI {JANG_NDEI}"
    )
    _table(console, title, runs, "test NDEI", "ndei")


def plant_suite(args: argparse.Namespace, console: Console) -> None:
    header, train, test = plant_rows()
    title = (
        "Narendra-Parthasarathy plant 2 (y(k), y(k-1), u(k) -> y(k+1)): 800 training rows "
        "(u uniform on [-2, 2], 20% validation), 500 test rows (u = sin(2 pi k / 25))"
    )
    _identification_suite(args, console, title, header, train, test, terms=2, hidden=10)


def plant3_suite(args: argparse.Namespace, console: Console) -> None:
    header, train, test = plant3_rows()
    title = (
        "Narendra-Parthasarathy plant 3 (y(k), u(k) -> y(k+1) = y/(1+y^2) + u^3): 800 training "
        "rows (u uniform on [-2, 2], 20% validation), 500 test rows "
        "(u = sin(2 pi k / 25) + sin(2 pi k / 10))"
    )
    _identification_suite(args, console, title, header, train, test, terms=3, hidden=12)


def _identification_suite(
    args: argparse.Namespace,
    console: Console,
    title: str,
    header: list[str],
    train: list[list[float]],
    test: list[list[float]],
    terms: int,
    hidden: int,
) -> None:
    """Rules from `fuzzc init --terms N` on the training rows; an MLP n-hidden-1 beside them."""
    system = parse(initial_rules(header, train, header[-1], terms=terms, name="plant"))
    spread = statistics.pstdev(row[-1] for row in train)
    target = args.plant_target * spread
    runs: dict[str, list[dict[str, float]]] = {}
    for seed in args.seeds:
        for method in args.methods:
            epochs = args.lbfgs_epochs if method == "lbfgs" else args.plant_epochs
            config = FitConfig(epochs=epochs, method=method, seed=seed)
            runs.setdefault(f"fuzzy {method}", []).append(
                run_fuzzy(system, header, train, test, config, target)
            )
        runs.setdefault(f"MLP {len(header) - 1}-{hidden}-1", []).append(
            run_mlp(train, test, hidden, args.plant_epochs, args.mlp_lr, seed, 0.2, target)
        )
    title += (
        f", {args.plant_epochs} epochs (lbfgs {args.lbfgs_epochs}), seeds {args.seeds} (medians); "
        f"target: validation RMSE <= {args.plant_target} x std = {target:.4g}"
    )
    _table(console, title, runs, "test NDEI", "ndei")


def _table(
    console: Console, title: str, runs: dict[str, list[dict[str, float]]], label: str, key: str
) -> None:
    def median(name: str, field: str) -> float:
        return statistics.median(r[field] for r in runs[name])

    table = Table(title=title)
    columns = ("model", "params", label, "per seed", "epochs", "wall s", "s to target")
    for column in columns:
        table.add_column(column, justify="left" if column == "model" else "right")
    for name, results in runs.items():
        reached = median(name, "to_target")
        table.add_row(
            name,
            str(int(median(name, "parameters"))),
            f"{median(name, key):.4f}",
            " ".join(f"{r[key]:.4f}" for r in results),
            str(int(median(name, "epochs"))),
            f"{median(name, 'seconds'):.2f}",
            "not reached" if math.isinf(reached) else f"{reached:.2f}",
        )
    console.print(table)
    console.print(f"load average after this table: {_load()}")


def _load() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", nargs="+", default=["sinc", "mackey-glass", "plant", "plant3"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--methods", nargs="+", default=["hybrid", "adam", "lbfgs"])
    parser.add_argument("--sinc-epochs", type=int, default=300)
    parser.add_argument("--sinc-target", type=float, default=0.02)
    parser.add_argument("--mg-epochs", type=int, default=2000)
    parser.add_argument("--plant-epochs", type=int, default=500)
    parser.add_argument("--plant-target", type=float, default=0.05, help="NDEI on validation")
    parser.add_argument("--mg-target", type=float, default=0.02, help="NDEI on validation")
    parser.add_argument("--lbfgs-epochs", type=int, default=100, help="each: 20 iterations")
    parser.add_argument("--mlp-lr", type=float, default=0.03)
    args = parser.parse_args()
    torch.set_num_threads(1)
    console = Console(width=160)
    console.print(f"load average at start: {_load()}")
    if "sinc-validation" in args.suite:
        sinc_validation_suite(args, console)
    if "sinc" in args.suite:
        sinc_suite(args, console)
    if "mackey-glass" in args.suite:
        mackey_glass_suite(args, console)
    if "plant" in args.suite:
        plant_suite(args, console)
    if "plant3" in args.suite:
        plant3_suite(args, console)


if __name__ == "__main__":
    main()

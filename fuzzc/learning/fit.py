"""Fitting a fuzzy system to data on the composite objective, in smooth mode.

    L = task MSE + beta * L_reg (membership complexity) + eta * L_interp (L1 on rule weights)

Methods (`FitConfig.method`):
- `hybrid` (Jang 1993): each epoch the learnable Takagi-Sugeno consequents are solved by ridge
  least squares given the current firing strengths (`fuzzc.learning.lstsq`), then the premises
  (membership parameters, rule weights) take Adam steps on L. The default ("auto") for
  zero- and first-order Takagi-Sugeno outputs;
- `adam`: Adam on every learnable parameter (the default, via "auto", for other outputs);
- `lbfgs`: torch's L-BFGS with a strong-Wolfe line search on the full batch, for small data.
The Adam step size follows a cosine schedule from `lr` down to `lr * lr_final` over `epochs`
(a function of the epoch alone, so resuming needs no scheduler state), or, with
`schedule="jang"`, Jang's step-size rule from `lr` (`fuzzc.learning.schedule`; its state is
replayed from the checkpointed history on resume).

Read `_fit()` top to bottom: data split, module and optimizer, (resume), the epoch loop with
early stopping and checkpoints, then the best parameters back as IR. Only the parameters the
`.fz` file marks learnable train (the compiler freezes the others). Runs are seeded and
deterministic: the split and the batch order come from one torch Generator whose state is
checkpointed, and `threads=1` keeps floating-point reductions in one order, so a run resumed
after a kill ends bit-identical to an unbroken one.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import math
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from fuzzc.compiler.compile import compile_system
from fuzzc.compiler.smooth import TermStack, stack_signature
from fuzzc.errors import FuzzcError
from fuzzc.ir import FuzzySystem
from fuzzc.learning import shapes
from fuzzc.learning.checkpoint import (
    LAST,
    SAMPLE_ROWS,
    Checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from fuzzc.learning.export import learned_system
from fuzzc.learning.losses import (
    MAX_WIDTH,
    MIN_WIDTH,
    SetTable,
    membership_complexity,
    rule_sparsity,
)
from fuzzc.learning.lstsq import DEFAULT_RIDGE, ConsequentSolver
from fuzzc.learning.schedule import StepSizeRule, cosine_lr

METHODS = ("auto", "hybrid", "adam", "lbfgs")
SCHEDULES = ("cosine", "jang")


@dataclass(frozen=True)
class FitConfig:
    """Every setting of a fit, with its default (the CLI's flags mirror these)."""

    epochs: int = 2000  # upper bound; early stopping usually ends sooner
    lr: float = 0.01  # Adam step size at the start of the schedule
    method: str = "auto"  # auto | hybrid | adam | lbfgs (auto: hybrid where it applies)
    lr_final: float = 0.01  # the cosine schedule ends at lr * lr_final (1: a constant lr)
    schedule: str = "cosine"  # cosine | jang (Jang's step-size rule from lr; lr_final unused)
    ridge: float = DEFAULT_RIDGE  # hybrid: Tikhonov term of the consequents' least squares
    lbfgs_iterations: int = 20  # lbfgs: inner iterations per epoch
    batch_size: int = 0  # 0: the whole training set in every step
    beta: float = 0.01  # weight of L_reg, the membership-complexity hinges
    eta: float = 0.001  # weight of L_interp, L1 on learnable rule weights
    val_fraction: float = 0.2  # share of rows held out for early stopping (0: stop on train loss)
    patience: int = 200  # epochs without a validation improvement before stopping
    min_delta: float = 0.0  # an improvement smaller than this does not count
    seed: int = 0
    threads: int = 1  # torch threads; 1 keeps runs bit-reproducible
    checkpoint_every: int = 10  # epochs between checkpoints (and one at the end)
    min_width: float = MIN_WIDTH  # sets narrower than this fraction of the universe are penalised
    max_width: float = MAX_WIDTH  # ... and wider than this one
    dtype: str = "float32"

    def __post_init__(self) -> None:
        checks = {
            "epochs": self.epochs >= 1,
            "lr": self.lr > 0 and math.isfinite(self.lr),
            "method": self.method in METHODS,
            "lr-final": 0 < self.lr_final <= 1,
            "schedule": self.schedule in SCHEDULES,
            "ridge": self.ridge >= 0 and math.isfinite(self.ridge),
            "lbfgs-iterations": self.lbfgs_iterations >= 1,
            "batch-size": self.batch_size >= 0,
            "beta": self.beta >= 0,
            "eta": self.eta >= 0,
            "val-fraction": 0 <= self.val_fraction < 1,
            "patience": self.patience >= 1,
            "threads": self.threads >= 1,
            "checkpoint-every": self.checkpoint_every >= 1,
            "min-width": 0 <= self.min_width < self.max_width,
            "dtype": self.dtype in ("float32", "float64"),
        }
        for flag, ok in checks.items():
            if not ok:
                value = getattr(self, flag.replace("-", "_"))
                raise FuzzcError(f"--{flag}: invalid value {value!r}")

    def resumable_with(self, other: FitConfig) -> bool:
        """Whether a checkpoint written with `other` may continue under this config."""
        mine, theirs = dataclasses.asdict(self), dataclasses.asdict(other)
        for free in ("checkpoint_every",):  # how often we save does not change the result
            mine.pop(free), theirs.pop(free)
        return mine == theirs


# ----------------------------------------------------------------------------------------- data


@dataclass(frozen=True)
class Dataset:
    """Rows of inputs (in `system.inputs` order) and targets, with the outputs they train."""

    inputs: Tensor
    targets: Tensor
    outputs: tuple[str, ...]
    digest: str

    def __len__(self) -> int:
        return self.inputs.shape[0]


class TableRows(list[list[float]]):
    """The numbers of a table's rows, with the file line each row came from (for messages)."""

    def __init__(self, rows: Sequence[list[float]] = (), lines: Sequence[int] = ()) -> None:
        super().__init__(rows)
        self.lines = list(lines)


def read_table(path: str | Path) -> tuple[list[str], TableRows]:
    """A CSV file with a header row of column names and numbers below it.

    A byte-order mark (Excel's "CSV UTF-8") is skipped; a column named twice is an error.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            header = [name.strip() for name in next(reader, [])]
            _check_columns(header, f"{path}:1")
            rows = TableRows()
            for row in reader:
                if not row or all(not cell.strip() for cell in row):
                    continue
                if len(row) != len(header):
                    raise FuzzcError(
                        f"{path}:{reader.line_num}: {len(row)} values, "
                        f"but the header names {len(header)} columns"
                    )
                try:
                    rows.append([float(cell) for cell in row])
                except ValueError as err:
                    raise FuzzcError(f"{path}:{reader.line_num}: not a number: {err}") from None
                rows.lines.append(reader.line_num)
    except OSError as err:
        raise FuzzcError(f"{path}: cannot read: {err.strerror}") from None
    except UnicodeDecodeError:
        raise FuzzcError(f"{path}: not a text file (invalid UTF-8)") from None
    if not header:
        raise FuzzcError(f"{path}: empty file; expected a header row of column names")
    if not rows:
        raise FuzzcError(f"{path}: no data rows below the header")
    return header, rows


def _check_columns(header: Sequence[str], where: str) -> None:
    """Refuse a header that names a column twice: which copy a name means would be a guess."""
    seen: dict[str, int] = {}
    for number, name in enumerate(header, start=1):
        if name in seen:
            raise FuzzcError(
                f"{where}: column {name!r} appears twice (columns {seen[name]} and {number})",
                hint="rename or drop one of them",
            )
        seen[name] = number


def make_dataset(
    system: FuzzySystem,
    header: Sequence[str],
    rows: Sequence[Sequence[float]],
    targets: Sequence[str],
    where: str = "data",
) -> Dataset:
    """Pick the input columns by name and the target columns given by `--target`.

    A target is `COLUMN` (the output of that name, or the only output) or `OUTPUT=COLUMN`.
    """
    if not targets:
        raise FuzzcError("--target: name at least one column to fit")
    _check_columns(header, where)
    columns = {name: i for i, name in enumerate(header)}
    output_names = [v.name for v in system.outputs]
    outputs, target_columns = [], []
    for target in targets:
        output, _, column = target.partition("=")
        if not column:
            column = output
            output = output if output in output_names or len(output_names) != 1 else output_names[0]
        if output not in output_names:
            raise FuzzcError(
                f"--target {target}: the system has no output {output!r}",
                hint=f"write OUTPUT=COLUMN; outputs: {', '.join(output_names)}",
            )
        if column not in columns:
            raise FuzzcError(f"--target {target}: {where} has no column {column!r}")
        if output in outputs:
            raise FuzzcError(f"--target {target}: output {output!r} is targeted twice")
        outputs.append(output)
        target_columns.append(columns[column])
    missing = [v.name for v in system.inputs if v.name not in columns]
    if missing:
        raise FuzzcError(
            f"{where}: no column for input(s) {', '.join(missing)}",
            hint=f"the header names: {', '.join(header)}",
        )
    table = torch.tensor(rows, dtype=torch.float64)
    used = [columns[v.name] for v in system.inputs] + target_columns
    finite = torch.isfinite(table[:, used])
    if not finite.all():
        row, position = (int(i) for i in torch.nonzero(~finite)[0])
        column = used[position]
        lines = getattr(rows, "lines", None)
        at = f"{where}:{lines[row]}" if lines else f"{where}: row {row + 1}"
        raise FuzzcError(
            f"{at}: NaN or infinite value in column {header[column]!r} "
            f"({rows[row][column]}); fit needs finite numbers"
        )
    inputs = table[:, [columns[v.name] for v in system.inputs]]
    target_values = table[:, target_columns]
    digest = hashlib.sha256(inputs.numpy().tobytes() + target_values.numpy().tobytes()).hexdigest()
    return Dataset(inputs, target_values, tuple(outputs), digest)


def split(n: int, val_fraction: float, seed: int) -> tuple[Tensor, Tensor]:
    """Row indices (train, validation), shuffled once with the run's seed."""
    order = torch.randperm(n, generator=torch.Generator().manual_seed(seed))
    n_val = min(max(round(n * val_fraction), 1 if val_fraction > 0 else 0), n - 1)
    return order[n_val:], order[:n_val]


# ------------------------------------------------------------------------- interpretable sets


class SetGeometry:
    """Centres and widths of every placed set, as two matrix products of the live parameters.

    The formulas of `fuzzc.learning.shapes` are linear in a term's parameters for every kind but
    `discrete` (left out), so their coefficients are read once, off unit vectors, and each step
    costs one concatenation and two matrix-vector products instead of Python per set.
    """

    def __init__(self, module: Any, system: FuzzySystem) -> None:
        values = module.term_parameters()
        self.keys = [key for key, value in values.items() if value.numel()]
        starts, size = {}, 0
        for key in self.keys:  # where each term's parameters sit in the concatenated vector
            starts[key], size = size, size + values[key].numel()
        names, centre_rows, width_rows, centre_at_0, width_at_0 = [], [], [], [], []
        lo, hi, learnable = [], [], []
        for variable in (*system.inputs, *system.outputs):
            for term in variable.terms:
                n, start = len(term.params), starts.get((variable.name, term.name))
                if start is None or n != values[(variable.name, term.name)].numel():
                    continue
                zero = [0.0] * n
                c0, w0 = shapes.centre(term.kind, zero), shapes.width(term.kind, zero)
                if c0 is None or term.kind == "discrete":
                    continue
                centre_row, width_row = torch.zeros(size), torch.zeros(size)
                for i in range(n):
                    unit = [1.0 if j == i else 0.0 for j in range(n)]
                    centre_row[start + i] = shapes.centre(term.kind, unit) - c0
                    if w0 is not None:
                        width_row[start + i] = shapes.width(term.kind, unit) - w0
                names.append((variable.name, term.name))
                centre_rows.append(centre_row)
                width_rows.append(width_row)
                centre_at_0.append(c0)
                width_at_0.append(math.nan if w0 is None else w0)
                lo.append(variable.minimum)
                hi.append(variable.maximum)
                learnable.append(system.term_learn(variable, term).enabled)
        self.names = tuple(names)
        self.centre_matrix = torch.stack(centre_rows) if names else torch.zeros(0, size)
        self.width_matrix = torch.stack(width_rows) if names else torch.zeros(0, size)
        self.centre_at_0 = torch.tensor(centre_at_0)
        self.width_at_0 = torch.tensor(width_at_0)
        self.minimum, self.maximum = torch.tensor(lo), torch.tensor(hi)
        self.learnable = torch.tensor(learnable, dtype=torch.bool)
        self._grouped(module, starts, {key: values[key].numel() for key in self.keys})

    def _grouped(self, module: Any, starts: dict[Any, int], sizes: dict[Any, int]) -> None:
        """The placed sets' terms in groups that map alike (smooth mode's stacks), so a step
        maps each group in one call instead of every term on its own; the matrices' columns are
        put in the groups' order. Terms no row reads are left out of the vector."""
        terms = getattr(module, "_terms", None)
        self._terms, self._stacks = terms, []
        if terms is None:
            return
        groups: dict[tuple[Any, ...], list[Any]] = {}
        placed = set(self.names)
        for key in self.keys:
            if key in placed:
                groups.setdefault(stack_signature(terms[key]), []).append(key)
        columns = [starts[k] + i for keys in groups.values() for k in keys for i in range(sizes[k])]
        index = torch.tensor(columns, dtype=torch.long)
        self.grouped_centre = self.centre_matrix.index_select(1, index)
        self.grouped_width = self.width_matrix.index_select(1, index)
        self._stacks = [TermStack([terms[k] for k in keys]) for keys in groups.values()]

    def table(self, module: Any) -> SetTable:
        if self._stacks and getattr(module, "_terms", None) is self._terms:
            flat = torch.cat([stack().reshape(-1) for stack in self._stacks])
            centre_matrix, width_matrix = self.grouped_centre, self.grouped_width
        else:  # another module than the one measured: every term on its own
            values = module.term_parameters()
            flat = torch.cat([values[key].reshape(-1) for key in self.keys])
            centre_matrix, width_matrix = self.centre_matrix, self.width_matrix
        dtype = flat.dtype
        return SetTable(
            names=self.names,
            centre=centre_matrix.to(dtype) @ flat + self.centre_at_0.to(dtype),
            width=width_matrix.to(dtype) @ flat + self.width_at_0.to(dtype),
            minimum=self.minimum.to(dtype),
            maximum=self.maximum.to(dtype),
            learnable=self.learnable,
        )


def initial_order(system: FuzzySystem) -> dict[str, list[str]]:
    """Each variable's placed sets left to right as the author wrote them (ties: declared order)."""
    order = {}
    for variable in (*system.inputs, *system.outputs):
        placed = [
            (centre, i, term.name)
            for i, term in enumerate(variable.terms)
            if (centre := shapes.centre(term.kind, term.params)) is not None
        ]
        if len(placed) > 1:
            order[variable.name] = [name for _, _, name in sorted(placed)]
    return order


def learnable_weights(module: Any) -> list[Tensor]:
    """The live weights of the rules whose weight learns (the target of L_interp)."""
    weights = module.rule_weights()
    mask = module.rules.learn
    return [weights[mask]] if bool(mask.any()) else []


# ------------------------------------------------------------------------------------ fitting


@dataclass
class FitResult:
    module: Any  # the FuzzyModule with the best parameters loaded
    learned: FuzzySystem
    epochs: int  # epochs run in total (across resumes)
    best_epoch: int
    best_loss: float  # validation MSE at best_epoch (train MSE when there is no validation set)
    stopped_early: bool
    train_rmse: float
    val_rmse: float | None
    history: list[dict[str, float]] = field(default_factory=list)
    method: str = "adam"  # the method that ran ("auto" resolved)


class FitInterrupted(FuzzcError):
    """A fit stopped by SIGTERM or Ctrl-C after saving a checkpoint to resume from."""


EpochCallback = Callable[[int, int, dict[str, float]], None]


def fit(
    system: FuzzySystem,
    data: Dataset,
    config: FitConfig = FitConfig(),
    run_dir: str | Path | None = None,
    resume: bool = False,
    on_epoch: EpochCallback | None = None,
    source: str = "",
) -> FitResult:
    """Train `system`'s learnable parameters on `data`; return the best parameters as IR.

    With `run_dir`, checkpoints go to `run_dir/last.pt` (with `source`, the .fz text, so that
    `fuzzc export-learned` can keep its comments); `resume` continues from there. SIGTERM or a
    first Ctrl-C (SIGINT) stops the fit after the current epoch, writes a checkpoint and raises
    `FitInterrupted`, whose message says how to resume; a second Ctrl-C stops at once.
    torch's thread count and global random state are what they were before, however fit ends.
    """
    with _torch_settings(config.threads):
        return _fit(system, data, config, run_dir, resume, on_epoch, source)


@contextmanager
def _torch_settings(threads: int) -> Iterator[None]:
    """Run with `threads` torch threads and a forked global RNG; restore both on exit."""
    previous = torch.get_num_threads()
    devices = list(range(torch.cuda.device_count())) if torch.cuda.is_initialized() else []
    try:
        with torch.random.fork_rng(devices=devices):
            torch.set_num_threads(threads)
            yield
    finally:
        torch.set_num_threads(previous)


def _fit(
    system: FuzzySystem,
    data: Dataset,
    config: FitConfig,
    run_dir: str | Path | None,
    resume: bool,
    on_epoch: EpochCallback | None,
    source: str,
) -> FitResult:
    dtype = getattr(torch, config.dtype)
    checkpoint_path = Path(run_dir) / LAST if run_dir is not None else None

    # Data: one fixed split; the batch order comes from a generator that the checkpoint carries.
    train_rows, val_rows = split(len(data), config.val_fraction, config.seed)
    x_all, y_all = data.inputs.to(dtype), data.targets.to(dtype)
    x_train, y_train = x_all[train_rows], y_all[train_rows]
    x_val, y_val = x_all[val_rows], y_all[val_rows]
    batch_size = config.batch_size or len(train_rows)

    # Module, optimizer, regulariser set-up.
    torch.manual_seed(config.seed)
    module = compile_system(system, mode="smooth", dtype=dtype)
    output_columns = [module.output_names.index(name) for name in data.outputs]
    learnable = [p for p in module.parameters() if p.requires_grad]
    if not learnable:
        raise FuzzcError(
            f"system {system.name!r} has nothing to learn",
            hint="mark variables, terms or rule weights `learn` in the .fz file",
        )
    method, solver = _method(config, module, system, data.outputs)
    if solver is not None:  # the least squares owns the consequents: the gradient step not
        owned = {id(p) for p in solver.parameters()}
        learnable = [p for p in learnable if id(p) not in owned]
    optimizer = _optimizer(method, learnable, config)
    order = initial_order(system)
    geometry = SetGeometry(module, system)
    batches = torch.Generator().manual_seed(config.seed + 1)

    state = _fresh_state(module)
    if resume:
        state = _resume(checkpoint_path, system, config, data, module, optimizer, batches)

    def task_loss(x: Tensor, y: Tensor) -> Tensor:
        return torch.mean((module(x)[:, output_columns] - y) ** 2)

    x_seen, y_seen = torch.cat([x_train, x_val]), torch.cat([y_train, y_val])

    def evaluate() -> tuple[float, float]:
        """(train MSE, validation MSE; the train MSE again when there is no validation set)."""
        squared = (module(x_seen)[:, output_columns] - y_seen) ** 2
        train_mse = torch.mean(squared[: len(train_rows)]).item()
        val_mse = torch.mean(squared[len(train_rows) :]).item() if len(val_rows) else train_mse
        return train_mse, val_mse

    def objective(x: Tensor, y: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        task = task_loss(x, y)
        reg = interp = torch.zeros((), dtype=dtype)
        if config.beta > 0:
            sets = geometry.table(module)
            reg = membership_complexity(sets, order, config.min_width, config.max_width)
        if config.eta > 0:
            interp = rule_sparsity(learnable_weights(module))
        loss = task + config.beta * reg + config.eta * interp
        if not torch.isfinite(loss):
            raise FuzzcError(
                f"the loss became {loss.item()} in epoch {state['epoch'] + 1}",
                hint="try a smaller --lr, or check the data for extreme values",
            )
        return loss, reg, interp

    def save(finished: bool = False) -> None:
        if checkpoint_path is None:
            return
        checkpoint = Checkpoint(
            system=system,
            config=dataclasses.asdict(config),
            model_state=_copy(module.state_dict()),
            optimizer_state=optimizer.state_dict() if optimizer is not None else {},
            rng_state=batches.get_state(),
            epoch=state["epoch"],
            best_state=state["best_state"],
            best_loss=state["best_loss"],
            best_epoch=state["best_epoch"],
            stale_epochs=state["stale"],
            history=state["history"],
            data_digest=data.digest,
            finished=finished,
            source=source,
            sample=x_train[:SAMPLE_ROWS].to(torch.float64),
        )
        save_checkpoint(checkpoint, checkpoint_path)

    # Jang's rule: a function of the training errors so far (rebuilt from them on resume)
    step_rule = StepSizeRule(config.lr, (h["train"] for h in state["history"]))

    # The compiled modules behave the same in train and eval mode (no dropout, no batch
    # statistics), and switching walks every submodule: once here, not twice an epoch.
    module.train()
    with _stop_requests() as stop_requested:
        while state["epoch"] < config.epochs and not state["finished"]:
            if solver is not None:  # Jang's forward pass: consequents by least squares
                solver.solve(module, x_train, y_train, output_columns)
            reg = interp = torch.zeros((), dtype=dtype)
            if isinstance(optimizer, torch.optim.LBFGS):
                reg, interp = _lbfgs_epoch(optimizer, objective, x_train, y_train)
            elif optimizer is not None:
                for group in optimizer.param_groups:
                    group["lr"] = (
                        step_rule.lr
                        if config.schedule == "jang"
                        else _scheduled_lr(config, state["epoch"])
                    )
                order_of_rows = torch.randperm(len(train_rows), generator=batches)
                for start in range(0, len(train_rows), batch_size):
                    rows = order_of_rows[start : start + batch_size]
                    loss, reg, interp = objective(x_train[rows], y_train[rows])
                    optimizer.zero_grad()
                    loss.backward()
                    optimizer.step()

            # Early stopping on the validation MSE (the task alone: that is what we report);
            # one forward pass over the training and validation rows together.
            with torch.no_grad():
                train_mse, val_mse = evaluate()
            state["epoch"] += 1
            stats = {
                "epoch": float(state["epoch"]),
                "train": train_mse,
                "val": val_mse,
                "reg": reg.item(),
                "interp": interp.item(),
            }
            state["history"].append(stats)
            step_rule.update(train_mse)
            if val_mse < state["best_loss"] - config.min_delta:
                state.update(best_loss=val_mse, best_epoch=state["epoch"], stale=0)
                state["best_state"] = _copy(module.state_dict())
            else:
                state["stale"] += 1
            if state["stale"] >= config.patience:
                state["finished"] = True
            if on_epoch is not None:
                on_epoch(state["epoch"], config.epochs, stats)

            if state["epoch"] % config.checkpoint_every == 0 and not state["finished"]:
                save()
            if stop_requested() and not state["finished"]:
                save()
                where = f"; resume with --resume from {run_dir}" if run_dir is not None else ""
                raise FitInterrupted(f"fit stopped after epoch {state['epoch']}{where}")

    stopped_early = state["finished"] and state["epoch"] < config.epochs
    state["finished"] = True
    save(finished=True)
    module.load_state_dict(state["best_state"])
    module.eval()
    with torch.no_grad():
        train_rmse = math.sqrt(task_loss(x_train, y_train).item())
        val_rmse = math.sqrt(task_loss(x_val, y_val).item()) if len(val_rows) else None
    return FitResult(
        module=module,
        learned=learned_system(module),
        epochs=state["epoch"],
        best_epoch=state["best_epoch"],
        best_loss=state["best_loss"],
        stopped_early=stopped_early,
        train_rmse=train_rmse,
        val_rmse=val_rmse,
        history=state["history"],
        method=method,
    )


def _method(
    config: FitConfig, module: Any, system: FuzzySystem, outputs: tuple[str, ...]
) -> tuple[str, ConsequentSolver | None]:
    """The method that runs, and the least-squares solver where it is hybrid."""
    if config.method in ("adam", "lbfgs"):
        return config.method, None
    solver = ConsequentSolver.build(module, system, outputs, config.ridge)
    if solver.solves:
        return "hybrid", solver
    if config.method == "hybrid":
        raise FuzzcError(
            "--method hybrid: no targeted output has learnable Takagi-Sugeno consequents "
            "(constant or linear terms marked learn, weighted average or sum)",
            hint="use --method adam for Mamdani outputs",
        )
    return "adam", None


def _optimizer(
    method: str, parameters: list[Tensor], config: FitConfig
) -> torch.optim.Optimizer | None:
    if not parameters:  # hybrid with fixed premises: the least squares is the whole fit
        return None
    if method == "lbfgs":
        return torch.optim.LBFGS(
            parameters,
            lr=1.0,
            max_iter=config.lbfgs_iterations,
            history_size=20,
            line_search_fn="strong_wolfe",
        )
    # foreach: one fused update over all the (many, small) parameter tensors of a fuzzy system.
    return torch.optim.Adam(parameters, lr=config.lr, foreach=True)


def _lbfgs_epoch(
    optimizer: torch.optim.LBFGS,
    objective: Callable[[Tensor, Tensor], tuple[Tensor, Tensor, Tensor]],
    x: Tensor,
    y: Tensor,
) -> tuple[Tensor, Tensor]:
    """One L-BFGS step (its inner iterations and line search) on the full batch."""
    last: list[Tensor] = []

    def closure() -> Tensor:
        optimizer.zero_grad()
        loss, reg, interp = objective(x, y)
        loss.backward()
        last[:] = [reg.detach(), interp.detach()]
        return loss

    optimizer.step(closure)  # type: ignore[no-untyped-call]
    return last[0], last[1]


def _scheduled_lr(config: FitConfig, epoch: int) -> float:
    """Cosine from lr (epoch 0) to lr * lr_final (the last epoch of the budget)."""
    return cosine_lr(config.lr, config.lr_final, config.epochs, epoch)


def _fresh_state(module: Any) -> dict[str, Any]:
    return {
        "epoch": 0,
        "best_state": _copy(module.state_dict()),
        "best_loss": math.inf,
        "best_epoch": 0,
        "stale": 0,
        "history": [],
        "finished": False,
    }


def _resume(
    path: Path | None,
    system: FuzzySystem,
    config: FitConfig,
    data: Dataset,
    module: Any,
    optimizer: torch.optim.Optimizer | None,
    batches: torch.Generator,
) -> dict[str, Any]:
    """Restore a fit from its last checkpoint, refusing one from a different run."""
    if path is None:
        raise FuzzcError("--resume needs a run directory to resume from")
    if not path.exists():
        raise FuzzcError(f"--resume: no checkpoint at {path}", hint="start without --resume")
    checkpoint = load_checkpoint(path)
    if checkpoint.layout != module.layout:  # an older fuzzc's: its optimizer state cannot fit
        raise FuzzcError(
            f"--resume: {path} was written by an older fuzzc ({checkpoint.layout} parameters)",
            hint="start a new run; `fuzzc export-learned` still reads this checkpoint",
        )
    if checkpoint.system != system:
        raise FuzzcError(f"--resume: {path} was trained from different rules")
    if checkpoint.data_digest != data.digest:
        raise FuzzcError(f"--resume: {path} was trained on different data")
    try:
        saved = FitConfig(**checkpoint.config)
    except TypeError:
        raise FuzzcError(f"--resume: {path} has settings this fuzzc does not know") from None
    if not config.resumable_with(saved):
        changed = [
            k
            for k, v in dataclasses.asdict(config).items()
            if checkpoint.config.get(k) != v and k != "checkpoint_every"
        ]
        raise FuzzcError(
            f"--resume: the settings differ from the checkpoint's ({', '.join(changed)})",
            hint="resume with the same flags, or start a new run",
        )
    module.load_state_dict(checkpoint.model_state)
    if optimizer is not None:
        optimizer.load_state_dict(checkpoint.optimizer_state)
    batches.set_state(checkpoint.rng_state)
    return {
        "epoch": checkpoint.epoch,
        "best_state": checkpoint.best_state,
        "best_loss": checkpoint.best_loss,
        "best_epoch": checkpoint.best_epoch,
        "stale": checkpoint.stale_epochs,
        "history": checkpoint.history,
        "finished": checkpoint.finished,
    }


def _copy(state: dict[str, Tensor]) -> dict[str, Tensor]:
    return {k: v.detach().clone() for k, v in state.items()}


@contextmanager
def _stop_requests() -> Iterator[Callable[[], bool]]:
    """Turn SIGTERM and a first Ctrl-C (SIGINT) into a request to stop at the end of the epoch
    (after a checkpoint). A second Ctrl-C interrupts at once (KeyboardInterrupt), for an epoch
    too long to wait for; the last periodic checkpoint is still there to resume from.

    SIGKILL cannot be caught; the atomic checkpoints are what make that case safe.
    """
    requested = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield requested.is_set
        return

    def on_interrupt(signum: int, frame: Any) -> None:
        if requested.is_set():
            raise KeyboardInterrupt
        requested.set()

    previous_term = signal.signal(signal.SIGTERM, lambda signum, frame: requested.set())
    try:
        previous_int = signal.signal(signal.SIGINT, on_interrupt)
    except BaseException:
        signal.signal(signal.SIGTERM, previous_term)
        raise
    try:
        yield requested.is_set
    finally:
        signal.signal(signal.SIGINT, previous_int)
        signal.signal(signal.SIGTERM, previous_term)

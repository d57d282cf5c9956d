"""An experiment's TOML configuration, read and checked before anything runs.

Every mistake is one `FuzzcError` naming the file and the key (`quick.toml: tasks.nav.metric:
...`), or the line and column for TOML that does not parse. The schema is docs/experiments.md's.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomllib

from fuzzc.errors import FuzzcError

VARIANTS = (
    "drl",
    "rules",
    "advisory-additive",
    "advisory-multiplicative",
    "advisory-mixture",
    "gating",
    "supervisory",
    "no-mf-learning",
    "no-warm-start",
)
DIRECTIONS = ("up", "down")
SHIFTS = ("drift", "abrupt", "both")
TRAIN_SHIFTS = ("none", *SHIFTS)
VIOLATION_UNITS = ("episode", "step")
# TrainConfig fields a task's [train] table may set for the hybrid variants.
TRAIN_KEYS = (
    "beta",
    "eta",
    "weight",
    "weight_schedule",
    "weight_final",
    "fuzzy_lr",
    "critic_warmup",
    "intervention_penalty",
    "mode",
)
# Sweep keys: TrainConfig fields, or `learning_rate` (the learner's own).
SWEEP_KEYS = ("beta", "eta", "weight", "fuzzy_lr", "learning_rate")
TOP_KEYS = (
    "name",
    "seeds",
    "tuning_seeds",
    "variants",
    "tasks_from",
    "select",
    "workers",
    "tasks",
    "sweep",
    "statistics",
)
TASK_KEYS = (
    "env",
    "algo",
    "rules",
    "steps",
    "n_envs",
    "shift",
    "train_shift",
    "metric",
    "direction",
    "metrics",
    "efficiency_metric",
    "efficiency_direction",
    "violation",
    "violation_unit",
    "eval_every",
    "eval_episodes",
    "final_episodes",
    "env_kwargs",
    "learner",
    "train",
    "variants",
)


@dataclass(frozen=True)
class Task:
    name: str
    env: str
    rules: Path | None
    steps: int
    metric: str
    direction: str
    algo: str = "ppo"
    n_envs: int = 4
    shift: str = "both"
    train_shift: str = "none"
    metrics: tuple[str, ...] = ()
    efficiency_metric: str = ""  # the curve metric sample efficiency reads ("": `metric`)
    efficiency_direction: str = ""
    violation: str | None = None
    violation_unit: str = "episode"
    eval_every: int = 0
    eval_episodes: int = 5
    final_episodes: int = 20
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    learner: Mapping[str, Any] = field(default_factory=dict)
    train: Mapping[str, Any] = field(default_factory=dict)
    # The experiment's variants that run on this task, in the experiment's order; () for all
    # (an expensive task may leave the ablations out).
    variants: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.efficiency_metric:
            object.__setattr__(self, "efficiency_metric", self.metric)
        if not self.efficiency_direction:
            same = self.efficiency_metric == self.metric
            direction = self.direction if same or self.efficiency_metric != "return" else "up"
            object.__setattr__(self, "efficiency_direction", direction)


@dataclass(frozen=True)
class Sweep:
    grid: Mapping[str, tuple[Any, ...]]
    steps: int | None = None


@dataclass(frozen=True)
class Statistics:
    bootstrap: int = 2000
    confidence: float = 0.95
    seed: int = 0


@dataclass(frozen=True)
class Experiment:
    path: Path
    name: str
    seeds: tuple[int, ...]
    tuning_seeds: tuple[int, ...]
    variants: tuple[str, ...]
    tasks: tuple[Task, ...]
    sweep: Sweep | None
    statistics: Statistics
    workers: int | None = None
    text: str = ""  # the configuration as read (RESULTS.md quotes it)

    def runs_on(self, task: Task) -> tuple[str, ...]:
        """The variants that run on `task` (its own `variants`, else every one)."""
        return task.variants or self.variants

    def tasks_of(self, variant: str) -> tuple[Task, ...]:
        return tuple(t for t in self.tasks if variant in self.runs_on(t))


class _Reader:
    """Typed access to a TOML table that names the file and key in every error."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, message: str, hint: str | None = None) -> FuzzcError:
        return FuzzcError(f"{self.path}: {key}: {message}", hint=hint)

    def table(self, data: Any, key: str) -> dict[str, Any]:
        if not isinstance(data, dict):
            raise self.fail(key, f"expected a table, found {type(data).__name__}")
        return data

    def known(self, table: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
        from fuzzc.errors import suggest

        for key in table:
            if key not in allowed:
                name = f"{where}.{key}" if where else key
                raise self.fail(
                    name,
                    "unknown key",
                    hint=suggest(key, allowed) or f"known: {', '.join(allowed)}",
                )

    def integer(self, value: Any, key: str, minimum: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"expected an integer, found {value!r}")
        if value < minimum:
            raise self.fail(key, f"must be at least {minimum}, found {value}")
        return value

    def string(self, value: Any, key: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, found {value!r}")
        if choices is not None and value not in choices:
            from fuzzc.errors import suggest

            raise self.fail(
                key,
                f"unknown value {value!r}",
                hint=suggest(value, choices) or f"use one of {', '.join(choices)}",
            )
        return value

    def seeds(self, value: Any, key: str) -> tuple[int, ...]:
        if isinstance(value, int) and not isinstance(value, bool):
            return tuple(range(self.integer(value, key, minimum=1)))
        if not isinstance(value, list) or not value:
            raise self.fail(key, "expected a count or a non-empty list of integers")
        seeds = tuple(self.integer(s, f"{key}[{i}]") for i, s in enumerate(value))
        if len(set(seeds)) != len(seeds):
            raise self.fail(key, "a seed appears twice")
        return seeds


def read_toml(path: Path) -> tuple[dict[str, Any], str]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FuzzcError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise FuzzcError(f"{path}: cannot read it ({err})") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as err:
        raise FuzzcError(f"{path}: not valid TOML: {err}") from None


def load_experiment(path: str | Path) -> Experiment:
    """Read and check `path` (and its `tasks_from` file); nothing runs."""
    path = Path(path)
    data, text = read_toml(path)
    r = _Reader(path)
    r.known(data, TOP_KEYS, "")
    name = r.string(data.get("name", path.stem), "name")
    if "seeds" not in data:
        raise r.fail("seeds", "missing (a count or a list of training seeds)")
    seeds = r.seeds(data["seeds"], "seeds")
    tuning = r.seeds(data["tuning_seeds"], "tuning_seeds") if "tuning_seeds" in data else ()
    if set(tuning) & set(seeds):
        raise r.fail("tuning_seeds", "must be held out: they share seeds with `seeds`")
    raw_variants = data.get("variants", list(VARIANTS))
    if not isinstance(raw_variants, list) or not raw_variants:
        raise r.fail("variants", "expected a non-empty list of variant names")
    variants = tuple(r.string(v, f"variants[{i}]", VARIANTS) for i, v in enumerate(raw_variants))
    if len(set(variants)) != len(variants):
        raise r.fail("variants", "a variant appears twice")
    workers = r.integer(data["workers"], "workers", 1) if "workers" in data else None

    tables: dict[str, tuple[Path, dict[str, Any]]] = {}
    if "tasks_from" in data:
        source = path.parent / r.string(data["tasks_from"], "tasks_from")
        if not source.exists():
            raise r.fail("tasks_from", f"no such file {source}")
        other, _ = read_toml(source)
        _Reader(source).known(other, ("tasks",), "")
        for key, table in _Reader(source).table(other.get("tasks", {}), "tasks").items():
            tables[key] = (source, _Reader(source).table(table, f"tasks.{key}"))
    for key, table in r.table(data.get("tasks", {}), "tasks").items():
        table = r.table(table, f"tasks.{key}")
        if key in tables:  # this file's keys override the shared table's, key by key
            origin, base = tables[key]
            tables[key] = (path if "env" in table else origin, _merge(base, table))
        else:
            tables[key] = (path, table)
    if not tables:
        raise r.fail("tasks", "no task defined (add [tasks.<name>] tables or tasks_from)")
    if "select" in data:
        chosen = data["select"]
        if not isinstance(chosen, list) or not chosen:
            raise r.fail("select", "expected a non-empty list of task names")
        for i, key in enumerate(chosen):
            r.string(key, f"select[{i}]", tuple(tables))
        tables = {key: tables[key] for key in chosen}
    tasks = tuple(
        _task(key, origin, table, path, variants) for key, (origin, table) in tables.items()
    )
    sweep = _sweep(r, data["sweep"]) if "sweep" in data else None
    if sweep is not None and not tuning:
        raise r.fail("sweep", "a sweep needs held-out `tuning_seeds` to pick on")
    statistics = _statistics(r, data.get("statistics", {}))
    return Experiment(path, name, seeds, tuning, variants, tasks, sweep, statistics, workers, text)


def _merge(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _task(
    name: str, origin: Path, table: dict[str, Any], config: Path, variants: tuple[str, ...]
) -> Task:
    from fuzzc.environments import ENV_IDS, METRICS

    # Keys named in errors are those of the file that last set the table: the experiment's
    # own when it overrides a key, else tasks_from's.
    r = _Reader(config if origin == config else origin)
    where = f"tasks.{name}"
    r.known(table, TASK_KEYS, where)
    for required in ("env", "steps", "metric", "direction"):
        if required not in table:
            raise r.fail(f"{where}.{required}", "missing")
    env = r.string(table["env"], f"{where}.env", ENV_IDS)
    if env == "fuzzc/Highway-v0":
        import importlib.util

        if importlib.util.find_spec("highway_env") is None:
            raise r.fail(
                f"{where}.env", "fuzzc/Highway-v0 needs highway-env", hint="pip install highway-env"
            )
    known_metrics = METRICS[env]
    metric = r.string(table["metric"], f"{where}.metric", known_metrics)
    listed = table.get("metrics", [metric])
    if not isinstance(listed, list) or not listed:
        raise r.fail(f"{where}.metrics", "expected a non-empty list of metric names")
    metrics = tuple(
        r.string(m, f"{where}.metrics[{i}]", known_metrics) for i, m in enumerate(listed)
    )
    if metric not in metrics:
        metrics = (metric, *metrics)
    efficiency = ""
    if "efficiency_metric" in table:
        efficiency = r.string(
            table["efficiency_metric"], f"{where}.efficiency_metric", known_metrics
        )
    efficiency_direction = ""
    if "efficiency_direction" in table:
        efficiency_direction = r.string(
            table["efficiency_direction"], f"{where}.efficiency_direction", DIRECTIONS
        )
    elif efficiency not in ("", metric, "return"):
        raise r.fail(f"{where}.efficiency_direction", "missing (up or down for that metric)")
    violation = None
    if "violation" in table:
        violation = r.string(table["violation"], f"{where}.violation", known_metrics)
    rules = None
    if "rules" in table:
        rules = (origin.parent / r.string(table["rules"], f"{where}.rules")).resolve()
        if not rules.exists():
            raise r.fail(f"{where}.rules", f"no such file {rules}")
        from fuzzc.api import load_system

        try:
            load_system(rules)
        except FuzzcError as err:
            raise r.fail(f"{where}.rules", str(err)) from None
    own: tuple[str, ...] = ()
    if "variants" in table:
        listed = table["variants"]
        if not isinstance(listed, list) or not listed:
            raise r.fail(f"{where}.variants", "expected a non-empty list of variant names")
        names = {r.string(v, f"{where}.variants[{i}]", variants) for i, v in enumerate(listed)}
        own = tuple(v for v in variants if v in names)
    if rules is None and any(v != "drl" for v in own or variants):
        raise r.fail(f"{where}.rules", "missing (every variant but drl needs the rules)")
    steps = r.integer(table["steps"], f"{where}.steps", 1)
    eval_every = r.integer(table.get("eval_every", max(1, steps // 10)), f"{where}.eval_every", 1)
    mappings = {}
    for key in ("env_kwargs", "learner", "train"):
        mappings[key] = dict(r.table(table.get(key, {}), f"{where}.{key}"))
    r.known(mappings["train"], TRAIN_KEYS, f"{where}.train")
    return Task(
        name=name,
        env=env,
        rules=rules,
        steps=steps,
        metric=metric,
        direction=r.string(table["direction"], f"{where}.direction", DIRECTIONS),
        algo=r.string(table.get("algo", "ppo"), f"{where}.algo", ("ppo", "sac")),
        n_envs=r.integer(table.get("n_envs", 4), f"{where}.n_envs", 1),
        shift=r.string(table.get("shift", "both"), f"{where}.shift", SHIFTS),
        train_shift=r.string(
            table.get("train_shift", "none"), f"{where}.train_shift", TRAIN_SHIFTS
        ),
        metrics=metrics,
        efficiency_metric=efficiency,
        efficiency_direction=efficiency_direction,
        violation=violation,
        violation_unit=r.string(
            table.get("violation_unit", "episode"), f"{where}.violation_unit", VIOLATION_UNITS
        ),
        eval_every=eval_every,
        eval_episodes=r.integer(table.get("eval_episodes", 5), f"{where}.eval_episodes", 1),
        final_episodes=r.integer(table.get("final_episodes", 20), f"{where}.final_episodes", 1),
        variants=own,
        **mappings,
    )


def _sweep(r: _Reader, data: Any) -> Sweep:
    table = r.table(data, "sweep")
    r.known(table, (*SWEEP_KEYS, "steps"), "sweep")
    grid: dict[str, tuple[Any, ...]] = {}
    for key in SWEEP_KEYS:
        if key not in table:
            continue
        values = table[key]
        if not isinstance(values, list) or not values:
            raise r.fail(f"sweep.{key}", "expected a non-empty list of values")
        for i, value in enumerate(values):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise r.fail(f"sweep.{key}[{i}]", f"expected a number, found {value!r}")
        grid[key] = tuple(values)
    if not grid:
        raise r.fail("sweep", f"no key to sweep (use {', '.join(SWEEP_KEYS)})")
    steps = r.integer(table["steps"], "sweep.steps", 1) if "steps" in table else None
    return Sweep(grid, steps)


def _statistics(r: _Reader, data: Any) -> Statistics:
    table = r.table(data, "statistics")
    r.known(table, ("bootstrap", "confidence", "seed"), "statistics")
    confidence = table.get("confidence", 0.95)
    if not isinstance(confidence, float) or not 0 < confidence < 1:
        raise r.fail("statistics.confidence", f"expected a number in (0, 1), found {confidence!r}")
    return Statistics(
        bootstrap=r.integer(table.get("bootstrap", 2000), "statistics.bootstrap", 100),
        confidence=confidence,
        seed=r.integer(table.get("seed", 0), "statistics.seed"),
    )

"""What PPO and SAC really share: environments, seeding, evaluation, checkpoints, metrics.

Vector environments: `make_vector_env` builds Gymnasium's SyncVectorEnv (or AsyncVectorEnv)
with autoreset mode SAME_STEP (Gymnasium >= 1.1, which added the modes; written against
1.4.0, whose default is NEXT_STEP): when a sub-environment's episode ends, the
observation returned is already the next episode's first one, and the final observation and
info are in `info["final_obs"]` / `info["final_info"]` (masks `_final_obs` / `_final_info`).
The learners bootstrap a truncated episode from that final observation. (The default mode,
NEXT_STEP, would instead return the final observation and spend the next step on a reset whose
action is ignored; every buffer would then need a mask for those steps.)

Features: when a learner is given feature names, `read_features` turns `info["features"]`
(a mapping of name -> array over sub-environments, as fuzzc environments provide) into an
(n_envs, n_features) float tensor, columns in the order of the names.

Checkpoints: `save_checkpoint` writes `torch.save` bytes through `fuzzc.files.write_atomic`, so
a run killed mid-write leaves the previous checkpoint intact; `load_checkpoint` reads them with
`weights_only=True` (states hold only tensors and plain Python values).
"""

from __future__ import annotations

import csv
import io
import numbers
import random
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from torch import Tensor

from fuzzc.files import write_atomic

EnvSpec = str | Callable[[], gym.Env]
Act = Callable[[Tensor, Tensor | None], Tensor]


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


class RandomStream:
    """A learner's own stream of torch's global random numbers.

    Policies draw with torch's global generator (`Distribution.sample`, `randn_like` take no
    generator), so two learners alive in one process would otherwise interleave their draws
    and neither run would be reproducible. Each learner keeps the generator state it left off
    at and swaps it in while it runs (`with stream.active(): ...`), then restores the outer one;
    `paused()` swaps the outer one back for a while (callbacks run so: whatever they draw
    leaves the run unchanged).
    """

    def __init__(self) -> None:
        self.state = torch.get_rng_state()
        self.outer = self.state
        self.running = False

    @contextmanager
    def active(self) -> Iterator[None]:
        if self.running:  # re-entered (a callback that evaluates, say): already swapped in
            yield
            return
        self.outer = torch.get_rng_state()
        torch.set_rng_state(self.state)
        self.running = True
        try:
            yield
        finally:
            self.running = False
            self.state = torch.get_rng_state()
            torch.set_rng_state(self.outer)

    @contextmanager
    def paused(self) -> Iterator[None]:
        if not self.running:
            yield
            return
        mine = torch.get_rng_state()
        torch.set_rng_state(self.outer)
        self.running = False
        try:
            yield
        finally:
            self.running = True
            self.outer = torch.get_rng_state()
            torch.set_rng_state(mine)

    def current(self) -> Tensor:
        """The stream's state now (for a checkpoint), whether or not it is swapped in."""
        return torch.get_rng_state() if self.running else self.state.clone()

    def restore(self, state: Tensor) -> None:
        if self.running:
            torch.set_rng_state(state)
        else:
            self.state = state.clone()


def boundary_seed(seed: int, index: int) -> int:
    """The reset seed at checkpoint boundary `index`: distinct per boundary and per run seed."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def env_factory(env: EnvSpec, env_kwargs: Mapping[str, Any] | None = None) -> Callable[[], gym.Env]:
    """A zero-argument constructor from a registered id (with keyword arguments) or a callable."""
    if isinstance(env, str):
        if env.startswith("fuzzc/"):
            import fuzzc.agents.envs  # noqa: F401  (registers the fuzzc/ ids)
        kwargs = dict(env_kwargs or {})
        return lambda: gym.make(env, **kwargs)
    if env_kwargs:
        raise ValueError("env_kwargs apply to an environment id, not to a constructor")
    return env


def make_vector_env(
    env: EnvSpec,
    n_envs: int,
    asynchronous: bool = False,
    env_kwargs: Mapping[str, Any] | None = None,
) -> gym.vector.VectorEnv:
    if n_envs < 1:
        raise ValueError("n_envs must be at least 1")
    factory = env_factory(env, env_kwargs)
    kind = gym.vector.AsyncVectorEnv if asynchronous else gym.vector.SyncVectorEnv
    return kind([factory] * n_envs, autoreset_mode=AutoresetMode.SAME_STEP)


def read_features(info: Mapping[str, Any], names: Sequence[str] | None) -> Tensor | None:
    """info["features"] (name -> per-sub-environment values) as an (N, len(names)) tensor."""
    if not names:
        return None
    features = info.get("features")
    if features is None:
        raise KeyError("the environment puts no 'features' in info; it has no named features")
    try:  # one array of every name's values (a rollout reads this on every vector step)
        rows = np.array([features[name] for name in names], dtype=np.float32)
    except KeyError:
        missing = [name for name in names if name not in features]
        raise KeyError(f"no feature(s) {', '.join(missing)}; have {', '.join(features)}") from None
    if rows.ndim == 2:
        return torch.from_numpy(rows.T.copy())
    columns = [np.asarray(features[name], dtype=np.float32) for name in names]
    return torch.from_numpy(np.stack(columns, axis=-1).reshape(len(columns[0]), len(names)))


def as_obs(array: np.ndarray) -> Tensor:
    """An observation batch as a tensor sharing the array's memory; float64 becomes float32."""
    tensor = torch.from_numpy(array)
    return tensor.float() if tensor.dtype == torch.float64 else tensor


def final_observations(info: Mapping[str, Any], next_obs: np.ndarray, ended: np.ndarray) -> Tensor:
    """`next_obs` with each ended sub-environment's row replaced by its episode's last obs."""
    real = next_obs.copy()
    for i in np.flatnonzero(ended):
        real[i] = info["final_obs"][i]
    return as_obs(real)


def final_features(info: Mapping[str, Any], names: Sequence[str] | None) -> Tensor | None:
    """The features of each episode's final observation (rows of sub-environments that ended)."""
    if not names:
        return None
    return read_features(info["final_info"], names)


def action_bounds(space: spaces.Box) -> tuple[Tensor, Tensor]:
    low = torch.as_tensor(np.asarray(space.low, dtype=np.float32))
    high = torch.as_tensor(np.asarray(space.high, dtype=np.float32))
    return low, high


def clip_grad_norm(parameters: Sequence[torch.nn.Parameter], max_norm: float) -> None:
    """Scale the gradients so their global L2 norm is at most `max_norm` (as
    torch.nn.utils.clip_grad_norm_ does, in four foreach ops without its per-call grouping,
    which costs more than the arithmetic at these sizes)."""
    grads = [p.grad for p in parameters if p.grad is not None]
    if not grads:
        return
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    torch._foreach_mul_(grads, torch.clamp(max_norm / (total + 1e-6), max=1.0))


class EpisodeTracker:
    """Returns and lengths of the episodes running in each sub-environment (numpy, per step)."""

    def __init__(self, n_envs: int) -> None:
        self.returns = np.zeros(n_envs)
        self.lengths = np.zeros(n_envs, dtype=np.int64)
        self.finished_returns: list[float] = []
        self.finished_lengths: list[int] = []
        self.total = 0

    def step(self, rewards: np.ndarray, ended: np.ndarray) -> None:
        self.returns += rewards
        self.lengths += 1
        if ended.any():
            self.finished_returns.extend(self.returns[ended].tolist())
            self.finished_lengths.extend(self.lengths[ended].tolist())
            self.total += int(ended.sum())
            self.returns[ended] = 0.0
            self.lengths[ended] = 0

    def restart(self) -> None:
        """Forget the running episodes (the environments were reset at a checkpoint boundary)."""
        self.returns[:] = 0.0
        self.lengths[:] = 0

    def drain(self) -> tuple[list[float], list[int]]:
        """The episodes finished since the last call."""
        done = (self.finished_returns, self.finished_lengths)
        self.finished_returns, self.finished_lengths = [], []
        return done


def summarise(returns: list[float], lengths: list[int]) -> dict[str, float]:
    return {
        "return_mean": float(np.mean(returns)) if returns else float("nan"),
        "length_mean": float(np.mean(lengths)) if lengths else float("nan"),
    }


def evaluate(
    act: Act,
    env: EnvSpec,
    episodes: int = 10,
    seed: int = 0,
    feature_names: Sequence[str] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> np.ndarray:
    """The return of `episodes` episodes, one per sub-environment of a vector env, run at once.

    `act(obs, features)` gives the batch of actions (a tensor in the space's type); Box actions
    are clipped into bounds. Sub-environment i is reset with seed `seed + i`.
    """
    envs = make_vector_env(env, episodes, env_kwargs=env_kwargs)
    try:
        space = envs.single_action_space
        bounds = action_bounds(space) if isinstance(space, spaces.Box) else None
        obs, info = envs.reset(seed=seed)
        totals = np.zeros(episodes)
        running = np.ones(episodes, dtype=bool)
        with torch.inference_mode():
            while running.any():
                action = act(torch.from_numpy(obs), read_features(info, feature_names))
                if bounds is not None:
                    action = torch.clamp(action, bounds[0], bounds[1])
                obs, rewards, terminated, truncated, info = envs.step(action.numpy())
                totals += rewards * running
                running &= ~(terminated | truncated)
        return totals
    finally:
        envs.close()


Callback = Callable[[dict[str, Any]], None]


class Learner:
    """What PPO and SAC set up and keep alike; the algorithm itself stays in its own file.

    A learner's `__init__` reads top to bottom as:

        obs_space, action_space = self._open(env, config, feature_names, env_kwargs)
        ...its networks, optimisers and buffer...
        self._start()

    `_open` sets torch's threads, seeds everything and builds the vector environment; `_start`,
    once the networks have drawn their initial weights, makes the episode tracker, resets the
    environments with the run's seed and starts the run's own random stream (RandomStream).
    Checkpoint boundaries (`_boundary`) reset the environments with a seed derived from the
    run's seed and the boundary, then save; `_common_state` and `_resume` are the parts of a
    checkpoint every learner has (algorithm tag, config, episodes, last boundary, random state).
    """

    algo = ""  # the checkpoint's tag
    config: Any
    step: int

    def _open(
        self,
        env: EnvSpec,
        config: Any,
        feature_names: Sequence[str] | None,
        env_kwargs: Mapping[str, Any] | None,
    ) -> tuple[spaces.Space, spaces.Space]:
        self.config = config
        torch.set_num_threads(config.num_threads)
        seed_everything(config.seed)
        self.env, self.env_kwargs = env, dict(env_kwargs or {})
        self.feature_names = tuple(feature_names) if feature_names else None
        self.envs = make_vector_env(env, config.n_envs, config.async_envs, env_kwargs)
        return self.envs.single_observation_space, self.envs.single_action_space

    def _start(self) -> None:
        self.tracker = EpisodeTracker(self.config.n_envs)
        self._boundary_done = 0
        self._reset_envs(self.config.seed)
        # From here on the run draws from its own stream (see RandomStream).
        self.random = RandomStream()

    def _reset_envs(self, seed: int) -> None:
        obs, info = self.envs.reset(seed=seed)
        self.obs = as_obs(obs)
        self.features = read_features(info, self.feature_names)
        self.tracker.restart()

    def _boundary(self, index: int, checkpoint: str | Path | None) -> None:
        """Checkpoint boundary `index` (an iteration or a step): reset, then save."""
        self._reset_envs(boundary_seed(self.config.seed, index))
        self._boundary_done = index
        if checkpoint is not None:
            self.save(checkpoint)

    # ---- acting -------------------------------------------------------------------------
    def act(self, obs: Tensor, features: Tensor | None = None) -> Tensor:
        raise NotImplementedError

    def evaluate(self, episodes: int = 10, seed: int | None = None) -> np.ndarray:
        """Returns of `episodes` deterministic episodes on fresh environments."""
        seed = self.config.seed + 10_000 if seed is None else seed
        return evaluate(self.act, self.env, episodes, seed, self.feature_names, self.env_kwargs)

    # ---- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def _common_state(self) -> dict[str, Any]:
        return {
            "algo": self.algo,
            "config": asdict(self.config),
            "episodes": self.tracker.total,
            "boundary_done": self._boundary_done,
            "torch_rng": self.random.current(),
        }

    def save(self, path: str | Path) -> None:
        save_checkpoint(path, self.state_dict())

    def _read(self, path: str | Path) -> dict[str, Any]:
        """A checkpoint of this algorithm written with this config."""
        state = load_checkpoint(path)
        if state.get("algo") != self.algo:
            raise ValueError(f"{path}: not a {self.algo.upper()} checkpoint")
        if state["config"] != asdict(self.config):
            name = type(self.config).__name__
            raise ValueError(f"{path}: checkpoint was written with another {name}")
        return state

    def _resume(self, state: Mapping[str, Any]) -> None:
        """After the algorithm's own parts (and its step counter) are restored."""
        self.tracker = EpisodeTracker(self.config.n_envs)
        self.tracker.total = int(state["episodes"])
        self._boundary_done = int(state["boundary_done"])
        if self.step > 0:  # the boundary's reset, as the unbroken run did before saving
            self._reset_envs(boundary_seed(self.config.seed, self._boundary_done))
        self.random.restore(state["torch_rng"])

    def close(self) -> None:
        self.envs.close()


def save_checkpoint(path: str | Path, state: Mapping[str, Any]) -> None:
    buffer = io.BytesIO()
    torch.save(dict(state), buffer)
    write_atomic(path, buffer.getvalue())


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """A learner's checkpoint; a missing, truncated or foreign file is one FuzzcError."""
    from fuzzc.errors import FuzzcError

    try:
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
    except OSError as err:
        raise FuzzcError(f"{path}: cannot read: {err.strerror or err}") from None
    except Exception as err:  # noqa: BLE001 - torch raises many kinds for a damaged file
        raise FuzzcError(f"{path}: not a readable checkpoint ({type(err).__name__})") from None
    if not isinstance(state, dict):
        raise FuzzcError(f"{path}: not a readable checkpoint (no state inside)")
    return state


class MetricsLog:
    """Rows of metrics in a CSV file, rewritten atomically on every append.

    Columns are the union of the rows' keys in order of first appearance. With `resume_step`,
    rows already in the file up to that step are kept and later ones dropped (they belong to
    the part of a killed run that the checkpoint did not cover).

    When the `tensorboard` package is installed, every appended row also goes to TensorBoard
    event files in `tensorboard/<file stem>/` beside the CSV (`tensorboard --logdir RUN_DIR`):
    each numeric column a scalar of that name at global step `row["step"]`, flushed on every
    append so a killed run keeps what it logged. A resumed log purges the events past
    `resume_step` (TensorBoard's purge_step), as the CSV drops those rows; a fresh one removes
    the events an earlier run left there. Without tensorboard only the CSV is written.
    """

    def __init__(self, path: str | Path, resume_step: int | None = None) -> None:
        self.path = Path(path)
        self.rows: list[dict[str, Any]] = []
        if resume_step is not None and self.path.exists():
            with self.path.open(newline="") as handle:
                for row in csv.DictReader(handle):
                    if float(row["step"]) <= resume_step:
                        self.rows.append(row)
        self.events = _event_writer(self.path, resume_step)

    def append(self, row: Mapping[str, Any]) -> None:
        self.rows.append(dict(row))
        fields: dict[str, None] = {}
        for r in self.rows:
            fields.update(dict.fromkeys(r))
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=list(fields), lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.rows)
        write_atomic(self.path, text.getvalue())
        if self.events is not None:
            step = int(float(row["step"]))
            for name, value in row.items():
                if name != "step" and isinstance(value, numbers.Real):
                    self.events.add_scalar(name, float(value), step)
            self.events.flush()

    def close(self) -> None:
        if self.events is not None:
            self.events.close()
            self.events = None


def _event_writer(path: Path, resume_step: int | None) -> Any:
    """A TensorBoard SummaryWriter for the log at `path`, or None without tensorboard."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is an optional extra: the CSV alone is the record
        return None
    directory = path.parent / "tensorboard" / path.stem
    if resume_step is None:  # a fresh log: an earlier run's events would overlap its steps
        for old in directory.glob("events.out.tfevents.*"):
            old.unlink()
        return SummaryWriter(str(directory))
    return SummaryWriter(str(directory), purge_step=resume_step + 1)

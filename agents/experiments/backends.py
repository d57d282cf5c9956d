"""Where the runs execute: this process (one worker), a local process pool, or Ray.

Every backend calls `cells.complete` on each run and writes through the same run directories, so
the backends differ only in where the work happens: the same configuration and seeds give the
same run directories, hence the same table.

Workers run one torch thread each (OMP_NUM_THREADS=1, OMP_WAIT_POLICY=PASSIVE, so an idle
OpenMP thread does not spin on a core another worker needs), and ignore SIGINT: Ctrl-C reaches
the whole process group, and only the parent decides what stopping means (it terminates the
workers; their half-written runs resume next time).
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Sequence
from typing import Any

from fuzzc.agents.experiments.plan import Run
from fuzzc.errors import FuzzcError

BACKENDS = ("local", "ray")
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}

Done = Callable[[dict[str, Any]], None]


def attempt(run: Run) -> dict[str, Any]:
    """Complete one run; a failure comes back as data (one line), not as a worker's traceback."""
    from fuzzc.agents.experiments.cells import complete

    try:
        return complete(run)
    except FuzzcError as err:
        return {"label": run.label, "done": "failed", "error": str(err), "wall_s": 0.0}
    except Exception as err:  # noqa: BLE001  (one run's crash must not lose the others)
        first = str(err).splitlines()[0] if str(err) else ""
        message = f"{type(err).__name__}: {first}"  # one line: a tensor's repr can run to pages
        return {"label": run.label, "done": "failed", "error": message, "wall_s": 0.0}


def _init_worker() -> None:
    import torch

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(1)


def execute(
    runs: Sequence[Run],
    workers: int,
    backend: str = "local",
    address: str | None = None,
    on_done: Done | None = None,
) -> list[dict[str, Any]]:
    if backend not in BACKENDS:
        raise FuzzcError(f"unknown --backend {backend!r}", hint="use local or ray")
    if not runs:
        return []
    if backend == "ray":
        return _ray(runs, workers, address, on_done)
    if workers == 1:
        return _here(runs, on_done)
    return _pool(runs, workers, on_done)


def _report(result: dict[str, Any], results: list[dict[str, Any]], on_done: Done | None) -> None:
    results.append(result)
    if on_done is not None:
        on_done(result)


def _here(runs: Sequence[Run], on_done: Done | None) -> list[dict[str, Any]]:
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    results: list[dict[str, Any]] = []
    try:
        for run in runs:
            _report(attempt(run), results, on_done)
    finally:
        torch.set_num_threads(threads)
    return results


def _pool(runs: Sequence[Run], workers: int, on_done: Done | None) -> list[dict[str, Any]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    saved = {key: os.environ.get(key) for key in WORKER_ENV}
    os.environ.update(WORKER_ENV)  # spawned workers read these before torch starts
    results: list[dict[str, Any]] = []
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(runs)),
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
    )
    try:
        futures = [pool.submit(attempt, run) for run in runs]
        for future in as_completed(futures):
            _report(future.result(), results, on_done)
    except BaseException:
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()  # their runs stay half-written, to resume next time
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    pool.shutdown(wait=True)
    return results


def _ray_attempt(run: Run) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    return attempt(run)


def _ray(
    runs: Sequence[Run], workers: int, address: str | None, on_done: Done | None
) -> list[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise FuzzcError(
            "--backend ray needs ray", hint='pip install "fuzzc-toolkit[ray]" (or ray)'
        ) from None
    settings: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
    if address:
        settings["address"] = address
    else:
        settings["num_cpus"] = workers
    settings["runtime_env"] = {"env_vars": dict(WORKER_ENV)}
    try:
        ray.init(**settings)
    except (ConnectionError, ValueError, RuntimeError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise FuzzcError(f"--ray-address {address or 'local'}: {first}") from None
    results: list[dict[str, Any]] = []
    pending: list[Any] = []
    try:
        remote = ray.remote(num_cpus=1)(_ray_attempt)
        pending = [remote.remote(run) for run in runs]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            _report(ray.get(ready[0]), results, on_done)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        ray.shutdown()
    return results

"""How many threads one evaluation uses, chosen per call from the work it holds.

torch runs an operation on several threads when it holds more than 32,768 values, and between
operations its OpenMP workers spin-wait for the next one unless `OMP_WAIT_POLICY=PASSIVE` is
set before torch loads. A fuzzy system's batch is many short operations: on a quiet machine the
second thread gains little on them, and when another process keeps a core busy the spinning
worker and the main thread share the remaining core, so every call slows down several times
(measured: 0.36x to 0.7x of the quiet speed on a 2-core machine; 9 ms instead of 0.8 ms per call
for a 4-rule Takagi-Sugeno system at 16,384 rows with a test suite running beside it).

So a call runs on one thread unless it holds at least `PARALLEL_WORK` element operations (then
each operation is long enough for a fork and join to pay) and cores are idle, now and lately:
/proc/loadavg, read only for such calls, says how many (its runnable count now, and its
1-minute average, which must leave a core free for more than 3/4 of the last minute: see
`RECENT_SHARE`), never more than the process's CPU affinity allows (a process pinned to one
core of two runs on one thread). A second core that is busy, or was lately, costs a call
nothing; the price is that a sustained run of large calls on an otherwise idle machine raises
the average itself and then alternates between two threads and one.
Where that allows more than one thread, whether more threads are faster is measured, not
assumed (`Choice`): a call site times its first large call on one thread and the next on the
allowed count, keeps the faster per unit of work for calls of that size, and times the other
again every `REPROBE` calls (the machine's load changes). On the 2-core machine this project
runs on, with OMP_WAIT_POLICY=PASSIVE, two threads made an exact Mamdani call with Einstein
norms 2.2x slower than one (investment_portfolio at 10,000 rows: 161 against 73 ms, quiet),
where the work-size rule alone would have chosen two.
`torch.set_num_threads` is process-wide: the setting is changed for the call and restored after
it, which costs well under a microsecond; a program that calls modules from several Python
threads at once may see one of them run on one thread where it would have had two, nothing
worse. `FUZZC_THREADS=N` fixes the count instead (N = 0: leave torch's setting alone). Only
evaluation is governed: a call that builds a graph keeps torch's setting, since its backward
pass runs under it anyway.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager

import torch

# Element operations (about one per float read or written) of a call below which one thread
# wins: ~20 ms of arithmetic on one core, where a fork and join per operation is noise.
PARALLEL_WORK = 1 << 25

# A core that other processes kept busy for more than this share of the last minute (the
# 1-minute load average less this process's own thread) counts as busy: work that comes and
# goes (a periodic job; a benchmark's spinner between its pauses) is likely back within a long
# call, and a call on two threads that meets it runs several times slower than on one.
RECENT_SHARE = 0.25


def _fixed() -> int | None:
    value = os.environ.get("FUZZC_THREADS", "").strip()
    if not value:
        return None
    try:
        return max(0, int(value))
    except ValueError:
        return None


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity (taskset, a container's cpuset),
    not the machine's count, which torch's default thread count follows."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no affinity call (macOS, Windows)
        return os.cpu_count() or 1


def idle_cores() -> int:
    """Cores this process may use with nothing else to run, now or lately (at least 1: the
    caller's own)."""
    cores = usable_cores()
    if cores == 1:
        return 1
    try:
        with open("/proc/loadavg", encoding="ascii") as f:
            fields = f.read().split()
        recent, running = float(fields[0]), int(fields[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return cores
    return idle_of(cores, recent, running)


def idle_of(cores: int, recent: float, running: int) -> int:
    """`idle_cores` from /proc/loadavg's 1-minute average `recent` and runnable count
    `running` (both counting the thread that reads them)."""
    busy_now = running - 1
    others = recent - 1.0
    busy_lately = math.ceil(others - RECENT_SHARE) if others > RECENT_SHARE else 0
    return max(1, cores - max(busy_now, busy_lately))


def threads_for(work: int, configured: int | None = None) -> int:
    """The thread count for a call of `work` element operations (`configured`: torch's
    setting, where the caller has read it already)."""
    if configured is None:
        configured = torch.get_num_threads()
    fixed = _fixed()
    if fixed is not None:
        return configured if fixed == 0 else fixed
    if work < PARALLEL_WORK or configured == 1:
        return 1
    return min(configured, idle_cores())


# After this many calls of a size, the thread count not in use is timed again once.
REPROBE = 64


class Choice:
    """For one call site and size of call: seconds per unit of work measured on one thread and
    on more, and which to use next (see the module docstring)."""

    __slots__ = ("calls", "seconds")

    def __init__(self) -> None:
        self.calls = 0
        self.seconds: dict[int, float] = {}  # thread count -> seconds per unit of work

    def pick(self, allowed: int) -> int:
        """The thread count for the next call, `allowed` (more than one) being the most."""
        one, many = self.seconds.get(1), self.seconds.get(allowed)
        if one is None:
            return 1
        if many is None:
            return allowed
        self.calls += 1
        faster, slower = (1, allowed) if one <= many else (allowed, 1)
        return slower if self.calls % REPROBE == 0 else faster

    def record(self, count: int, work: int, seconds: float) -> None:
        rate = seconds / work
        previous = self.seconds.get(count)
        # Half the weight to the newest: one slow call (a neighbour's burst) does not decide.
        self.seconds[count] = rate if previous is None else 0.5 * (previous + rate)


@contextmanager
def threads(work: int, choices: dict[int, Choice] | None = None) -> Iterator[None]:
    """Run the block on `threads_for(work)` threads, then restore torch's setting. Where that
    allows more than one and the call site keeps `choices` (one `Choice` per power of two of
    work), the count is the measured choice and the block is timed for it. A context manager,
    not a wrapper, so the block's warnings keep their stack levels."""
    configured = torch.get_num_threads()
    wanted = threads_for(work, configured)
    choice = None
    if wanted > 1 and choices is not None and _fixed() is None:
        choice = choices.get(work.bit_length())
        if choice is None:
            choice = choices[work.bit_length()] = Choice()
        wanted = choice.pick(wanted)
    if wanted != configured:
        torch.set_num_threads(wanted)
    started = time.perf_counter()
    try:
        yield
    finally:
        if wanted != configured:
            torch.set_num_threads(configured)
    if choice is not None:
        choice.record(wanted, work, time.perf_counter() - started)

"""Threads per call (fuzzc/compiler/threads.py): one for ordinary calls, more only for large
calls on idle cores, and torch's own setting restored after every call."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from fuzzc.compiler import threads
from fuzzc.compiler.compile import compile_system
from fuzzc.interop import load

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def two_threads(monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    monkeypatch.delenv("FUZZC_THREADS", raising=False)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(before)


def test_small_calls_run_on_one_thread(two_threads: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(threads, "idle_cores", lambda: 2)
    assert threads.threads_for(threads.PARALLEL_WORK - 1) == 1
    assert threads.threads_for(threads.PARALLEL_WORK) == 2


def test_large_calls_take_only_idle_cores(
    two_threads: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(threads, "idle_cores", lambda: 1)  # another process keeps a core busy
    assert threads.threads_for(10 * threads.PARALLEL_WORK) == 1


def test_fuzzc_threads_fixes_the_count(two_threads: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FUZZC_THREADS", "2")
    assert threads.threads_for(1) == 2
    monkeypatch.setenv("FUZZC_THREADS", "0")  # torch's own setting, untouched
    assert threads.threads_for(1) == 2


def test_the_setting_is_restored_after_each_call(
    two_threads: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    from fuzzc.compiler.stacked import StackedExact

    with threads.threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == 2
    seen = []
    original = StackedExact.__call__

    def spy(self, *args):  # type: ignore[no-untyped-def]
        seen.append(torch.get_num_threads())
        return original(self, *args)

    monkeypatch.setattr(StackedExact, "__call__", spy)
    module = compile_system(load(ROOT / "rules" / "tipper.fz"), "exact", torch.float64)
    with torch.no_grad():
        module(torch.rand(4000, 2, dtype=torch.float64))
    assert seen == [1]  # a batch of 4000 rows: one thread
    assert torch.get_num_threads() == 2


def test_idle_cores_reads_the_run_queue() -> None:
    cores = os.cpu_count() or 1
    assert 1 <= threads.idle_cores() <= cores


def test_a_process_pinned_to_one_core_runs_on_one_thread(
    two_threads: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert threads.usable_cores() == 1
    assert threads.idle_cores() == 1
    assert threads.threads_for(10 * threads.PARALLEL_WORK) == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert threads.usable_cores() == 2


def test_a_core_busy_now_or_lately_is_not_idle() -> None:
    # /proc/loadavg counts the thread that reads it, in the runnable count and in the average
    assert threads.idle_of(2, recent=1.0, running=1) == 2  # only this process, for a minute
    assert threads.idle_of(2, recent=1.1, running=1) == 2
    assert threads.idle_of(2, recent=1.0, running=2) == 1  # another process running now
    # a spinner that ran a third of the last minute and is paused right now: still busy
    assert threads.idle_of(2, recent=1.33, running=1) == 1
    assert threads.idle_of(4, recent=2.5, running=1) == 2
    assert threads.idle_of(2, recent=9.0, running=9) == 1  # never less than the caller's own


def test_large_calls_wait_for_a_core_idle_for_the_last_minute(
    two_threads: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    real_open = open

    def loadavg(text: str):  # type: ignore[no-untyped-def]
        def fake(path, *args, **kwargs):  # type: ignore[no-untyped-def]
            if path == "/proc/loadavg":
                import io

                return io.StringIO(text)
            return real_open(path, *args, **kwargs)

        return fake

    monkeypatch.setattr("builtins.open", loadavg("1.05 1.00 0.90 1/120 4242\n"))
    assert threads.threads_for(10 * threads.PARALLEL_WORK) == 2
    monkeypatch.setattr("builtins.open", loadavg("1.40 1.10 0.90 1/120 4242\n"))
    assert threads.threads_for(10 * threads.PARALLEL_WORK) == 1


def test_a_call_site_keeps_the_thread_count_that_measured_faster() -> None:
    choice = threads.Choice()
    assert choice.pick(2) == 1  # nothing measured: one thread first
    choice.record(1, 1000, 0.010)
    assert choice.pick(2) == 2  # then the allowed count
    choice.record(2, 1000, 0.020)  # two threads slower (as on the 2-core machine, passive)
    picks = [choice.pick(2) for _ in range(2 * threads.REPROBE)]
    assert picks.count(1) == 2 * threads.REPROBE - 2  # one thread, but the other timed again
    assert picks.count(2) == 2
    choice.record(2, 1000, 0.002)  # the machine changed: two threads now much faster
    assert choice.seconds[2] == pytest.approx(0.5 * (0.020 + 0.002) / 1000)
    assert choice.pick(2) == 1  # one fast call halves the gap, does not decide
    choice.record(2, 1000, 0.002)
    assert choice.pick(2) == 2


def test_a_measured_call_times_one_thread_then_more_and_restores_the_setting(
    two_threads: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(threads, "idle_cores", lambda: 2)
    choices: dict[int, threads.Choice] = {}
    work = threads.PARALLEL_WORK
    seen = []
    for _ in range(3):
        with threads.threads(work, choices):
            seen.append(torch.get_num_threads())
    assert seen[:2] == [1, 2] and seen[2] in (1, 2)
    assert set(choices[work.bit_length()].seconds) == {1, 2}
    assert torch.get_num_threads() == 2  # the caller's setting restored


def test_large_calls_of_a_module_measure_their_thread_count(
    two_threads: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(threads, "idle_cores", lambda: 2)
    module = compile_system(load(ROOT / "rules" / "tipper.fz"), "exact", torch.float64)
    with torch.no_grad():
        module(torch.zeros(2, 2, dtype=torch.float64))  # builds the stacked plan
        rows = threads.PARALLEL_WORK // module._prepared()[0].cost_per_row + 1
        x = torch.rand(rows, 2, dtype=torch.float64) * 10
        first, second = module(x), module(x)
    assert torch.equal(first, second)
    (choice,) = module._thread_choices.values()
    assert set(choice.seconds) == {1, 2}

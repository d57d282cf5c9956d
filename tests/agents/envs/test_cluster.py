"""ClusterAlloc: the Erlang C latency model, energy and the SLA metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fuzzc.agents.envs.cluster import ClusterAllocEnv, erlang_c


def erlang_c_direct(servers: int, offered: float) -> float:
    """The textbook formula in log space, for comparison."""
    logs = [k * math.log(offered) - math.lgamma(k + 1) for k in range(servers)]
    last = (
        servers * math.log(offered)
        - math.lgamma(servers + 1)
        + math.log(servers / (servers - offered))
    )
    top = max(*logs, last)
    total = sum(math.exp(v - top) for v in logs) + math.exp(last - top)
    return math.exp(last - top) / total


def test_erlang_c_known_value() -> None:
    assert erlang_c(2, 1.0) == pytest.approx(1 / 3)
    assert erlang_c(1, 0.5) == pytest.approx(0.5)  # M/M/1: P(wait) = rho


@pytest.mark.parametrize(("servers", "offered"), [(8, 6.0), (64, 60.0), (500, 480.0)])
def test_erlang_c_is_stable_for_large_clusters(servers: int, offered: float) -> None:
    value = erlang_c(servers, offered)
    assert 0.0 < value < 1.0
    assert value == pytest.approx(erlang_c_direct(servers, offered), rel=1e-9)


def test_more_servers_mean_lower_latency_and_more_energy() -> None:
    results = {}
    for scale in (0.0, 1.0):
        env = ClusterAllocEnv(max_steps=20)
        env.reset(seed=1)
        for _ in range(20):
            _, _, _, truncated, info = env.step(np.array([scale, 0.0], dtype=np.float32))
        results[scale] = info["metrics"]
    assert results[1.0]["avg_latency_ms"] < results[0.0]["avg_latency_ms"]
    assert results[1.0]["energy_cost"] > results[0.0]["energy_cost"]


def test_too_few_servers_violate_the_sla_and_shedding_helps() -> None:
    metrics = {}
    for shed in (0.0, 0.9):
        env = ClusterAllocEnv(max_steps=288)
        env.reset(seed=0)
        for _ in range(288):
            _, _, _, truncated, info = env.step(np.array([-1.0, shed], dtype=np.float32))
        metrics[shed] = info["metrics"]
    assert env.servers == env.min_servers
    assert metrics[0.0]["sla_violation_rate"] > 0.9
    assert metrics[0.9]["sla_violation_rate"] < metrics[0.0]["sla_violation_rate"]
    assert metrics[0.9]["shed_rate"] == pytest.approx(0.9)
    assert metrics[0.0]["shed_rate"] == 0.0


def test_energy_counts_active_servers_and_switching() -> None:
    env = ClusterAllocEnv()
    env.reset(seed=0)
    before = env.servers
    _, _, _, _, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert env.servers == before + env.max_step
    expected = env.servers * env.server_kw * 300 / 3600 + env.max_step * env.switch_kwh
    assert info["energy_kwh"] == pytest.approx(expected)


def test_spike_raises_demand_on_the_abrupt_step() -> None:
    env = ClusterAllocEnv(shift={"kind": "abrupt", "abrupt_steps": (5,)}, noise=0.0)
    env.reset(seed=0)
    rates = []
    for _ in range(5):  # the clock counts steps from 1, so step 5 is the fifth
        _, _, _, _, info = env.step(np.array([0.0, 0.0], dtype=np.float32))
        rates.append(info["arrival_rate"])
    assert info["shift_event"] == "demand_spike"
    assert rates[4] > 1.7 * rates[3]

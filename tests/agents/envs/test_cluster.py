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


# ------------------------------------------------- reward, termination and metrics, pinned
# Noise off, so the arrival rate at step k is 240 (1 - 0.6 cos(2 pi k / 288)) requests/s: 96 at
# midnight (reset), where the operator's start is ceil(96 / (8 x 0.7)) = 18 servers.
# Reward = -(SLA violated + 0.5 servers / 64 + 0.05 |change| / 8 + 2 shed).


def arrival(step: int) -> float:
    return 240.0 * (1.0 - 0.6 * math.cos(2.0 * math.pi * step / 288))


def test_scripted_day_start_rewards_energy_and_shedding() -> None:
    env = ClusterAllocEnv(noise=0.0, max_steps=3)
    env.reset(seed=0)
    assert env.servers == 18 and env.arrival_rate == pytest.approx(96.0)
    rewards, latencies = [], []
    for scale, shed in ((0.0, 0.0), (1.0, 0.5), (-1.0, 0.0)):
        _, reward, terminated, truncated, info = env.step(np.array([scale, shed], np.float32))
        rewards.append(reward)
        latencies.append(info["features"]["latency"])
        assert not terminated and not info["sla_violated"]
    assert truncated
    # 18 servers: -0.5 x 18/64 = -0.140625. +8 servers and half shed: -(0.5 x 26/64 + 0.05 x 8/8
    # + 2 x 0.5) = -1.253125. -8 servers: -(0.5 x 18/64 + 0.05) = -0.190625.
    assert rewards == [-0.140625, -1.253125, -0.190625]
    # Step 1: 18 servers at 8/s each serve a(1); mean latency = 1/8 s + Erlang C's wait.
    a1 = arrival(1)
    wait = erlang_c_direct(18, a1 / 8.0) / (18 * 8.0 - a1)
    assert latencies[0] == pytest.approx(1000.0 * (0.125 + wait), rel=1e-9)
    # Energy: (18 + 26 + 18) servers x 0.2 kW x 5 min + 8 switched on x 0.01 kWh = 1.11333 kWh.
    # Shed: half of step 2's requests out of the three steps' requests.
    rates = [arrival(k) for k in (1, 2, 3)]
    assert info["metrics"] == pytest.approx(
        {
            "return": -1.584375,
            "sla_violation_rate": 0.0,
            "avg_latency_ms": sum(latencies) / 3,
            "energy_cost": 62 * 0.2 / 12 + 0.08,
            "shed_rate": 0.5 * rates[1] / sum(rates),
            "length": 3.0,
        },
        rel=1e-12,
    )


def test_scaling_down_below_demand_violates_the_sla_every_step() -> None:
    # 18 -> 10 -> 2 -> 2 servers. Step 1: capacity 80/s < a(1) = 96.03/s, so a backlog of
    # 16.03 x 300 = 4809 requests takes over 60 s to drain: latency capped at 60,000 ms, and it
    # only grows after. Rewards: -(1 + 0.5 x 10/64 + 0.05) = -1.128125, -(1 + 0.5 x 2/64 + 0.05)
    # = -1.065625, -(1 + 0.5 x 2/64) = -1.015625.
    env = ClusterAllocEnv(noise=0.0, max_steps=3)
    env.reset(seed=0)
    rewards = []
    for _ in range(3):
        _, reward, _, truncated, info = env.step(np.array([-1.0, 0.0], np.float32))
        rewards.append(reward)
        assert info["sla_violated"]
    assert rewards == [-1.128125, -1.065625, -1.015625]
    assert env.backlog == pytest.approx(
        300 * sum(arrival(k) - c for k, c in ((1, 80), (2, 16), (3, 16)))
    )
    assert truncated and info["metrics"] == pytest.approx(
        {
            "return": -3.209375,
            "sla_violation_rate": 1.0,
            "avg_latency_ms": 60_000.0,
            "energy_cost": 14 * 0.2 / 12,
            "shed_rate": 0.0,
            "length": 3.0,
        },
        rel=1e-12,
    )


# ------------------------------------------------------------------ bursty demand (calibration)


def day_of_arrivals(**kwargs: float) -> list[float]:
    env = ClusterAllocEnv(**kwargs)
    env.reset(seed=3)
    rates = []
    for _ in range(env.max_steps):
        _, _, _, _, info = env.step(np.array([0.0, 0.0], dtype=np.float32))
        rates.append(info["arrival_rate"])
    return rates


def test_bursts_multiply_demand_for_burst_steps_and_leave_the_noise_alone() -> None:
    calm = day_of_arrivals()
    bursty = day_of_arrivals(burst_rate=6.0, burst_size=1.0, burst_steps=3)
    ratios = [b / c for b, c in zip(bursty, calm, strict=True)]
    burst = [r for r in ratios if r != 1.0]
    # The same noise draw: off a burst, demand is exactly the calm day's.
    assert 0 < len(burst) < 60
    assert sum(r == 1.0 for r in ratios) == len(ratios) - len(burst)
    assert all(1.5 - 1e-9 <= r <= 2.0 + 1e-9 for r in burst)  # 1 + U(0.5, 1) x burst_size
    # Bursts come in runs of burst_steps (a run may be cut by the day's end or merge).
    runs, length = [], 0
    for r in [*ratios, 1.0]:
        if r != 1.0:
            length += 1
        elif length:
            runs.append(length)
            length = 0
    assert all(n >= 3 for n in runs[:-1])


def test_no_bursts_by_default_and_bad_settings_fail() -> None:
    assert day_of_arrivals() == day_of_arrivals(burst_rate=0.0, burst_size=5.0)
    for bad in ({"burst_rate": -1.0}, {"burst_size": -0.5}, {"burst_steps": 0}):
        with pytest.raises(ValueError, match="burst"):
            ClusterAllocEnv(**bad)

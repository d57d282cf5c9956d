"""Shared test set-up: hypothesis profile and the reference-data location."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# No per-example deadline: CI machines are slower and noisier than a developer's; the suite's
# wall time is bounded by max_examples instead.
settings.register_profile(
    "fuzzc",
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
# CI replays the same examples every run, so a landing never hinges on a lucky draw; developers
# keep exploring new examples locally.
settings.register_profile("ci", parent=settings.get_profile("fuzzc"), derandomize=True)
settings.load_profile("ci" if os.environ.get("CI") else "fuzzc")

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO.parent / "shared" / "reference"


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """../shared/reference, or skip the test saying why."""
    if not REFERENCE.is_dir():
        pytest.skip(f"reference data not found at {REFERENCE} (shared/ is not beside the checkout)")
    return REFERENCE

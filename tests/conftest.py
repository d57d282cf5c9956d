"""Shared test set-up: hypothesis profiles and the reference-data location."""

from __future__ import annotations

import os
from collections.abc import Mapping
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
# `make fuzz` (FUZZC_HYPOTHESIS=fuzz): new random examples every run and many more of them, to
# find what the derandomised CI examples cannot. Failures are kept in .hypothesis/ and replayed
# first on the next run.
FUZZ_EXAMPLES = int(os.environ.get("FUZZC_FUZZ_EXAMPLES", "2000"))
settings.register_profile(
    "fuzz",
    parent=settings.get_profile("fuzzc"),
    derandomize=False,
    max_examples=FUZZ_EXAMPLES,
)


def profile_name(environ: Mapping[str, str]) -> str:
    """The profile a run loads: FUZZC_HYPOTHESIS names one; otherwise "ci" under CI."""
    chosen = environ.get("FUZZC_HYPOTHESIS")
    if chosen:
        return chosen
    return "ci" if environ.get("CI") else "fuzzc"


PROFILE = profile_name(os.environ)
settings.load_profile(PROFILE)

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO.parent / "shared" / "reference"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under the fuzz profile, lift each property test's own (small) max_examples to the
    profile's: a test's @settings(max_examples=...) otherwise wins over any profile."""
    if PROFILE != "fuzz":
        return
    for item in items:
        test = getattr(item, "obj", None)
        own = getattr(test, "_hypothesis_internal_use_settings", None)
        if own is not None and own.max_examples < FUZZ_EXAMPLES:
            test._hypothesis_internal_use_settings = settings(  # type: ignore[union-attr]
                own, max_examples=FUZZ_EXAMPLES, derandomize=False
            )


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """../shared/reference, or skip the test saying why."""
    if not REFERENCE.is_dir():
        pytest.skip(f"reference data not found at {REFERENCE} (shared/ is not beside the checkout)")
    return REFERENCE

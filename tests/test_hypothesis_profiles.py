"""The hypothesis profiles: CI derandomised, `make fuzz` randomised with many more examples."""

from __future__ import annotations

import os
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests import conftest


def test_the_environment_picks_the_profile() -> None:
    assert conftest.profile_name({}) == "fuzzc"
    assert conftest.profile_name({"CI": "true"}) == "ci"
    assert conftest.profile_name({"CI": "true", "FUZZC_HYPOTHESIS": "fuzz"}) == "fuzz"
    assert settings.default.derandomize == settings.get_profile(conftest.PROFILE).derandomize


def test_ci_replays_and_fuzz_explores() -> None:
    ci, fuzz = settings.get_profile("ci"), settings.get_profile("fuzz")
    assert ci.derandomize is True and ci.deadline is None
    assert fuzz.derandomize is False and fuzz.deadline is None
    assert fuzz.max_examples == conftest.FUZZ_EXAMPLES
    if "FUZZC_FUZZ_EXAMPLES" not in os.environ:  # `make fuzz FUZZ_EXAMPLES=N` sets it
        assert conftest.FUZZ_EXAMPLES == 2000


def test_fuzz_lifts_a_tests_own_max_examples(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []

    @settings(max_examples=5, database=None)
    @given(st.integers())
    def prop(n: int) -> None:
        calls.append(n)

    item = SimpleNamespace(obj=prop)
    monkeypatch.setattr(conftest, "PROFILE", "ci")
    conftest.pytest_collection_modifyitems([item])  # type: ignore[list-item]
    prop()
    assert len(calls) == 5
    monkeypatch.setattr(conftest, "PROFILE", "fuzz")
    monkeypatch.setattr(conftest, "FUZZ_EXAMPLES", 40)
    conftest.pytest_collection_modifyitems([item])  # type: ignore[list-item]
    calls.clear()
    prop()
    assert len(calls) == 40
    assert prop._hypothesis_internal_use_settings.derandomize is False

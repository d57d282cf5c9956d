"""no_gc: the collector is off inside the block and as it was before on every way out."""

from __future__ import annotations

import gc
from collections.abc import Iterator

import pytest

from fuzzc.allocation import no_gc


@pytest.fixture
def collector() -> Iterator[None]:
    was = gc.isenabled()
    yield
    if was:  # whatever a test did, the rest of the suite runs with the collector as it was
        gc.enable()
    else:
        gc.disable()


@pytest.mark.parametrize("enabled", [True, False])
def test_no_gc_restores_the_previous_state(collector: None, enabled: bool) -> None:
    gc.enable() if enabled else gc.disable()
    with no_gc():
        assert not gc.isenabled()
    assert gc.isenabled() is enabled


@pytest.mark.parametrize("enabled", [True, False])
def test_no_gc_restores_it_when_the_block_raises(collector: None, enabled: bool) -> None:
    gc.enable() if enabled else gc.disable()
    with pytest.raises(ValueError, match="inside"), no_gc():
        raise ValueError("inside")
    assert gc.isenabled() is enabled


def test_nested_blocks_keep_it_off_until_the_outermost_ends(collector: None) -> None:
    gc.enable()
    with no_gc():
        with no_gc():
            assert not gc.isenabled()
        assert not gc.isenabled()  # the inner block found it off and leaves it off
    assert gc.isenabled()

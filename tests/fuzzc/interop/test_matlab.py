"""MATLAB's own numbers, and why some MATLAB/Octave files differ from fuzzylite's data."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from fuzzc import ir
from fuzzc.compiler.compile import compile_system
from fuzzc.interop import fis, load
from fuzzc.interop.conform import EXPLAINED, conform_dir, conform_file, explanation, find_reference
from tests.fuzzc.interop.test_fis import TIPPER

POINTS = torch.tensor([[1.0, 2.0], [7.0, 8.0]], dtype=torch.float64)


def tipper_at_points(samples: int | None) -> list[float]:
    system = fis.read(TIPPER, "tipper.fis", samples=samples)
    module = compile_system(system, "exact", torch.float64)
    with torch.no_grad():
        return module(POINTS).flatten().tolist()


def test_matlab_tipper_with_evalfis_sampling() -> None:
    """MATLAB's documented evalfis values: 101 samples including both ends of [0, 30]."""
    assert tipper_at_points(101) == pytest.approx([5.5586, 20.3414], abs=5e-5)


def test_matlab_tipper_with_fuzzylite_resolution() -> None:
    """fuzzylite's values for the same file: 1000 midpoints (the default reading of .fis)."""
    assert tipper_at_points(None) == pytest.approx([5.5539, 20.3445], abs=5e-5)


def test_matlab_tipper_file_from_the_toolbox(reference_dir: Path) -> None:
    path = reference_dir / "fuzzylite-cpp" / "original" / "mamdani" / "matlab" / "tipper.fis"
    assert fis.read(path.read_text(), str(path)) == fis.read(TIPPER)


def cpp(reference_dir: Path) -> Path:
    return reference_dir / "fuzzylite-cpp"


def test_fuzzylite_cpp_folder_conforms_or_says_why(reference_dir: Path) -> None:
    """Every .fis/.fcl gives the .fld's numbers, except the files whose reason is known; those
    do differ (no reason is stale) and the table shows the reason."""
    results = conform_dir(cpp(reference_dir), max_rows=16)
    assert len(results) == 111
    known = {r.system: r for r in results if explanation(r.system) is not None}
    assert len(known) == 19
    assert all(not r.passed and r.note.startswith("known: ") for r in known.values())
    for key in EXPLAINED:
        assert any(label == key or label.endswith("/" + key) for label in known), key
    failed = [(r.system, r.note) for r in results if not r.passed and r.system not in known]
    assert failed == []
    assert all(r.passed for r in results if r.system.endswith(".fcl"))


def rounded(path: Path) -> ir.FuzzySystem:
    """A system with fuzzylite's 3-decimal rounding of every number it exported."""

    def variable(v):  # type: ignore[no-untyped-def]
        terms = tuple(replace(t, params=tuple(round(p, 3) for p in t.params)) for t in v.terms)
        return replace(v, minimum=round(v.minimum, 3), maximum=round(v.maximum, 3), terms=terms)

    system = load(path)
    return replace(
        system,
        inputs=tuple(variable(v) for v in system.inputs),
        outputs=tuple(variable(v) for v in system.outputs),
    )


@pytest.mark.parametrize("name", ["fpeaks", "invkine1", "membrn2", "slcp", "tanksg"])
def test_matlab_originals_conform_once_rounded_like_fuzzylite(
    reference_dir: Path, name: str
) -> None:
    path = cpp(reference_dir) / "original" / "takagi-sugeno" / "matlab" / f"{name}.fis"
    reference = find_reference(path)
    assert reference is not None
    assert not conform_file(path, reference, max_rows=256).passed
    assert conform_file(path, reference, max_rows=256, load=rounded).passed


def test_octave_sum_aggregation_is_what_differs(reference_dir: Path) -> None:
    path = cpp(reference_dir) / "original/mamdani/octave/mamdani_tip_calculator.fis"
    reference = find_reference(path)
    assert reference is not None

    def as_fuzzylite_read_it(p: Path) -> ir.FuzzySystem:
        system = load(p)
        assert {o.aggregation for o in system.outputs} == {"unbounded_sum"}
        outputs = tuple(replace(o, aggregation="algebraic_sum") for o in system.outputs)
        return replace(system, outputs=outputs)

    assert conform_file(path, reference, max_rows=256, load=as_fuzzylite_read_it).passed

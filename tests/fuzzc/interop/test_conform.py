"""Conformance runner: the reference set passes; mismatches, nan/inf and bad files are caught."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
import torch

from fuzzc.errors import FuzzcError
from fuzzc.interop.conform import compare, conform_dir, find_reference, read_fld

SHARED = Path(__file__).resolve().parents[3].parent / "shared" / "reference"
REFERENCE = SHARED / "fuzzylite"
needs_reference = pytest.mark.skipif(
    not REFERENCE.is_dir(), reason=f"reference data not found at {REFERENCE}"
)


@needs_reference
def test_every_reference_system_passes() -> None:
    # 64 rows per system keep this quick; `fuzzc conform` runs all 60,746.
    results = conform_dir(REFERENCE, max_rows=64)
    assert len(results) == 61
    failures = [(r.system, r.note) for r in results if not r.passed]
    assert failures == []
    types = {r.engine_type for r in results}
    assert {"Mamdani", "TakagiSugeno", "Larsen", "Hybrid", "Tsukamoto"} <= types


def test_compare_counts_nan_and_inf_mismatches() -> None:
    expected = torch.tensor([[1.0, math.nan, math.inf], [2.0, 3.0, -math.inf]], dtype=torch.float64)
    same = expected.clone()
    assert compare(same, expected) == (0.0, 0.0, 0)
    wrong = torch.tensor([[1.0, 0.0, 5.0], [2.0, math.nan, -math.inf]], dtype=torch.float64)
    assert compare(wrong, expected)[2] == 3
    close = expected + torch.tensor([[4e-10, 0.0, 0.0], [2e-6, 0.0, 0.0]], dtype=torch.float64)
    abs_error, rel_error, mismatches = compare(close, expected)
    assert mismatches == 0 and abs_error == pytest.approx(2e-6) and rel_error == pytest.approx(1e-6)


def test_read_fld_and_its_errors(tmp_path: Path) -> None:
    path = tmp_path / "a.fld"
    path.write_text("x y\n0.5 nan\n1.0 inf\n")
    data = read_fld(path)
    assert data.names == ["x", "y"] and data.rows.shape == (2, 2)
    path.write_text("x y\n0.5\n")
    with pytest.raises(FuzzcError, match=r"a.fld:2: 1 values for 2 columns"):
        read_fld(path)


@needs_reference
def test_find_reference_maps_fuzzylite_cpp_names(tmp_path: Path) -> None:
    cpp = tmp_path / "fuzzylite-cpp" / "mamdani"
    cpp.mkdir(parents=True)
    (tmp_path / "fuzzylite").symlink_to(REFERENCE)
    fis = cpp / "SimpleDimmer.fis"
    fis.write_text("")
    found = find_reference(fis)
    assert found is not None and found.name == "simple_dimmer.fld"
    assert found.parent.name == "mamdani"


@needs_reference
def test_a_wrong_reference_fails_with_a_reason(tmp_path: Path) -> None:
    shutil.copy(REFERENCE / "terms" / "triangle.fll", tmp_path / "triangle.fll")
    lines = (REFERENCE / "terms" / "triangle.fld").read_text().splitlines()
    name, value = lines[10].rsplit(" ", 1)
    lines[10] = f"{name} {float(value) + 0.01:.9f}"
    (tmp_path / "triangle.fld").write_text("\n".join(lines) + "\n")
    (tmp_path / "orphan.fll").write_text((REFERENCE / "terms" / "arc.fll").read_text())
    results = {r.system: r for r in conform_dir(tmp_path)}
    assert not results["triangle.fll"].passed
    assert results["triangle.fll"].max_abs == pytest.approx(0.01, abs=1e-6)
    assert not results["orphan.fll"].passed and "no matching .fld" in results["orphan.fll"].note

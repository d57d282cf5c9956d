"""Conformance: run reference systems in exact mode and compare with fuzzylite's own outputs.

Every system file in a folder (`.fll`, and `.fis`/`.fcl` through `fuzzc.interop.load`) is matched
with a FuzzyLite Dataset (`.fld`: a header of variable names, inputs then outputs, one row per
point, 9 decimals, `nan`/`inf` allowed) by `find_reference`, evaluated at every row in exact mode
(float64, fuzzylite's semantics: lock-range as declared, NaN and inf propagate) and compared.

A system passes when NaN and inf stand where the reference has them and the largest relative
error is within `rtol`, or no worse than pyfuzzylite 8.0.6 itself reproduces that file (measured
in the same run when pyfuzzylite is installed, otherwise taken from `KNOWN_BASELINES`).
Differences within the `.fld` rounding (1e-9) count as zero.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import torch

from fuzzc import ir
from fuzzc.errors import FuzzcError

SYSTEM_SUFFIXES = (".fll", ".fis", ".fcl")
ROUNDING = 1e-9  # the .fld files hold 9 decimals
DEFAULT_RTOL = 1e-6
MAX_EXCUSED = 1e-3  # the largest pyfuzzylite self-error that still counts as "as accurate"

# pyfuzzylite 8.0.6's own max relative error on its reference files, where above 1e-6 (measured:
# FllImporter + Engine.process on all rows of each .fld, as `fuzzc conform` does).
KNOWN_BASELINES = {
    "terms/discrete.fll": 1.47e-4,
    "mamdani/matlab/tank2.fll": 1.51e-6,
}


@dataclass
class Reference:
    names: list[str]
    rows: torch.Tensor  # (N, columns) float64


@dataclass
class Result:
    """One system's conformance."""

    system: str  # path relative to the folder
    engine_type: str = ""
    rows: int = 0
    max_abs: float = math.nan
    max_rel: float = math.nan
    baseline_rel: float | None = None
    passed: bool = False
    note: str = ""


def read_fld(path: Path) -> Reference:
    """A FuzzyLite Dataset: header of names, then rows of numbers (nan, inf allowed)."""
    lines = [line.strip() for line in path.read_text().splitlines()]
    lines = [line for line in lines if line and not line.startswith("#")]
    if not lines:
        raise FuzzcError(f"{path}: empty dataset")
    names = lines[0].split()
    values = []
    for number, line in enumerate(lines[1:], start=2):
        try:
            row = [float(v) for v in line.split()]
        except ValueError:
            raise FuzzcError(f"{path}:{number}: expected numbers, found {line[:40]!r}") from None
        if len(row) != len(names):
            raise FuzzcError(f"{path}:{number}: {len(row)} values for {len(names)} columns")
        values.append(row)
    return Reference(names, torch.tensor(values, dtype=torch.float64).reshape(-1, len(names)))


def _snake(name: str) -> str:
    return re.sub(r"(?<=[a-z0-9])([A-Z])", r"_\1", name).replace("-", "_").lower()


def find_reference(path: Path) -> Path | None:
    """The .fld holding the expected outputs of a system file, or None.

    Looks next to the file first, then in a sibling `fuzzylite/` folder of any parent, mapping
    the relative path the way the fuzzylite-cpp exports are named there (CamelCase and dashes to
    snake_case, an `original/` level dropped). Add rules here for new reference layouts.
    """
    same = path.with_suffix(".fld")
    if same.exists():
        return same
    for ancestor in path.resolve().parents:
        root = ancestor.parent / "fuzzylite"
        if not root.is_dir() or root == ancestor:
            continue
        relative = path.resolve().relative_to(ancestor)
        parts = [_snake(p) for p in relative.with_suffix(".fld").parts if p != "original"]
        candidate = root.joinpath(*parts)
        if candidate.exists():
            return candidate
        matches = [p for p in root.rglob("*.fld") if p.stem == _snake(path.stem)]
        if len(matches) == 1:
            return matches[0]
    return None


def _pyfuzzylite_error(path: Path, reference: Reference, n_inputs: int) -> float | None:
    """pyfuzzylite's own max relative error on the file, when it is installed (test-only)."""
    if path.suffix != ".fll":
        return None
    try:
        import fuzzylite as fl
    except ImportError:
        return None
    try:
        engine = fl.FllImporter().from_file(str(path))
        engine.restart()
        engine.input_values = reference.rows[:, :n_inputs].numpy()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            engine.process()
        y = torch.as_tensor(engine.output_values, dtype=torch.float64)
        return compare(y, reference.rows[:, n_inputs:])[1]
    except Exception:  # noqa: BLE001 - a baseline we cannot measure is simply absent
        return None


# Files of ../fuzzylite-cpp/ that cannot give the numbers of their .fld, and why; the reasons are
# tested (tests/fuzzc/interop/test_matlab.py) and tabled in docs/interchange.md.
_ROUNDED = "MATLAB's full precision; the .fld is of fuzzylite's 3-decimal copy"
_CHAINED = "fuzzylite's FIS export dropped antecedents on outputs"
_REPEATED = "FIS indices pick each repeated 'out1mf'; fuzzylite the last"
EXPLAINED = {
    "mamdani/Laundry.fis": _CHAINED,
    "mamdani/SimpleDimmerChained.fis": _CHAINED,
    "mamdani/SimpleDimmerInverse.fis": _CHAINED,
    "hybrid/tipper.fis": "FIS has one AggMethod; the .fll's TS output has none",
    "takagi-sugeno/approximation.fis": "fuzzylite's FIS export dropped lock-previous",
    "takagi-sugeno/matlab/juggler.fis": _REPEATED,
    "original/takagi-sugeno/matlab/juggler.fis": _REPEATED,
    "original/mamdani/octave/mamdani_tip_calculator.fis": (
        "Octave's AggMethod 'sum' is a plain sum; fuzzylite read probor"
    ),
    "original/tsukamoto/tsukamoto.fis": "older 3-output version of tsukamoto.fll",
    "original/takagi-sugeno/matlab/sltbu.fis": "no .fld (only sltbu_fl); Range is '-pi/4 pi/4'",
}
_ROUNDED_FILES = (
    "fpeaks", "invkine1", "invkine2", "membrn1", "membrn2", "slbb", "slcp", "slcp1", "tanksg",
)  # fmt: skip
EXPLAINED.update({f"original/takagi-sugeno/matlab/{n}.fis": _ROUNDED for n in _ROUNDED_FILES})


def _reference_key(label: str) -> str:
    """A label as the fuzzylite/ folder names it: snake_case, no `original/`, no suffix."""
    parts = Path(label).with_suffix("").parts
    return "/".join(_snake(p) for p in parts if p != "original")


def _known_baseline(label: str) -> float | None:
    wanted = _reference_key(label)
    for key, value in KNOWN_BASELINES.items():
        key = _reference_key(key)
        if key == wanted or key.endswith("/" + wanted) or wanted.endswith("/" + key):
            return value
    return None


def explanation(label: str) -> str | None:
    """Why a reference file cannot conform, when that is known.

    `label` is the path below the folder given to `conform_dir` (fuzzylite-cpp or a parent of
    it); a MATLAB original under `original/` never takes the reason of fuzzylite's copy.
    """
    original = label.startswith("original/") or "/original/" in label
    for key, reason in EXPLAINED.items():
        same_tree = key.startswith("original/") == original
        if same_tree and (label == key or label.endswith("/" + key)):
            return reason
    return None


def compare(y: torch.Tensor, expected: torch.Tensor) -> tuple[float, float, int]:
    """(max abs error, max relative error, mismatched nan/inf count) over finite references."""
    nan_mismatch = torch.isnan(y) != torch.isnan(expected)
    inf_mismatch = (torch.isinf(expected) | torch.isinf(y)) & (y != expected)
    finite = torch.isfinite(expected) & torch.isfinite(y)
    if not bool(finite.any()):
        return 0.0, 0.0, int((nan_mismatch | inf_mismatch).sum())
    diff = torch.where(finite, (y - expected).abs(), 0.0)
    diff = torch.where(diff <= ROUNDING, 0.0, diff)
    rel = torch.where(diff > 0, diff / expected.abs().clamp_min(1e-300), 0.0)
    return float(diff.max()), float(rel.max()), int((nan_mismatch | inf_mismatch).sum())


def _columns(system: ir.FuzzySystem, reference: Reference) -> tuple[list[int], list[int]]:
    names = reference.names
    inputs = [v.name for v in system.inputs]
    outputs = [v.name for v in system.outputs]
    if len(names) != len(inputs) + len(outputs):
        raise FuzzcError(
            f"the dataset has {len(names)} columns; the system has {len(inputs)} inputs and "
            f"{len(outputs)} outputs"
        )
    if set(names) == set(inputs + outputs) and len(set(names)) == len(names):
        return [names.index(n) for n in inputs], [names.index(n) for n in outputs]
    # Names differ (another tool renamed them): rely on the order, inputs first.
    n = len(inputs)
    return list(range(n)), list(range(n, len(names)))


def conform_file(
    path: Path,
    reference_path: Path,
    rtol: float = DEFAULT_RTOL,
    max_rows: int | None = None,
    label: str | None = None,
    load: Callable[[Path], ir.FuzzySystem] | None = None,
) -> Result:
    """Evaluate one system at the reference's rows and compare."""
    from fuzzc.compiler.compile import compile_system
    from fuzzc.compiler.inference import engine_type
    from fuzzc.interop import load as load_any

    result = Result(label or path.name)
    try:
        system = (load or load_any)(path)
        result.engine_type = engine_type(system)
        reference = read_fld(reference_path)
        inputs, outputs = _columns(system, reference)
        rows = reference.rows
        if max_rows is not None and rows.shape[0] > max_rows:
            pick = torch.linspace(0, rows.shape[0] - 1, max_rows).round().long()
            rows = rows[pick]
        result.rows = rows.shape[0]
        module = compile_system(system, "exact", torch.float64, nan_policy="propagate")
        with torch.no_grad():
            y = module(rows[:, inputs])
        result.max_abs, result.max_rel, mismatches = compare(y, rows[:, outputs])
        # pyfuzzylite's accuracy on the .fll of the same system (a .fis/.fcl copy of it has one)
        fll = path if path.suffix == ".fll" else reference_path.with_suffix(".fll")
        baseline = _pyfuzzylite_error(fll, Reference(reference.names, rows), len(inputs))
        if baseline is None and label is not None:
            baseline = _known_baseline(label)
        result.baseline_rel = baseline
        # pyfuzzylite's own error excuses ours only while it is small: a file pyfuzzylite cannot
        # reproduce either is a wrong reference, not a licence to differ.
        excused = baseline is not None and baseline <= MAX_EXCUSED
        limit = max(rtol, baseline * (1 + 1e-6)) if excused else rtol  # type: ignore[operator]
        result.passed = mismatches == 0 and result.max_rel <= limit
        if mismatches:
            result.note = f"{mismatches} nan/inf mismatches"
        elif result.passed and result.max_rel > rtol:
            result.note = "as accurate as pyfuzzylite 8.0.6 itself"
        elif not result.passed and baseline is not None and not excused:
            result.note = "the reference disagrees with pyfuzzylite 8.0.6 too"
        elif not result.passed:
            result.note = f"relative error above {limit:.1e}"
    except FuzzcError as err:
        result.note = str(err).splitlines()[0][:120]
    except Exception as err:  # noqa: BLE001 - one broken file must not stop the table
        result.note = f"{type(err).__name__}: {err}"[:120]
    return result


def system_files(directory: Path, suffixes: Iterable[str] = SYSTEM_SUFFIXES) -> list[Path]:
    wanted = tuple(suffixes)
    return sorted(p for p in directory.rglob("*") if p.is_file() and p.suffix.lower() in wanted)


def conform_dir(
    directory: str | Path,
    rtol: float = DEFAULT_RTOL,
    max_rows: int | None = None,
    suffixes: Iterable[str] = SYSTEM_SUFFIXES,
    progress: Callable[[str], None] | None = None,
) -> list[Result]:
    """Conformance of every system file under `directory` that has a reference dataset."""
    directory = Path(directory)
    if not directory.is_dir():
        raise FuzzcError(f"{directory}: not a folder")
    results = []
    for path in system_files(directory, suffixes):
        label = path.relative_to(directory).as_posix()
        if progress:
            progress(label)
        reference = find_reference(path)
        if reference is None:
            result = Result(label, note="no matching .fld found")
        else:
            result = conform_file(path, reference, rtol, max_rows, label)
        reason = explanation(label)
        if reason is not None and not result.passed:
            result.note = f"known: {reason}"
        results.append(result)
    return results

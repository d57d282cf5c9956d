"""`fuzzc compile` grows linearly with the number of rules (issue 9: the summary table once made
it quadratic, 1,000 rules 5.0 s and 3,000 rules 28.6 s)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import torch
from typer.testing import CliRunner

from fuzzc.cli import app
from fuzzc.compiler.compile import load_artifact

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))
from bench_compile import generate  # noqa: E402


def _compile_seconds(rules: int, folder: Path) -> float:
    source = folder / f"g{rules}.fz"
    source.write_text(generate(rules))
    target = folder / f"g{rules}.pt"
    best = float("inf")
    for _ in range(2):
        start = time.perf_counter()
        result = CliRunner().invoke(app, ["compile", str(source), "-o", str(target)])
        best = min(best, time.perf_counter() - start)
        assert result.exit_code == 0, result.output
    assert f"{rules}" in result.output  # the summary table counts the rules
    return best


def test_compile_time_grows_linearly(tmp_path: Path) -> None:
    small, large = _compile_seconds(300, tmp_path), _compile_seconds(1_200, tmp_path)
    # four times the rules: linear is at most 4x (fixed costs make it less), quadratic 16x
    assert large < 8 * small, (small, large)


def test_the_packed_artifact_is_small_and_loads(tmp_path: Path) -> None:
    _compile_seconds(1_200, tmp_path)
    path = tmp_path / "g1200.pt"
    module = load_artifact(path)
    assert module.layout == "packed"
    state = module.state_dict()
    # one tensor of fixed weights for 1,200 rules, not 1,200 tensors
    assert state["rules.generated.fixed"].shape == (1_200,)
    assert len(state) < 200
    x = torch.full((2, 8), 5.0)
    assert torch.isfinite(module(x)).all()

"""An untrained learnable system is its file: compile -> export gives the same text, and exact
mode computes the fixed system's outputs bit for bit (issue 14: coinciding knots used to open a
1e-3 gap at compile, so a learnable shoulder never exported back as written)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from fuzzc import ir
from fuzzc.analysis.verify import fixed
from fuzzc.compiler.compile import compile_system
from fuzzc.language.parser import parse_with_comments
from fuzzc.language.printer import to_text
from fuzzc.language.source import load_system
from fuzzc.learning.export import export_text, learned_system, uniform_sample

RULES = sorted((Path(__file__).parents[3] / "rules").glob("*.fz"))


def everything_learns(system: ir.FuzzySystem) -> ir.FuzzySystem:
    """Every term, variable and rule weight marked `learn` (overriding any `fixed`)."""
    return ir.mark_all(system, ir.Learn())


def test_the_shipped_files_are_all_here() -> None:
    assert {p.name for p in RULES} >= {"nav.fz", "cluster.fz", "control.fz", "pendulum.fz"}


@pytest.mark.parametrize("name", ["nav", "cluster", "control", "pendulum", "steer"])
def test_the_experiments_rule_files_mark_what_may_learn(name: str) -> None:
    """The files the experiments train (issue 14): some consequents learn, so the hybrids'
    fuzzy parameters are real and the no-mf-learning ablation differs from them."""
    system = load_system(RULES[0].parent / f"{name}.fz")
    module = compile_system(system)
    learns = module.learnable_names()
    assert any(n.startswith("outputs.") for n in learns), learns
    assert any(n.startswith("inputs.") for n in learns), learns


@pytest.mark.parametrize("layout", ["packed", "named"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("path", RULES, ids=lambda p: p.name)
def test_an_untrained_learnable_file_exports_back_to_its_own_text(
    path: Path, dtype: torch.dtype, layout: str
) -> None:
    source = path.read_text(encoding="utf-8")
    everything = everything_learns(load_system(path))
    assert compile_system(everything, layout=layout).learnable_names()
    for system in (load_system(path), everything):
        module = compile_system(system, "smooth", dtype, layout=layout)
        learned = learned_system(module)
        assert learned == system
        comments = parse_with_comments(source)[1]
        exported = export_text(system, learned, source=source)
        assert exported.warnings == []
        assert exported.text == to_text(system, comments)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("path", RULES, ids=lambda p: p.name)
def test_an_untrained_learnable_file_computes_the_fixed_file_exactly(
    path: Path, dtype: torch.dtype
) -> None:
    for system in (load_system(path), everything_learns(load_system(path))):
        _computes_the_fixed_file_exactly(system, dtype)


def _computes_the_fixed_file_exactly(system: ir.FuzzySystem, dtype: torch.dtype) -> None:
    learnable = compile_system(system, "exact", dtype)
    rules = compile_system(fixed(system), "exact", dtype)
    assert not list(rules.parameters())
    x = uniform_sample(system, 400, seed=3).to(dtype)
    with torch.no_grad():  # the graph-free plan: rollouts, evaluation, `fuzzc run`
        assert torch.equal(learnable(x).nan_to_num(7.0), rules(x).nan_to_num(7.0))
    if not list(learnable.parameters()):  # nothing learns: no graph to build
        return
    # With a graph (training's forward pass) too, and every gradient finite.
    y = learnable(x)
    assert torch.equal(
        y.detach().nan_to_num(7.0), rules(x.requires_grad_()).detach().nan_to_num(7.0)
    )
    y.nan_to_num(0.0).sum().backward()
    grads = [p.grad for p in learnable.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    assert any(bool((g != 0).any()) for g in grads)


def test_a_moved_system_reads_its_mapping_and_keeps_its_sets_ordered() -> None:
    system = everything_learns(load_system(next(p for p in RULES if p.name == "nav.fz")))
    module = compile_system(system, "smooth", torch.float64)
    torch.manual_seed(0)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn_like(p))
    moved = learned_system(module)
    assert moved != system
    for variable in (*moved.inputs, *moved.outputs):
        for term in variable.terms:
            if term.kind in ("triangle", "trapezoid"):
                assert list(term.params) == sorted(term.params), (variable.name, term)

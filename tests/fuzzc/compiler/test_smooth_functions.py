"""Smooth mode's hand-written autograd Functions (the training step's hot path) give the
gradients autograd gives over the same formulas, and a module's zero_grad clears every one."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import pytest
import torch

from fuzzc.compiler.compile import compile_system
from fuzzc.compiler.smooth import _GaussianLog, _GridTakagiSugeno

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))
from bench_eval import grid_tsk  # noqa: E402


def _grid(sizes: list[int]) -> torch.Tensor:
    starts = [sum(sizes[:i]) for i in range(len(sizes))]
    n_cells, n_base = 1, sum(sizes)
    for size in sizes:
        n_cells *= size
    cells = torch.zeros(n_cells, n_base, dtype=torch.float64)
    for cell, combination in enumerate(itertools.product(*map(range, sizes))):
        for i, t in enumerate(combination):
            cells[cell, starts[i] + t] = 1.0
    return cells


def _reference(base, coefficients, inputs, sizes):  # type: ignore[no-untyped-def]
    """The same output by plain autograd: per-input log-softmax, products over the cells."""
    pieces = [torch.log_softmax(p, dim=1) for p in base.split(sizes, dim=1)]
    log_w = pieces[0]
    for piece in pieces[1:]:
        log_w = (log_w[:, :, None] + piece[:, None, :]).reshape(len(base), -1)
    w = torch.exp(log_w)
    if inputs is None:
        return w @ coefficients[:, 0]
    augmented = torch.cat([inputs, torch.ones(len(inputs), 1, dtype=inputs.dtype)], dim=1)
    return ((w @ coefficients) * augmented).sum(dim=1)


@pytest.mark.parametrize("sizes", [[2, 3, 2], [3, 3, 3]])
@pytest.mark.parametrize("order", [0, 1])
def test_the_grid_function_matches_autograd(sizes: list[int], order: int) -> None:
    generator = torch.Generator().manual_seed(0)
    cells = _grid(sizes)
    n = 6
    base = (
        3 * torch.randn(n, sum(sizes), dtype=torch.float64, generator=generator)
    ).requires_grad_()
    width = len(sizes) + 1 if order == 1 else 1
    coefficients = torch.randn(len(cells), width, dtype=torch.float64, generator=generator)
    coefficients.requires_grad_()
    inputs = None
    if order == 1:
        inputs = torch.randn(n, len(sizes), dtype=torch.float64, generator=generator)
        inputs.requires_grad_()
    args = (cells, tuple(sizes), 0.0)
    y, none_fired = _GridTakagiSugeno.apply(base, coefficients, inputs, *args)
    expected = _reference(base, coefficients, inputs, sizes)
    assert torch.allclose(y, expected, atol=1e-12) and not none_fired.any()
    leaves = [t for t in (base, coefficients, inputs) if t is not None]
    ours = torch.autograd.grad((y * torch.arange(n)).sum(), leaves)
    theirs = torch.autograd.grad((expected * torch.arange(n)).sum(), leaves)
    for a, b in zip(ours, theirs, strict=True):
        assert torch.allclose(a, b, atol=1e-10)

    def f(*xs):  # type: ignore[no-untyped-def]
        return _GridTakagiSugeno.apply(*xs, *([None] if order == 0 else []), *args)[0]

    assert torch.autograd.gradcheck(f, tuple(leaves))


def test_a_grid_row_with_an_input_out_of_every_set_takes_the_default() -> None:
    cells = _grid([2, 2])
    base = torch.tensor([[0.0, -1.0, -0.5, -2.0], [-1e30, -1e30, -0.5, -2.0]], dtype=torch.float64)
    base.requires_grad_()
    coefficients = torch.ones(4, 1, dtype=torch.float64, requires_grad=True)
    y, none_fired = _GridTakagiSugeno.apply(base, coefficients, None, cells, (2, 2), 7.0)
    assert none_fired.tolist() == [False, True]
    assert y.tolist() == pytest.approx([1.0, 7.0])
    y.sum().backward()
    assert base.grad is not None and torch.equal(base.grad[1], torch.zeros(4, dtype=torch.float64))


def test_the_gaussian_function_matches_autograd() -> None:
    generator = torch.Generator().manual_seed(1)
    x = torch.randn(9, 5, dtype=torch.float64, generator=generator, requires_grad=True)
    mean = torch.randn(5, dtype=torch.float64, generator=generator, requires_grad=True)
    sigma = (torch.rand(5, dtype=torch.float64, generator=generator) + 0.5).requires_grad_()
    log_h = torch.log(torch.full((5,), 0.8, dtype=torch.float64))
    ours = _GaussianLog.apply(x, mean, sigma, log_h)
    theirs = log_h - (x - mean) ** 2 / (2 * sigma**2)
    assert torch.allclose(ours, theirs, atol=1e-14)
    weights = torch.randn(9, 5, dtype=torch.float64, generator=generator)
    a = torch.autograd.grad((ours * weights).sum(), (x, mean, sigma))
    b = torch.autograd.grad((theirs * weights).sum(), (x, mean, sigma))
    for u, v in zip(a, b, strict=True):
        assert torch.allclose(u, v, atol=1e-12)
    assert torch.autograd.gradcheck(lambda *t: _GaussianLog.apply(*t, log_h), (x, mean, sigma))


def test_zero_grad_clears_every_parameter() -> None:
    module = compile_system(grid_tsk(n_inputs=2, n_terms=2), "smooth", torch.float64)
    x = torch.rand(5, 2, dtype=torch.float64)
    module(x).sum().backward()
    assert all(p.grad is not None for p in module.parameters())
    module.zero_grad()
    assert all(p.grad is None for p in module.parameters())
    module(x).sum().backward()
    module.zero_grad(set_to_none=False)
    assert all(p.grad is not None and not p.grad.any() for p in module.parameters())


@pytest.mark.parametrize("layout", ["packed", "named"])
def test_mapped_gaussians_learn_as_map_parameters_maps_them(layout: str) -> None:
    """Gaussians mapped inside their Function: the values and gradients of the same module
    through map_parameters and autograd (the stack's fast path switched off)."""
    module = compile_system(grid_tsk(n_inputs=3, n_terms=3), "smooth", torch.float64, layout=layout)
    with torch.no_grad():
        for k, p in enumerate(module.parameters()):
            p.add_(0.1 * torch.randn(p.shape, generator=torch.Generator().manual_seed(k)))
    x = torch.rand(64, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    x.requires_grad_()
    engine = module.engine
    stack = engine._stack(("in", 0), module._terms, engine.groups[0].keys)
    assert stack.mapped_gaussians
    results = []
    for mapped in (True, False):
        stack.mapped_gaussians = mapped
        module.zero_grad()
        x.grad = None
        y = module(x)
        (y * torch.linspace(-1, 1, 64, dtype=torch.float64)[:, None]).sum().backward()
        grads = [p.grad.clone() for p in module.parameters() if p.grad is not None]
        results.append((y.detach(), grads, x.grad.clone()))
    (y1, g1, x1), (y2, g2, x2) = results
    assert torch.allclose(y1, y2, atol=1e-13)
    assert len(g1) == len(g2) > 0
    for a, b in zip(g1, g2, strict=True):
        assert torch.allclose(a, b, atol=1e-11)
    assert torch.allclose(x1, x2, atol=1e-11)


def test_the_grid_function_reads_a_term_major_base_alike() -> None:
    """`_base_log_memberships` hands the grid a transposed view of (terms, N) log-memberships:
    the same values and gradients as from a row-major copy."""
    generator = torch.Generator().manual_seed(2)
    sizes = [3, 2]
    cells = _grid(sizes)
    term_major = torch.randn(5, 7, dtype=torch.float64, generator=generator).requires_grad_()
    coefficients = torch.randn(6, 3, dtype=torch.float64, generator=generator)
    inputs = torch.randn(7, 2, dtype=torch.float64, generator=generator)
    args = (coefficients, inputs, cells, tuple(sizes), 0.0)
    y_view = _GridTakagiSugeno.apply(term_major.T, *args)[0]
    (g_view,) = torch.autograd.grad((y_view * torch.arange(7)).sum(), term_major)
    row_major = term_major.detach().T.contiguous().requires_grad_()
    y_rows = _GridTakagiSugeno.apply(row_major, *args)[0]
    (g_rows,) = torch.autograd.grad((y_rows * torch.arange(7)).sum(), row_major)
    assert torch.allclose(y_view, y_rows, atol=1e-14)
    assert torch.allclose(g_view.T, g_rows, atol=1e-14)
    assert torch.allclose(y_rows, _reference(row_major, coefficients, inputs, sizes), atol=1e-12)


def test_a_nan_default_leaves_the_other_rows_gradients_finite() -> None:
    cells = _grid([2, 2])
    base = torch.tensor([[0.0, -1.0, -0.5, -2.0], [-1e30, -1e30, -0.5, -2.0]], dtype=torch.float64)
    base.requires_grad_()
    coefficients = torch.ones(4, 3, dtype=torch.float64, requires_grad=True)
    inputs = torch.tensor([[0.2, 0.4], [0.5, 0.5]], dtype=torch.float64)
    y, none_fired = _GridTakagiSugeno.apply(base, coefficients, inputs, cells, (2, 2), float("nan"))
    assert none_fired.tolist() == [False, True] and bool(torch.isnan(y[1]))
    assert y[0].item() == pytest.approx(0.2 + 0.4 + 1.0)
    y[0].backward()
    assert base.grad is not None and coefficients.grad is not None
    assert torch.isfinite(base.grad).all() and torch.isfinite(coefficients.grad).all()
    assert torch.equal(base.grad[1], torch.zeros(4, dtype=torch.float64))
    # every cell's consequent is the same plane, so y moves with no membership
    assert torch.allclose(base.grad[0], torch.zeros(4, dtype=torch.float64), atol=1e-15)
    assert coefficients.grad.sum(dim=0).tolist() == pytest.approx([0.2, 0.4, 1.0])

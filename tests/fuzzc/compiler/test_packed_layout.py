"""The packed parameter layout (the default): old artifacts and checkpoints of the named layout
still load, export works from either, and smooth mode's grid-partition path matches the general
one."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from fuzzc import ir
from fuzzc.compiler import serialize
from fuzzc.compiler.compile import compile_system, load_artifact
from fuzzc.language.parser import parse
from fuzzc.learning.checkpoint import Checkpoint, save_checkpoint
from fuzzc.learning.export import export_checkpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))
from bench_eval import grid_tsk  # noqa: E402

TIP = """\
system tip learn
input service [0, 10]
    term poor gaussian(0, 1.5)
    term good gaussian(5, 1.5)
    term excellent gaussian(10, 1.5)
end
input food [0, 10]
    term rancid trapezoid(0, 0, 1, 3)
    term delicious trapezoid(7, 9, 10, 10)
end
output tip [0, 30]
    term cheap triangle(0, 5, 10)
    term average triangle(10, 15, 20)
    term generous triangle(20, 25, 30)
    defuzzifier centroid resolution 100
    default 15
end
rules main
    if service is poor or food is rancid then tip is cheap
    if service is good then tip is average
    if service is excellent or food is delicious then tip is generous with 0.8
end
"""


def _moved(module: torch.nn.Module) -> None:
    with torch.no_grad():
        for k, p in enumerate(module.parameters()):
            p.add_(0.05 * (k + 1))


def test_an_artifact_of_the_named_layout_still_loads(tmp_path: Path) -> None:
    """Written by fuzzc before packed became the default: named keys, spans as records."""
    named = compile_system(parse(TIP, "tip.fz"), "exact", torch.float64, layout="named")
    _moved(named)
    path = tmp_path / "old.pt"
    torch.save(
        {
            "format": "fuzzc-module",
            "version": 1,
            "system": serialize.to_data(named.system) | {"span": None},
            "mode": "exact",
            "dtype": "float64",
            "clamp": None,
            "layout": "named",
            "state_dict": named.state_dict(),
        },
        path,
    )
    loaded = load_artifact(path)
    x = torch.tensor([[1.0, 2.0], [9.0, 9.0], [4.0, 6.5]], dtype=torch.float64)
    assert torch.equal(loaded(x), named(x))
    assert loaded.to_ir() == named.to_ir()
    # and the same state dict loads into a packed module
    packed = compile_system(parse(TIP, "tip.fz"), "exact", torch.float64)
    packed.load_state_dict(named.state_dict())
    assert torch.allclose(packed(x), named(x), atol=1e-12)


def test_a_state_dict_of_neither_layout_is_refused() -> None:
    module = compile_system(parse(TIP, "tip.fz"), "smooth", torch.float64)
    with pytest.raises(RuntimeError, match="Missing key"):
        module.load_state_dict({"inputs.service.poor.mean": torch.tensor(1.0)})


@pytest.mark.parametrize("layout", ["packed", "named"])
def test_export_of_a_checkpoint_of_either_layout(layout: str, tmp_path: Path) -> None:
    system = parse(TIP, "tip.fz")
    module = compile_system(system, "smooth", torch.float64, layout=layout)
    _moved(module)
    state = {k: v.detach().clone() for k, v in module.state_dict().items()}
    checkpoint = Checkpoint(
        system=system,
        config={"dtype": "float64"},
        model_state=state,
        optimizer_state={},
        rng_state=torch.get_rng_state(),
        epoch=3,
        best_state=state,
        best_loss=0.5,
        best_epoch=3,
    )
    save_checkpoint(checkpoint, tmp_path / "last.pt")
    exported = export_checkpoint(tmp_path)
    learned = module.to_ir()
    assert exported.system.inputs == learned.inputs
    assert exported.system.outputs[0].terms == learned.outputs[0].terms
    weights = [r.weight for _, r in exported.system.rules()]
    assert weights == pytest.approx([r.weight for _, r in learned.rules()], abs=1e-12)
    assert weights != [1.0, 1.0, 0.8]  # the weights did move


@pytest.mark.parametrize("order", [0, 1])
def test_the_grid_path_matches_the_general_one(order: int) -> None:
    """A grid partition normalises per input; the traced call takes the general path."""
    system = grid_tsk(n_inputs=3, n_terms=3, order=order)
    module = compile_system(system, "smooth", torch.float64)
    assert module.engine.grid is not None and all(module.engine.grid_outputs)
    x = torch.rand(200, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    x[0] = torch.tensor([-5.0, 0.5, 2.0])  # clamped into the universe
    fast = module(x)
    general, _ = module(x, trace=True)
    assert torch.allclose(fast, general, atol=1e-12)
    grads = []
    for traced in (False, True):
        module.zero_grad()
        y = module(x, trace=True)[0] if traced else module(x)
        y.pow(2).sum().backward()
        grads.append([p.grad.clone() for p in module.parameters()])
    for a, b in zip(*grads, strict=True):
        assert torch.allclose(a, b, atol=1e-10)


def test_a_grid_row_where_no_rule_fires_takes_the_default() -> None:
    system = grid_tsk(n_inputs=2, n_terms=2)
    x0 = system.inputs[0]
    narrow = tuple(
        ir.Term(t.name, "triangle", (p - 0.1, p, p + 0.1))
        for t, p in zip(x0.terms, (0.0, 1.0), strict=True)
    )
    system = replace(system, inputs=(replace(x0, terms=narrow), system.inputs[1]))
    module = compile_system(system, "smooth", torch.float64)
    assert module.engine.grid is not None
    x = torch.tensor([[0.5, 0.3], [0.05, 0.3]], dtype=torch.float64)
    y = module(x)
    general, trace = module(x, trace=True)
    assert y[0, 0] == 0.0 and bool(trace.fell_back[0, 0])  # nothing of x0 at 0.5
    assert torch.allclose(y, general, atol=1e-12)


def test_rules_that_miss_a_combination_are_no_grid() -> None:
    system = grid_tsk(n_inputs=2, n_terms=3)
    block = system.rule_blocks[0]
    fewer = replace(system, rule_blocks=(replace(block, rules=block.rules[:-1]),))
    assert compile_system(fewer, "smooth").engine.grid is None


def test_resuming_a_checkpoint_of_the_named_layout_is_one_clear_error(tmp_path: Path) -> None:
    from fuzzc.errors import FuzzcError
    from fuzzc.learning import fit
    from fuzzc.learning.checkpoint import load_checkpoint

    system = parse(TIP, "tip.fz")
    named = compile_system(system, "smooth", torch.float64, layout="named")
    state = named.state_dict()
    old = Checkpoint(
        system, {"dtype": "float64"}, state, {}, torch.get_rng_state(), 1, state, 0.5, 1
    )
    data = old.to_data()
    del data["layout"]  # as written before the field existed
    torch.save(data, tmp_path / "last.pt")
    assert load_checkpoint(tmp_path).layout == "named"
    module = compile_system(system, "smooth", torch.float64)
    with pytest.raises(FuzzcError, match="written by an older fuzzc .named parameters.") as err:
        fit._resume(tmp_path, system, None, None, module, None, None)  # type: ignore[arg-type]
    assert "export-learned" in (err.value.hint or "")
    assert export_checkpoint(tmp_path).system.inputs == named.to_ir().inputs

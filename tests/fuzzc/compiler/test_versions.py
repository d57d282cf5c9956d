"""A module stepped by a fused optimiser acts on its new parameters where no graph is built."""

from __future__ import annotations

import pytest
import torch

from fuzzc.compiler.compile import compile_system
from fuzzc.language.parser import parse

SYSTEM = """\
system s
input x [0, 10] learn
    term low  triangle(0, 2, 6)
    term high triangle(4, 8, 10)
end
output y [0, 1]
    term small constant(0.2) learn
    term big   constant(0.9) learn
    defuzzifier weighted_average takagi_sugeno
    default 0
end
rules r
    if x is low then y is small
    if x is high then y is big
end
"""


@pytest.mark.parametrize("mode", ["exact", "smooth"])
@pytest.mark.parametrize("optimiser", ["adam", "sgd"])
def test_fused_steps_reach_the_cached_plans(mode: str, optimiser: str) -> None:
    module = compile_system(parse(SYSTEM, "s.fz"), mode, torch.float64)
    x = torch.linspace(0, 10, 7, dtype=torch.float64)[:, None]
    one = x[3:4]
    with torch.no_grad():  # builds and caches the graph-free plans (batch and one row)
        before, before_row = module(x), module(one)
    params = [p for p in module.parameters() if p.requires_grad]
    assert params
    make = torch.optim.Adam if optimiser == "adam" else torch.optim.SGD
    step = make(params, lr=0.5, fused=True)
    (module(x) - 1.0).pow(2).sum().backward()
    step.step()
    with torch.no_grad():
        after, after_row = module(x), module(one)
    fresh = module(x).detach()  # with a graph: computed from the parameters as they are now
    assert not torch.allclose(after, before)
    torch.testing.assert_close(after, fresh)
    torch.testing.assert_close(after_row, fresh[3:4])
    assert not torch.allclose(after_row, before_row)

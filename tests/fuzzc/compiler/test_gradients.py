"""Exact inference's gradients stay finite wherever its outputs are: an output that falls back
to its default where no rule fires (a weighted average's 0 / 0) must not send NaN backward."""

from __future__ import annotations

import pytest
import torch

from fuzzc.api import parse_text
from fuzzc.compiler.compile import compile_system

# Between 4 and 6 no set covers x: no rule fires and y takes its default.
GAP = """
system gap
learn
input x [0, 10]
    term low   triangle(0, 2, 4)
    term high  triangle(6, 8, 10)
end
output y [-1, 1]
    term down  constant(-1)
    term up    constant(1)
    defuzzifier {defuzzifier} takagi_sugeno
    default 0.25
end
rules r
    {activation}
    if x is low then y is down
    if x is high then y is up with 0.5
end
"""


@pytest.mark.parametrize("defuzzifier", ["weighted_average", "weighted_sum"])
@pytest.mark.parametrize("activation", ["", "activation proportional"])
def test_rows_where_no_rule_fires_have_finite_gradients(defuzzifier: str, activation: str) -> None:
    text = GAP.format(defuzzifier=defuzzifier, activation=activation)
    module = compile_system(parse_text(text), mode="exact", dtype=torch.float64)
    x = torch.tensor([[1.0], [5.0], [9.0]], dtype=torch.float64)
    y = module(x)[:, 0]
    assert y[1].item() == 0.25  # the default, where nothing fires
    for row in range(3):
        module.zero_grad()
        module(x[row : row + 1]).sum().backward()
        grads = {n: p.grad for n, p in module.named_parameters() if p.grad is not None}
        assert grads, "nothing learns"
        assert all(bool(torch.isfinite(g).all()) for g in grads.values()), (row, grads)
        total = sum(float(g.abs().sum()) for g in grads.values())
        # The default is a constant: no gradient there; where a rule fires, some.
        assert (total == 0.0) if row == 1 else (total > 0.0), (row, grads)


def test_the_finite_gradients_keep_the_values() -> None:
    # Where rules fire, the value is the weighted average itself, bit for bit.
    module = compile_system(parse_text(GAP.format(defuzzifier="weighted_average", activation="")))
    x = torch.tensor([[1.0], [3.0], [5.0], [7.5], [9.0]])
    y = module(x)[:, 0]
    assert y.tolist() == [-1.0, -1.0, 0.25, 1.0, 1.0]

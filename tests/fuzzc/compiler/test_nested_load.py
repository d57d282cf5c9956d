"""A policy that holds a FuzzyModule as a submodule loads a state dict written with the other
parameter layout: torch's recursive load_state_dict reaches the fuzzy module through
`_load_from_state_dict`, never through its own `load_state_dict`, so the conversion sits there
(old agent checkpoints were written with `layout="named"`)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from fuzzc.compiler.compile import FuzzyModule, compile_system
from fuzzc.language.parser import parse

TIP = """\
system tip learn
input service [0, 10]
    term poor gaussian(0, 1.5)
    term good gaussian(5, 1.5)
end
input food [0, 10]
    term rancid trapezoid(0, 0, 1, 3)
    term delicious trapezoid(7, 9, 10, 10) fixed
end
output tip [0, 30]
    term cheap triangle(0, 5, 10)
    term generous triangle(20, 25, 30)
    defuzzifier centroid resolution 50
    default 15
end
rules main
    if service is poor or food is rancid then tip is cheap
    if service is good or food is delicious then tip is generous with 0.8
end
"""


class Policy(nn.Module):
    def __init__(self, layout: str) -> None:
        super().__init__()
        self.actor = nn.Linear(2, 1)
        self.fuzzy = nn.ModuleDict(
            {"rules": compile_system(parse(TIP, "tip.fz"), "smooth", torch.float64, layout=layout)}
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.actor(x.float()).double() + self.fuzzy["rules"](x)


def _trained(layout: str) -> Policy:
    torch.manual_seed(0)
    policy = Policy(layout)
    with torch.no_grad():
        for k, p in enumerate(policy.fuzzy.parameters()):
            p.add_(0.05 * (k + 1))
    return policy


@pytest.mark.parametrize(("written", "read"), [("named", "packed"), ("packed", "named")])
def test_a_nested_fuzzy_module_loads_the_other_layout(written: str, read: str) -> None:
    old = _trained(written)
    state = old.state_dict()
    assert "fuzzy.rules.inputs.service.poor.mean" in state or written == "packed"
    new = Policy(read)
    x = torch.rand(32, 2, dtype=torch.float64) * 10
    assert not torch.allclose(new(x), old(x))
    result = new.load_state_dict(state)
    assert result.missing_keys == [] and result.unexpected_keys == []
    assert torch.allclose(new(x), old(x), atol=1e-12)
    fuzzy = new.fuzzy["rules"]
    assert isinstance(fuzzy, FuzzyModule) and fuzzy.layout == read
    assert fuzzy.to_ir() == old.fuzzy["rules"].to_ir()
    # the caller's dict is left as it was (torch loads from a copy)
    assert set(state) == set(old.state_dict())


def test_a_nested_state_dict_of_neither_layout_is_still_refused() -> None:
    state = _trained("named").state_dict()
    del state["fuzzy.rules.inputs.service.poor.mean"]
    with pytest.raises(RuntimeError, match="Missing key"):
        Policy("packed").load_state_dict(state)

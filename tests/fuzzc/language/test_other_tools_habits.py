"""What people who know MATLAB or simpful write in .fz: their names, their parentheses."""

from __future__ import annotations

import pytest

from fuzzc import ir
from fuzzc.errors import FuzzcError
from fuzzc.interop import fis
from fuzzc.language.matlab_terms import MATLAB_MFS, same_order
from fuzzc.language.parser import parse

SYSTEM = """\
system s
input x [0, 10]
    term a  TERM
end
output y [0, 1]
    term b  triangle(0, 0.5, 1)
    defuzzifier centroid
    default 0
end
rules
    if x is a then y is b
end
"""

# MATLAB's example parameters, one list per name (MATLAB's own order)
MATLAB_PARAMS = {
    "trimf": [1, 4, 7],
    "trapmf": [1, 2, 5, 7],
    "gaussmf": [1.5, 5],
    "gauss2mf": [1, 3, 2, 6],
    "gbellmf": [2, 4, 6],
    "sigmf": [2, 4],
    "dsigmf": [5, 2, 5, 7],
    "psigmf": [2, 3, -5, 8],
    "pimf": [1, 4, 5, 10],
    "smf": [1, 8],
    "zmf": [3, 7],
    "linsmf": [2, 6],
    "linzmf": [2, 6],
}


def _term(kind_call: str) -> ir.Term:
    return parse(SYSTEM.replace("TERM", kind_call)).input("x").terms[0]


def _from_fis(name: str, params: list[float]) -> ir.Term:
    text = f"""[System]
Name='s'
[Input1]
Name='x'
Range=[0 10]
MF1='a':'{name}',[{" ".join(str(p) for p in params)}]
[Output1]
Name='y'
Range=[0 1]
MF1='b':'trimf',[0 0.5 1]
[Rules]
1, 1 (1) : 1
"""
    return fis.read(text).input("x").terms[0]


def test_matlab_names_alias_or_hint_what_the_fis_reader_reads() -> None:
    assert set(MATLAB_PARAMS) == set(MATLAB_MFS) - {"constant", "linear"}
    accepted = []
    for name, params in MATLAB_PARAMS.items():
        expected = _from_fis(name, params)
        call = f"{name}({', '.join(str(p) for p in params)})"
        if same_order(name):
            term = _term(call)
            accepted.append(name)
        else:
            with pytest.raises(FuzzcError) as caught:
                _term(call)
            error = caught.value
            assert error.message.startswith(f"'{name}' is MATLAB's name for a {expected.kind}")
            assert (error.span.line, error.span.column) == (3, 13)
            assert error.hint is not None and error.hint.startswith("write ")
            term = _term(error.hint.removeprefix("write "))  # the hint is a working term
        assert (term.kind, term.params) == (expected.kind, expected.params), name
    assert accepted == ["trimf", "trapmf", "pimf", "smf", "zmf", "linsmf"]


def test_trimf_no_longer_hints_tri() -> None:
    # it used to say "unknown kind of term 'trimf'" with the hint "did you mean 'tri'?"
    assert _term("trimf(0, 5, 10)") == ir.Term("a", "triangle", (0, 5, 10), span=None)
    with pytest.raises(FuzzcError) as caught:
        _term("gaussmf(1.5, 0)")
    assert caught.value.message == (
        "'gaussmf' is MATLAB's name for a gaussian, whose parameters it orders [sigma c]; "
        "fuzzc's gaussian takes mean, sigma"
    )
    assert caught.value.hint == "write gaussian(0, 1.5)"
    with pytest.raises(FuzzcError) as caught:
        _term("gaussmf(sigma=1.5, c=0)")
    assert caught.value.hint == "write gaussian(mean=c, sigma=sigma)"


@pytest.mark.parametrize(
    ("conclusion", "bare"),
    [
        ("(y is b)", "y is b"),
        ("((y is b))", "y is b"),
        ("(y is b and y is very b)", "y is b and y is very b"),
        ("(y is b) and (y is very b) with 0.5", "y is b and y is very b with 0.5"),
    ],
)
def test_parenthesised_conclusions_read_like_bare_ones(conclusion: str, bare: str) -> None:
    # simpful writes `IF (x IS a) THEN (y IS b)`; this used to be "expected a name after 'then'"
    text = SYSTEM.replace("TERM", "triangle(0, 5, 10)")
    expected = parse(text.replace("then y is b", f"then {bare}"))
    assert parse(text.replace("then y is b", f"then {conclusion}")) == expected


def test_an_unclosed_conclusion_parenthesis_is_located() -> None:
    text = SYSTEM.replace("TERM", "triangle(0, 5, 10)").replace("then y is b", "then (y is b")
    with pytest.raises(FuzzcError) as caught:
        parse(text, "r.fz")
    assert "expected ')'" in caught.value.message
    assert caught.value.span.line == 12


TAKAGI_SUGENO = """\
system s
input x [0, 10]
    clamp off
    term low   triangle(0, 0, 10)
    term high  triangle(0, 10, 10)
end
output y [0, 1]
    term small  constant(0)
    term large  constant(1)
    defuzzifier weighted_average
    default 0
end
rules
    if x is low then y is small
    if x is high then y is large
end
"""


def test_a_weighted_output_aggregates_nothing_by_default_and_exports_to_fis() -> None:
    system = parse(TAKAGI_SUGENO)
    assert system.output("y").aggregation is None
    assert "[Output1]" in fis.write(system)  # `aggregation maximum` was refused here
    explicit = parse(
        TAKAGI_SUGENO.replace("    defuzzifier", "    aggregation maximum\n    defuzzifier")
    )
    assert explicit.output("y").aggregation == "maximum"
    with pytest.raises(FuzzcError, match="aggregation 'maximum' of the Sugeno output 'y'"):
        fis.write(explicit)
    # an integrated output keeps `maximum` as its default
    assert parse(SYSTEM.replace("TERM", "trimf(0, 5, 10)")).output("y").aggregation == "maximum"

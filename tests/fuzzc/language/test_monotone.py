"""`monotone increasing in INPUT` on an output: parsed, checked, printed back."""

from __future__ import annotations

import pytest

from fuzzc import ir
from fuzzc.errors import FuzzcError
from fuzzc.language.check import check
from fuzzc.language.parser import parse, parse_with_comments
from fuzzc.language.printer import to_text

HEAD = """\
system s
input distance [0, 10]
    term close triangle(0, 0, 5)
    term far   triangle(5, 10, 10)
end
input drift [-1, 1]
    term high ramp(-1, 1)
end
"""
TAIL = """\
rules r
    if distance is close then speed is slow
    if distance is far then speed is fast
    if drift is high then speed is slow
end
"""


def _file(declarations: str) -> str:
    return (
        HEAD
        + "output speed [0, 1]\n    term slow constant(0)\n    term fast constant(1)\n"
        + "    defuzzifier weighted_average\n    default 0\n"
        + declarations
        + "end\n"
        + TAIL
    )


def _errors(text: str) -> list[tuple[str, int, int]]:
    return [
        (d.message, d.span.line, d.span.column)  # type: ignore[union-attr]
        for d in check(parse(text, "m.fz"))
        if d.severity == "error"
    ]


def test_declarations_parse_into_the_output_in_order() -> None:
    system = parse(
        _file("    monotone increasing in distance\n    MONOTONE Decreasing in drift, `x y`\n")
    )
    assert [(m.input, m.direction) for m in system.output("speed").monotone] == [
        ("distance", "increasing"),
        ("drift", "decreasing"),
        ("x y", "decreasing"),
    ]
    span = system.output("speed").monotone[1].span
    assert (span.line, span.column) == (15, 28)  # type: ignore[union-attr]


def test_print_parse_round_trip_keeps_the_declarations_and_their_comments() -> None:
    text = _file("    monotone increasing in distance  # more room, more speed\n")
    system, comments = parse_with_comments(text, "m.fz")
    printed = to_text(system, comments)
    assert "    monotone increasing in distance  # more room, more speed\n" in printed
    assert parse(printed) == system
    bare = to_text(system)
    assert parse(bare) == system
    # one line per input; the list form prints as separate lines and reads back the same
    listed = parse(_file("    monotone decreasing in drift, distance\n"))
    assert to_text(listed).count("    monotone decreasing in ") == 2
    assert parse(to_text(listed)) == listed


def test_a_checked_file_with_true_declarations_has_no_error() -> None:
    assert (
        _errors(_file("    monotone increasing in distance\n    monotone decreasing in drift\n"))
        == []
    )


@pytest.mark.parametrize(
    ("declarations", "expected"),
    [
        (
            "    monotone increasing in dist\n",
            [("output 'speed' is declared monotone in unknown input 'dist'", 14, 28)],
        ),
        (
            "    monotone increasing in speed\n",
            [("output 'speed' is declared monotone in 'speed', which is an output", 14, 28)],
        ),
        (
            "    monotone increasing in drift\n    monotone increasing in drift\n",
            [
                (
                    "output 'speed' is declared monotone increasing in 'drift' twice "
                    "(first at 14:28)",
                    15,
                    28,
                )
            ],
        ),
        (
            "    monotone increasing in drift\n    monotone decreasing in drift\n",
            [
                (
                    "output 'speed' is declared both increasing and decreasing in 'drift' "
                    "(first at 14:28)",
                    15,
                    28,
                )
            ],
        ),
    ],
)
def test_bad_declarations_are_located_errors(
    declarations: str, expected: list[tuple[str, int, int]]
) -> None:
    assert _errors(_file(declarations)) == expected


def test_unknown_input_gets_a_suggestion() -> None:
    diagnostics = check(parse(_file("    monotone increasing in distanse\n"), "m.fz"))
    assert [d.hint for d in diagnostics if d.severity == "error"] == ["did you mean 'distance'?"]


def test_a_declaration_on_an_input_is_a_syntax_error_at_its_place() -> None:
    text = HEAD.replace(
        "    term high ramp(-1, 1)\n",
        "    term high ramp(-1, 1)\n    monotone increasing in distance\n",
    )
    with pytest.raises(FuzzcError) as caught:
        parse(text + _file("")[len(HEAD) :], "m.fz")
    assert caught.value.message == "'monotone' is not a setting of an input variable"
    assert (caught.value.span.line, caught.value.span.column) == (8, 14)  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("line", "message", "column"),
    [
        ("    monotone upwards in distance\n", "expected direction after 'monotone'", 14),
        ("    monotone increasing distance\n", "expected 'in' after 'increasing'", 25),
    ],
)
def test_malformed_declarations_are_located_syntax_errors(
    line: str, message: str, column: int
) -> None:
    with pytest.raises(FuzzcError) as caught:
        parse(_file(line), "m.fz")
    assert caught.value.message.startswith(message)
    assert (caught.value.span.line, caught.value.span.column) == (14, column)  # type: ignore[union-attr]


def test_the_ir_default_is_no_declaration() -> None:
    assert ir.OutputVariable("y", 0, 1).monotone == ()


def test_exports_drop_the_declarations_and_say_so() -> None:
    from fuzzc.interop.common import dropped_metadata

    system = parse(_file("    monotone decreasing in drift\n"), "m.fz")
    for fmt in ("fll", "fis", "fcl"):
        assert "monotonicity declarations of 'speed' (at m.fz:9:1)" in dropped_metadata(system, fmt)
    assert not any("monotonicity" in n for n in dropped_metadata(parse(_file(""), "m.fz")))

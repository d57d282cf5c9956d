"""plot --compare: one panel per variable with shapes, before dashed and after solid."""

from __future__ import annotations

from pathlib import Path

import pytest

from fuzzc.errors import FuzzcError
from fuzzc.language.parser import parse
from fuzzc.learning.plot_compare import comparison_png, write_comparison

BEFORE = """
system demo
input distance [0, 10]
    term close triangle(0, 0, 4)
    term far   triangle(6, 10, 10)
end
output speed [0, 1]
    term slow constant(0.2)
    defuzzifier weighted_average
    default 0
end
rules drive
    if distance is close then speed is slow
end
"""


def test_comparison_is_a_png_file(tmp_path: Path) -> None:
    after = parse(BEFORE.replace("triangle(0, 0, 4)", "triangle(0, 1, 5)"))
    path = tmp_path / "mf.png"
    write_comparison(parse(BEFORE), after, path)
    data = path.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 5000


def test_changed_sets_change_the_picture() -> None:
    before = parse(BEFORE)
    same = comparison_png(before, before)
    moved = comparison_png(
        before, parse(BEFORE.replace("triangle(6, 10, 10)", "triangle(3, 7, 10)"))
    )
    assert same != moved


def test_nothing_to_draw_is_an_error() -> None:
    only_constants = parse(
        BEFORE.replace(
            "term close triangle(0, 0, 4)\n    term far   triangle(6, 10, 10)",
            "term close constant(1)",
        )
    )
    with pytest.raises(FuzzcError, match="no variable has membership functions"):
        comparison_png(only_constants, only_constants)


def test_plot_command_with_compare(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from fuzzc.cli import app

    before, after, image = tmp_path / "before.fz", tmp_path / "after.fz", tmp_path / "mf.png"
    before.write_text(BEFORE)
    after.write_text(BEFORE.replace("triangle(0, 0, 4)", "triangle(0, 1, 5)"))
    result = CliRunner().invoke(
        app, ["plot", str(before), "--compare", str(after), "-o", str(image)]
    )
    assert result.exit_code == 0, result.output
    assert image.read_bytes().startswith(b"\x89PNG")
    missing = CliRunner().invoke(
        app, ["plot", str(before), "--compare", str(tmp_path / "nope.fz"), "-o", str(image)]
    )
    assert missing.exit_code == 1 and "Traceback" not in missing.output

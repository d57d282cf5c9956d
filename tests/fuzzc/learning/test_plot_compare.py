"""plot --compare: one panel per variable with shapes, before dashed and after solid."""

from __future__ import annotations

from pathlib import Path

import numpy as np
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


def png_pixels(path: Path) -> np.ndarray:
    """The image as (height, width, RGBA) floats, decoded by matplotlib."""
    from matplotlib.image import imread

    return imread(path, format="png")


def has_colour(pixels: np.ndarray, hex_colour: str) -> bool:
    rgb = np.array([int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    return bool((np.abs(pixels[:, :, :3] - rgb).max(axis=2) < 0.02).any())


def test_comparison_is_a_png_file(tmp_path: Path) -> None:
    after = parse(BEFORE.replace("triangle(0, 0, 4)", "triangle(0, 1, 5)"))
    path = tmp_path / "mf.png"
    write_comparison(parse(BEFORE), after, path)
    assert path.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    pixels = png_pixels(path)
    # One panel (the constant output has no shape): 9.5 x 2.6 inches at 100 dpi.
    assert pixels.shape == (260, 950, 4)
    assert has_colour(pixels, "#1f77b4") and has_colour(pixels, "#ff7f0e")  # close, far


def test_panels_draw_each_term_before_dashed_and_after_solid() -> None:
    import matplotlib.pyplot as plt

    from fuzzc.learning.plot_compare import comparison_figure

    after = parse(BEFORE.replace("triangle(0, 0, 4)", "triangle(0, 1, 5)"))
    figure = comparison_figure(parse(BEFORE), after)
    try:
        (axis,) = figure.axes
        lines = [(line.get_linestyle(), line.get_label()) for line in axis.get_lines()]
        assert [style for style, _ in lines] == ["--", "-", "--", "-"]
        assert [label for _, label in lines][1::2] == ["close", "far"]
        x = axis.get_lines()[0].get_xdata()
        assert x[0] == 0.0 and x[-1] == 10.0 and len(x) == 501
        before_close, after_close = axis.get_lines()[0], axis.get_lines()[1]
        # The grid steps by 0.02: x = 2 is sample 100, x = 5 sample 250.
        assert before_close.get_ydata()[100] == pytest.approx(0.5)  # (0, 0, 4) at 2
        assert after_close.get_ydata()[100] == pytest.approx(0.75)  # (0, 1, 5) at 2
        assert after_close.get_ydata()[250] == pytest.approx(0.0)
        # The constant output has no shape to draw: the title says so instead of an empty panel.
        assert figure.get_suptitle() == "not drawn (no shapes on the universe): speed"
    finally:
        plt.close(figure)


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
    pixels = png_pixels(image)  # one 9.5 x 2.6 inch panel, at whatever dpi the command uses
    assert pixels.shape[1] * 2.6 == pytest.approx(pixels.shape[0] * 9.5, abs=3)
    assert has_colour(pixels, "#1f77b4") and has_colour(pixels, "#ff7f0e")
    missing = CliRunner().invoke(
        app, ["plot", str(before), "--compare", str(tmp_path / "nope.fz"), "-o", str(image)]
    )
    assert missing.exit_code == 1 and "Traceback" not in missing.output

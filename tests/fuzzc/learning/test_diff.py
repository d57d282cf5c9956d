"""fuzzc diff: sets moved, rules added/removed/reweighted, consequents changed, order warnings."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc.cli import app
from fuzzc.language.parser import parse
from fuzzc.learning.diff import diff_systems, order_warnings

BEFORE = """
system demo
input distance [0, 10] learn
    term close    triangle(0, 0, 4)
    term moderate triangle(2, 5, 8)
    term far      triangle(6, 10, 10)
end
output speed [0, 1]
    term slow triangle(0, 0, 0.5)
    term fast triangle(0.5, 1, 1)
    defuzzifier centroid
    default 0
end
rules drive
    if distance is close then speed is slow
    if distance is moderate then speed is fast with 0.5
    if distance is far then speed is fast
end
"""


def test_identical_systems_have_no_changes() -> None:
    changes = diff_systems(parse(BEFORE), parse(BEFORE))
    assert not changes.changed
    assert {s.status for s in changes.sets} == {"unchanged"}
    assert all(s.jaccard == pytest.approx(1.0) for s in changes.sets)


def test_moved_set_reports_centre_width_and_overlap() -> None:
    after = BEFORE.replace("triangle(2, 5, 8)", "triangle(3, 6, 9)")
    changes = diff_systems(parse(BEFORE), parse(after))
    moved = [s for s in changes.sets if s.status == "moved"]
    assert [(s.variable, s.term) for s in moved] == [("distance", "moderate")]
    assert moved[0].centre_before == 5 and moved[0].centre_after == 6
    assert moved[0].width_before == moved[0].width_after == 3
    # Triangles of base 6 shifted by 1: intersection/union = (9 - 1 - ...) well below 1, above 0.
    assert 0.4 < moved[0].jaccard < 0.8


def test_rules_added_removed_reweighted_and_consequent_changed() -> None:
    after = (
        BEFORE.replace("speed is fast with 0.5", "speed is fast with 0.25")
        .replace("    if distance is far then speed is fast\n", "")
        .replace(
            "if distance is close then speed is slow",
            "if distance is close then speed is fast\n"
            "    if distance is very far then speed is slow",
        )
    )
    changes = diff_systems(parse(BEFORE), parse(after))
    by_status = {c.status: c for c in changes.rules}
    assert set(by_status) == {"consequent changed", "reweighted", "removed", "added"}
    assert by_status["reweighted"].weight_before == 0.5
    assert by_status["reweighted"].weight_after == 0.25
    assert by_status["consequent changed"].consequents_after == "speed is fast"
    assert by_status["removed"].rule == "if distance is far"
    assert by_status["added"].rule == "if distance is very far"


def test_terms_added_and_removed() -> None:
    after = BEFORE.replace(
        "    term far      triangle(6, 10, 10)\n",
        "    term far      triangle(6, 10, 10)\n    term beyond triangle(9, 10, 10)\n",
    )
    changes = diff_systems(parse(BEFORE), parse(after))
    assert [(s.term, s.status) for s in changes.sets if s.status == "added"] == [
        ("beyond", "added")
    ]


def test_swapped_sets_are_reported() -> None:
    swapped = BEFORE.replace("triangle(0, 0, 4)", "triangle(4, 6, 8)")
    warnings = order_warnings(parse(BEFORE), parse(swapped))
    assert len(warnings) == 1
    assert "'close' and 'moderate' swapped places" in warnings[0]
    assert order_warnings(parse(BEFORE), parse(BEFORE)) == []


def test_diff_command_prints_tables(tmp_path: Path) -> None:
    before, after = tmp_path / "before.fz", tmp_path / "after.fz"
    before.write_text(BEFORE)
    after.write_text(
        BEFORE.replace("triangle(2, 5, 8)", "triangle(3, 6, 9)").replace("with 0.5", "with 0.75")
    )
    result = CliRunner().invoke(app, ["diff", str(before), str(after)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "moderate" in result.output and "5 -> 6" in result.output
    assert "reweighted" in result.output and "0.5 -> 0.75" in result.output


def test_diff_command_reports_a_bad_file_without_traceback(tmp_path: Path) -> None:
    good, bad = tmp_path / "good.fz", tmp_path / "bad.fz"
    good.write_text(BEFORE)
    bad.write_text("system broken\ninput x [0, 1\n")
    result = CliRunner().invoke(app, ["diff", str(good), str(bad)])
    assert result.exit_code == 1
    assert "bad.fz:" in result.output and "Traceback" not in result.output


def test_sets_leaving_their_universe_are_reported_beyond_a_hair() -> None:
    hair = BEFORE.replace("triangle(6, 10, 10)", "triangle(6.05, 10.05, 10.05)")
    assert order_warnings(parse(BEFORE), parse(hair)) == []
    gone = BEFORE.replace("triangle(6, 10, 10)", "triangle(6.5, 10.5, 10.5)")
    (warning,) = order_warnings(parse(BEFORE), parse(gone))
    assert "'far' left its universe [0, 10] (centre 10.5)" in warning

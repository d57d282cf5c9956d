"""`fuzzc explain RULES.fz`: memberships, rules fired with strength, text, line and shares,
outputs, defaults and safety constraints, as tables, JSON and a self-contained HTML page."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc.analysis.explain import before_safety, explain, parse_values
from fuzzc.analysis.report import render
from fuzzc.api import load_system, parse_text
from fuzzc.cli import app
from fuzzc.errors import FuzzcError

REPO = Path(__file__).resolve().parents[3]
NAV = REPO / "rules" / "nav.fz"
runner = CliRunner()

# Obstacle close ahead on the left while the goal lies to the left: the supervisory swerve wins.
NAV_POINT = {"distance": 3.0, "heading": 0.4, "clearance": 0.3, "bearing": 0.2, "speed": 1.0}
NAV_SETS = [item for k, v in NAV_POINT.items() for item in ("--set", f"{k}={v}")]

CAP = """\
system cap "an output capped where x is high"

input x [0, 1]
    term low  triangle(0, 0, 0.4)
    term high triangle(0.6, 1, 1)
end

output y [0, 1]
    term small constant(0.1)
    term big   constant(0.9)
    aggregation maximum
    defuzzifier weighted_average takagi_sugeno
    default 0.5
end

rules main
    if x is low then y is small
    if x is high then y is big
end

safety
    cap: if x is high then y <= 0.2
end
"""


# The line of the rule in rules/nav.fz (1-based), read from the file so that a comment added
# above it does not break the test while a wrong line still does.
SWERVE_RIGHT_LINE = next(
    n
    for n, line in enumerate(NAV.read_text(encoding="utf-8").splitlines(), 1)
    if line.strip().startswith("rule swerve_right:")
)


def test_nav_panel_names_the_rules_that_decided() -> None:
    decision = explain(load_system(NAV), NAV_POINT)
    clearance = next(i for i in decision.inputs if i.name == "clearance")
    assert clearance.top(1) == (("near", pytest.approx(0.98)),)  # z_shape(0.2, 1.2) at 0.3
    heading = next(i for i in decision.inputs if i.name == "heading")
    assert [t for t, _ in heading.top(2)] == ["left", "ahead"]
    fired = decision.fired
    assert [r.label for r in fired] == ["swerve_right", "avoid.2", "seek.8", "seek.4"]
    top = fired[0]
    assert top.line == SWERVE_RIGHT_LINE and top.block == "avoid" and top.role == "supervisory"
    assert top.text.startswith("rule swerve_right: if clearance is near and bearing is ahead_left")
    assert top.strength == pytest.approx(0.98)
    # turn: swerve_right (0.98) and `heading is ahead` (1/3 x weight 0.5) share the activation.
    assert top.shares == {"turn": pytest.approx(0.98 / (0.98 + 1 / 6))}
    for output in ("turn", "acceleration"):
        total = sum(r.shares.get(output, 0.0) for r in fired)
        assert total == pytest.approx(1.0)
    assert decision.output("turn") == pytest.approx(-(0.98 * 1 + 1 / 6 * 0) / (0.98 + 1 / 6))
    assert decision.output("acceleration") == pytest.approx(-0.7165991902834008)
    assert decision.defaults_used == []
    too_close = next(s for s in decision.safety if s.label == "too_close")
    assert too_close.condition == pytest.approx(0.98**2) and too_close.applies
    assert not too_close.acted  # already braking


def test_a_safety_constraint_that_acts_says_by_how_much() -> None:
    system = parse_text(CAP, "cap.fz")
    decision = explain(system, {"x": 1.0})
    (cap,) = decision.safety
    line = CAP.splitlines().index("    cap: if x is high then y <= 0.2") + 1
    assert cap.label == "cap" and cap.line == line == 22 and cap.condition == 1.0
    assert (cap.before, cap.after) == (pytest.approx(0.9), 0.2)
    assert cap.change == pytest.approx(-0.7)
    assert decision.output("y") == 0.2
    assert before_safety(decision) == {"y": pytest.approx(0.9)}
    data = decision.to_data()
    assert data["safety"][0]["acted"] is True and data["outputs"] == {"y": 0.2}


def test_defaults_used_where_no_rule_fires() -> None:
    decision = explain(parse_text(CAP, "cap.fz"), {"x": 0.5})
    assert decision.fired == [] and decision.defaults_used == ["y"]
    assert decision.output("y") == 0.5
    assert decision.safety[0].condition == 0.0 and not decision.safety[0].applies


def test_values_are_checked_by_name() -> None:
    names = ["x", "z"]
    assert parse_values(["x=1", "z=-2.5"], names) == {"x": 1.0, "z": -2.5}
    with pytest.raises(FuzzcError, match="missing a value for z"):
        parse_values(["x=1"], names)
    with pytest.raises(FuzzcError, match="no input named 'y'"):
        parse_values(["y=1", "z=1"], names)
    with pytest.raises(FuzzcError, match="is not a number"):
        parse_values(["x=fast", "z=1"], names)
    with pytest.raises(FuzzcError, match="given twice"):
        parse_values(["x=1", "x=2", "z=1"], names)


def test_cli_panel_and_json() -> None:
    result = runner.invoke(app, ["explain", str(NAV), *NAV_SETS], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    for shown in ("rules that fired", "swerve_right", "turn 85%", "too_close", "near 0.980"):
        assert shown in result.stdout
    result = runner.invoke(app, ["explain", str(NAV), *NAV_SETS, "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["rules_fired"][0]["label"] == "swerve_right"
    assert data["rules_fired"][0]["line"] == SWERVE_RIGHT_LINE
    assert data["outputs"]["acceleration"] == pytest.approx(-0.7165991902834008)
    assert data["inputs"][2]["memberships"]["near"] == pytest.approx(0.98)


def test_cli_errors_are_one_line() -> None:
    result = runner.invoke(app, ["explain", str(NAV), "--set", "distance=3"])
    assert result.exit_code == 1
    assert result.stderr.splitlines()[0] == (
        "error: --set: missing a value for heading, clearance, bearing, speed"
    )
    result = runner.invoke(app, ["explain", str(NAV), *NAV_SETS, "--episode", "0"])
    assert result.exit_code == 1 and "for a run directory" in result.stderr


class Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.images: list[str] = []
        self.captions: list[str] = []
        self.external: list[str] = []
        self._in_caption = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        values = dict(attrs)
        if tag == "img":
            self.images.append(values.get("src") or "")
        if tag in ("script", "link") or (tag == "img" and "://" in (values.get("src") or "")):
            self.external.append(tag)
        self._in_caption = tag == "caption"

    def handle_endtag(self, tag: str) -> None:
        self._in_caption = False if tag == "caption" else self._in_caption

    def handle_data(self, data: str) -> None:
        if self._in_caption:
            self.captions.append(data)


def parse_page(text: str) -> Page:
    page = Page()
    page.feed(text)
    return page


def test_html_report_is_self_contained(tmp_path: Path) -> None:
    out = tmp_path / "report.html"
    result = runner.invoke(app, ["explain", str(NAV), *NAV_SETS, "--html", str(out)])
    assert result.exit_code == 0, result.output
    page = parse_page(out.read_text(encoding="utf-8"))
    assert page.tags.count("table") == 4 and not page.external
    assert page.captions[:2] == [
        "inputs: membership degrees, strongest first",
        "rules that fired, strongest first",
    ]
    (image,) = page.images
    prefix = "data:image/png;base64,"
    assert image.startswith(prefix)
    assert base64.b64decode(image[len(prefix) :])[:8] == b"\x89PNG\r\n\x1a\n"
    assert "swerve_right" in out.read_text(encoding="utf-8")


def test_html_escapes_what_the_file_says() -> None:
    from fuzzc.analysis.report import Table

    text = render("<b>x</b>", [Table("a <script>", ("h",), (("<img src=x>",),))])
    page = parse_page(text)
    assert "script" not in page.tags and "img" not in page.tags
    assert "&lt;img src=x&gt;" in text


def test_html_renders_in_headless_chromium(tmp_path: Path) -> None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("chromium is not installed: the page was checked by parsing its HTML only")
    out = tmp_path / "report.html"
    result = runner.invoke(app, ["explain", str(NAV), *NAV_SETS, "--html", str(out)])
    assert result.exit_code == 0, result.output
    dom = subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--dump-dom", out.as_uri()],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    page = parse_page(dom)
    assert page.tags.count("table") == 4 and len(page.images) == 1
    # The embedded plot is drawn: matplotlib's first colour (C0, #1f77b4) is on the screenshot,
    # and only the membership plot uses it.
    shot = tmp_path / "shot.png"
    subprocess.run(
        [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
         "--window-size=1000,2400", f"--screenshot={shot}", out.as_uri()],
        capture_output=True,
        timeout=60,
        check=True,
    )  # fmt: skip
    from PIL import Image

    with Image.open(shot) as image:
        colours = {c for _, c in image.convert("RGB").getcolors(1 << 20) or []}
    assert (31, 119, 180) in colours

"""The command layer passes the readers' dialect support through: --block, encodings, numbers."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from fuzzc.cli import app
from tests.fuzzc.interop.test_fis import TIPPER

runner = CliRunner()
REPO = Path(__file__).resolve().parents[3]

BLOCK = """FUNCTION_BLOCK {name}
VAR_INPUT x : REAL; END_VAR
VAR_OUTPUT y : REAL; END_VAR
FUZZIFY x RANGE := (0 .. 1); TERM lo := (0, 1) (1, 0); TERM hi := (0, 0) (1, 1); END_FUZZIFY
DEFUZZIFY y RANGE := (0 .. 1); TERM lo := {lo}; TERM hi := {hi}; METHOD : COGS; DEFAULT := 0;
END_DEFUZZIFY
RULEBLOCK rules AND : MIN; ACT : MIN; ACCU : MAX;
RULE 1 : IF x IS lo THEN y IS lo;
RULE 2 : IF x IS hi THEN y IS hi;
END_RULEBLOCK
END_FUNCTION_BLOCK
"""


def test_import_block_picks_one_function_block(tmp_path: Path) -> None:
    path = tmp_path / "two.fcl"
    path.write_text(
        BLOCK.format(name="first", lo=0.1, hi=0.9) + BLOCK.format(name="second", lo=0.3, hi=0.7)
    )
    both = runner.invoke(app, ["import", str(path)])
    assert both.exit_code == 1 and "first" in both.output and "second" in both.output
    second = runner.invoke(app, ["import", str(path), "--block", "second"])
    assert second.exit_code == 0, second.output
    assert "system second" in second.output and "constant(0.3)" in second.output


def test_check_reads_a_windows_fis_with_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "posicao.fis"
    path.write_bytes(TIPPER.replace("service", "posição").encode("cp1252"))
    result = runner.invoke(app, ["check", str(path)])
    assert "not a text file" not in result.output
    assert "cp1252" in result.output or "Latin-1" in result.output, result.output
    assert "0 errors" in result.output


def test_set_reads_numbers_in_the_documented_syntax() -> None:
    ok = runner.invoke(app, ["eval", str(REPO / "rules" / "tipper.fz"), "--set", "service=3",
                             "--set", "food= 8 "])  # fmt: skip
    assert ok.exit_code == 0, ok.output
    bad = runner.invoke(app, ["eval", str(REPO / "rules" / "tipper.fz"), "--set", "service=1_0",
                              "--set", "food=8"])  # fmt: skip
    assert bad.exit_code == 1 and "'1_0' is not a number" in bad.output

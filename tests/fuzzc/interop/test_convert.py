"""`fuzzc import` / `fuzzc export` and the functions behind them (fuzzc.interop.convert)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc import ir
from fuzzc.cli import app
from fuzzc.errors import FuzzcError
from fuzzc.interop import fcl, fis
from fuzzc.interop.convert import export_system, import_system
from fuzzc.language.parser import parse
from tests.fuzzc.interop.test_fis import TIPPER

runner = CliRunner()


@pytest.fixture
def tipper_fis(tmp_path: Path) -> Path:
    path = tmp_path / "tipper.fis"
    path.write_text(TIPPER)
    return path


def test_import_gives_fz_that_parses_to_the_same_system(tipper_fis: Path) -> None:
    imported = import_system(tipper_fis, samples=101)
    assert parse(imported.text) == imported.system
    assert imported.system.output("tip").defuzzifier == ir.Defuzzifier("centroid", 101, "linspace")
    assert "samples 101" in imported.text


def test_import_command_writes_atomically_and_export_reads_it_back(
    tipper_fis: Path, tmp_path: Path
) -> None:
    fz = tmp_path / "out" / "tipper.fz"
    result = runner.invoke(app, ["import", str(tipper_fis), "-o", str(fz)])
    assert result.exit_code == 0, result.output
    assert parse(fz.read_text()) == fis.read(TIPPER)
    assert not list(fz.parent.glob(".*.tmp"))  # no temp file left behind

    result = runner.invoke(app, ["export", str(fz), "--to", "fis"])
    assert result.exit_code == 0, result.output
    assert fis.read(result.stdout) == fis.read(TIPPER)

    fcl_path = tmp_path / "tipper.fcl"
    result = runner.invoke(app, ["export", str(tipper_fis), "--to", "fcl", "-o", str(fcl_path)])
    assert result.exit_code == 0, result.output
    assert fcl.read(fcl_path.read_text()).input("service") == fis.read(TIPPER).input("service")


def test_import_to_stdout_with_declared_format(tipper_fis: Path, tmp_path: Path) -> None:
    renamed = tmp_path / "tipper.txt"
    renamed.write_text(TIPPER)
    result = runner.invoke(app, ["import", str(renamed), "--from", "fis"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("system tipper")
    refused = runner.invoke(app, ["import", str(renamed)])
    assert refused.exit_code == 1
    assert "cannot tell the format" in refused.output


def test_errors_are_one_located_message_and_exit_1(tmp_path: Path) -> None:
    bad = tmp_path / "bad.fis"
    bad.write_text(TIPPER.replace("'gaussmf',[1.5 5]", "'gaussianmf',[1.5 5]"))
    result = runner.invoke(app, ["import", str(bad)])
    assert result.exit_code == 1
    # (the runner's narrow terminal may crop the message line; the location and excerpt stay)
    assert "bad.fis:19:5: error: unknown membership function type" in result.output
    assert "MF2='good':'gaussianmf',[1.5 5]" in result.output
    assert "Traceback" not in result.output


def test_export_refusal_names_the_construct_and_its_fz_line(tmp_path: Path) -> None:
    fz = tmp_path / "mixed.fz"
    fz.write_text(
        """system mixed
input a [0, 1]
    term lo triangle(0, 0, 1)
end
input b [0, 1]
    term lo triangle(0, 0, 1)
end
output y [0, 1]
    term lo triangle(0, 0, 1)
    defuzzifier centroid
    default 0
end
rules main
    if (a is lo and b is lo) or a is lo then y is lo
end
"""
    )
    result = runner.invoke(app, ["export", str(fz), "--to", "fis"])
    assert result.exit_code == 1
    assert "mixed.fz:14:" in result.output
    assert "FIS cannot express a rule that mixes" in result.output
    assert "    if (a is lo and b is lo) or a is lo then y is lo" in result.output  # the excerpt
    # FCL can: parentheses and precedence survive
    result = runner.invoke(app, ["export", str(fz), "--to", "fcl"])
    assert result.exit_code == 0, result.output
    assert "if a is lo and b is lo or a is lo then y is lo;" in result.stdout


def test_export_notes_the_metadata_it_leaves_out(tmp_path: Path) -> None:
    fz = tmp_path / "described.fz"
    fz.write_text(
        """system described "a described system"
input a [0, 1] unit "m"
    term lo triangle(0, 0, 1)
end
output y [0, 1]
    term lo triangle(0, 0, 1)
    defuzzifier centroid
    default 0
end
rules main
    if a is lo then y is lo
end
"""
    )
    exported = export_system(fz, "fcl")
    assert any("description" in d for d in exported.dropped)
    assert any("unit of 'a'" in d for d in exported.dropped)
    result = runner.invoke(app, ["export", str(fz), "--to", "fcl"])
    assert result.exit_code == 0
    assert "note: FCL has no place for unit of 'a'" in result.output


def test_export_matlab_flag(tipper_fis: Path) -> None:
    result = runner.invoke(app, ["export", str(tipper_fis), "--to", "fis", "--matlab"])
    assert result.exit_code == 0, result.output
    assert fis.read(result.stdout) == fis.read(TIPPER)
    refused = runner.invoke(app, ["export", str(tipper_fis), "--to", "fcl", "--matlab"])
    assert refused.exit_code == 1 and "--matlab applies to --to fis only" in refused.output


def test_unknown_target_format(tipper_fis: Path) -> None:
    with pytest.raises(FuzzcError, match="unknown target format 'xml'"):
        export_system(tipper_fis, "xml")
    with pytest.raises(FuzzcError, match="at least 2 points"):
        import_system(tipper_fis, samples=1)


def test_every_reference_file_imports_to_fz_that_parses_back(reference_dir: Path) -> None:
    files = sorted(
        p for p in reference_dir.rglob("*") if p.suffix in (".fll", ".fis", ".fcl") and p.is_file()
    )
    imported = 0
    for path in files:
        try:
            result = import_system(path)
        except FuzzcError as error:  # the 4 unreadable .fis files (docs/interchange.md)
            assert path.suffix == ".fis", (path, error)
            continue
        assert parse(result.text, str(path)) == result.system, path
        imported += 1
    assert imported >= len(files) - 4

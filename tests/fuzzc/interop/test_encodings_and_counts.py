"""Files as users have them: Windows code pages, counts that disagree, names that collide."""

from __future__ import annotations

from pathlib import Path

import pytest

from fuzzc.errors import Diagnostic, FuzzcError
from fuzzc.interop import decode, fis, fll, load, read_file
from tests.fuzzc.interop.test_fis import TIPPER

# The tipper as MATLAB on a Portuguese Windows saves it: names in Windows-1252.
PORTUGUESE = (
    TIPPER.replace("'service'", "'Atendimento_Posição'")
    .replace("'food'", "'Comida'")
    .replace("'tip'", "'Gorjeta'")
    .replace("'delicious'", "'deliciosa'")
)


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def test_a_cp1252_fis_reads_its_names_with_a_warning(tmp_path: Path) -> None:
    path = _write(tmp_path, "gorjeta.fis", PORTUGUESE.encode("cp1252"))
    notes: list[Diagnostic] = []
    system = load(path, notes=notes)
    # Decoding as UTF-8 with replacement gave 'Atendimento_Posi\ufffd\ufffdo'
    assert [v.name for v in system.inputs] == ["Atendimento_Posição", "Comida"]
    (note,) = notes
    assert note.severity == "warning"
    assert note.message == "not UTF-8 (byte 0xe7); read as Windows-1252 (cp1252)"
    line = PORTUGUESE.splitlines().index("Name='Atendimento_Posição'") + 1
    assert (note.span.file, note.span.line, note.span.column) == (str(path), line, 23)


def test_utf8_and_a_byte_order_mark_read_without_a_note(tmp_path: Path) -> None:
    for data in (PORTUGUESE.encode("utf-8"), b"\xef\xbb\xbf" + PORTUGUESE.encode("utf-8")):
        notes: list[Diagnostic] = []
        system, text = read_file(_write(tmp_path, "g.fis", data), notes=notes)
        assert system.inputs[0].name == "Atendimento_Posição" and notes == []
        assert text.startswith("% $Revision")


def test_bytes_cp1252_leaves_undefined_fall_back_to_latin_1() -> None:
    notes: list[Diagnostic] = []
    assert decode(b"a\x80b", "f", notes) == "a€b"  # cp1252's euro sign
    assert decode(b"x\ny\x81z", "f", notes) == "x\ny\x81z"  # undefined in cp1252: Latin-1
    assert [n.message for n in notes] == [
        "not UTF-8 (byte 0x80); read as Windows-1252 (cp1252)",
        "not UTF-8 (byte 0x81); read as Latin-1",
    ]
    assert (notes[1].span.line, notes[1].span.column) == (2, 2)


def test_two_variables_of_one_name_are_an_error_naming_both() -> None:
    # two distinct names that an encoding accident made equal, or a copy-paste
    text = TIPPER.replace("Name='food'", "Name='service'")
    with pytest.raises(FuzzcError) as caught:
        fis.read(text, "t.fis")
    assert caught.value.message == "[Input2] and [Input1] are both named 'service'"
    line = text.splitlines().index("Name='service'", 20) + 1
    assert caught.value.span.line == line


def test_count_mismatches_are_warnings_and_the_listed_entries_win() -> None:
    text = (
        TIPPER.replace("NumInputs=2", "NumInputs=3")
        .replace("NumRules=3", "NumRules=4")
        .replace("NumMFs=2", "NumMFs=1")
    )
    notes: list[Diagnostic] = []
    system = fis.read(text, "t.fis", notes=notes)
    assert len(system.inputs) == 2 and len(system.input("food").terms) == 2
    assert len(system.rule_blocks[0].rules) == 3
    assert sorted(n.message for n in notes) == [
        "NumInputs=3 but the file has 2 [Input] sections; read the 2",
        "NumMFs=1 but the file has 2 MF entries in [Input2]; read the 2",
        "NumRules=4 but the file has 3 rules in [Rules]; read the 3",
    ]
    assert all(n.severity == "warning" and n.span is not None for n in notes)
    clean: list[Diagnostic] = []
    fis.read(TIPPER, "t.fis", notes=clean)
    assert clean == []


FLL = """\
Engine: e
InputVariable: x
  range: 0 1
  term: low Triangle 0 0 1
OutputVariable: y
  range: 0 1
  term: small Triangle 0 0 1
  defuzzifier: Centroid 100
  default: 0
RuleBlock:
  rule: if x is low then y is small
"""


def test_an_empty_fll_is_an_error_not_a_nameless_system() -> None:
    for text in ("", "\n\n", "# nothing but a comment\n"):
        with pytest.raises(FuzzcError, match="empty FLL file") as caught:
            fll.read(text, "empty.fll")
        assert (caught.value.span.file, caught.value.span.line) == ("empty.fll", 1)
    # a file with variables but an empty Engine name is named after the file
    assert fll.read(FLL.replace("Engine: e", "Engine:"), "my-rules.fll").name == "myrules"


def test_fll_names_that_would_become_one_identifier_are_an_error() -> None:
    text = FLL.replace("InputVariable: x", "InputVariable: x-1").replace(
        "OutputVariable: y", "OutputVariable: x1"
    )
    with pytest.raises(FuzzcError) as caught:
        fll.read(text, "e.fll")
    assert caught.value.message == (
        "variable names 'x-1' (line 2) and 'x1' both become the identifier 'x1'"
    )
    assert caught.value.span.line == 5
    terms = FLL.replace(
        "  term: low Triangle 0 0 1", "  term: lo.w Triangle 0 0 1\n  term: low Triangle 0 0 1"
    )
    with pytest.raises(FuzzcError, match="term names 'lo.w' .* and 'low' both become"):
        fll.read(terms, "e.fll")


def test_import_reports_the_readers_warnings_and_takes_a_block(tmp_path: Path) -> None:
    from fuzzc.interop.convert import import_system
    from tests.fuzzc.interop.test_fcl_jfuzzylogic import TIPPER

    path = _write(tmp_path, "gorjeta.fis", PORTUGUESE.encode("cp1252"))
    imported = import_system(path)
    assert "input Atendimento_Posição [0, 10]" in imported.text
    first = imported.diagnostics[0]
    assert (first.severity, first.message) == (
        "warning",
        "not UTF-8 (byte 0xe7); read as Windows-1252 (cp1252)",
    )
    both = _write(tmp_path, "two.fcl", (TIPPER + TIPPER.replace("tipper", "other")).encode())
    with pytest.raises(FuzzcError, match="2 function blocks"):
        import_system(both)
    assert import_system(both, block="other").system.name == "other"

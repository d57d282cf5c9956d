"""The command layer on the files people really have (issue 9): CSVs from Excel and elsewhere,
damaged artifacts, unwritable destinations found before the work, imports that do not check,
and flags and notes that say what they mean."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from fuzzc.cli import app
from fuzzc.compiler import serialize
from fuzzc.compiler.compile import (
    compile_system,
    count_parameters,
    load_artifact,
    save_artifact,
    system_json,
)
from fuzzc.errors import FuzzcError
from fuzzc.language.parser import parse

REPO = Path(__file__).resolve().parents[3]
runner = CliRunner()

TIP = """\
system tip "service and food to tip"

input service [0, 10] learn
    term poor triangle(0, 0, 5)
    term good triangle(5, 10, 10)
end

input food [0, 10]
    term bad triangle(0, 0, 10)
    term tasty triangle(0, 10, 10)
end

output tip [0, 30]
    term low triangle(0, 5, 10)
    term high triangle(20, 25, 30)
    defuzzifier centroid resolution 100
    default 15
end

rules main
    if service is poor or food is bad then tip is low
    if service is good and food is tasty then tip is high
end
"""
DATA = "service,food,tip\n1,2,5\n9,9,25\n5,5,15\n2,8,10\n8,2,12\n"


@pytest.fixture
def rules(tmp_path: Path) -> Path:
    path = tmp_path / "tip.fz"
    path.write_text(TIP)
    return path


@pytest.fixture
def data(tmp_path: Path) -> Path:
    path = tmp_path / "tip.csv"
    path.write_text(DATA)
    return path


def invoke(*args: object):  # type: ignore[no-untyped-def]
    return runner.invoke(app, [str(a) for a in args], env={"COLUMNS": "200"})


def one_error(result) -> str:  # type: ignore[no-untyped-def]
    """The single unindented stderr line of a clean failure."""
    assert result.exit_code == 1, (result.exit_code, result.stdout, result.stderr)
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.stdout + result.stderr
    lines = [x for x in result.stderr.splitlines() if x.strip() and not x.startswith("  ")]
    assert len(lines) == 1, result.stderr
    return lines[0]


# ------------------------------------------------------------------ destinations, before work


def _never(*args: object, **kwargs: object) -> None:
    raise AssertionError("the work started although the destination cannot be written")


@pytest.mark.parametrize("where", ["output-is-a-folder", "run-dir-under-a-file"])
def test_fit_refuses_an_unwritable_destination_before_training(
    where: str, rules: Path, data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("fuzzc.learning.fit.fit", _never)
    out, extra = tmp_path / "learned.fz", []
    (tmp_path / "file.txt").write_text("a file")
    if where == "output-is-a-folder":
        out.mkdir()
        named = out
    else:
        named = tmp_path / "file.txt" / "run"
        extra = ["--run-dir", named]
    line = one_error(invoke("fit", rules, data, "-t", "tip", "-o", out, *extra))
    assert str(named) in line and "cannot write" in line


def test_run_refuses_an_unwritable_output_before_the_episodes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("fuzzc.agents.episodes.run_rules", _never)
    (tmp_path / "metrics.json").mkdir()
    line = one_error(invoke("run", REPO / "rules" / "control.fz", "-o", tmp_path / "metrics.json"))
    assert "metrics.json: cannot write: it is a directory" in line


def test_compile_refuses_an_unwritable_output_before_compiling(
    rules: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("fuzzc.compiler.compile.compile_system", _never)
    (tmp_path / "file.txt").write_text("a file")
    line = one_error(invoke("compile", rules, "-o", tmp_path / "file.txt" / "tip.pt"))
    folder = tmp_path / "file.txt"
    assert line == f"error: {folder}/tip.pt: cannot write: {folder} is not a directory"


def test_fmt_checks_every_file_before_rewriting_any(tmp_path: Path) -> None:
    first, second = tmp_path / "a.fz", tmp_path / "b.fz"
    first.write_text(TIP.replace("    term", "  term"))
    (tmp_path / "link.fz").symlink_to("folder.fz")
    (tmp_path / "folder.fz").mkdir()
    line = one_error(invoke("fmt", first, tmp_path / "link.fz"))
    assert "link.fz: cannot write: it is a directory" in line
    assert first.read_text() == TIP.replace("    term", "  term")  # untouched: refused first
    assert not second.exists()


# --------------------------------------------------------------------------------- CSV input


def _eval_input(rules: Path, csv: Path):  # type: ignore[no-untyped-def]
    return invoke("eval", rules, "--input", csv)


def test_eval_reads_a_csv_with_a_byte_order_mark_and_crlf(rules: Path, tmp_path: Path) -> None:
    plain, excel = tmp_path / "plain.csv", tmp_path / "excel.csv"
    plain.write_text("service,food\n1,2\n9,9\n")
    excel.write_bytes(b"\xef\xbb\xbfservice,food\r\n1,2\r\n9,9\r\n")
    expected = _eval_input(rules, plain)
    got = _eval_input(rules, excel)
    assert expected.exit_code == 0 and got.exit_code == 0, got.stderr
    assert got.stdout == expected.stdout
    assert got.stdout.splitlines()[0] == "service,food,tip"


def test_eval_names_the_line_of_a_byte_that_is_not_utf8(rules: Path, tmp_path: Path) -> None:
    csv = tmp_path / "latin1.csv"
    csv.write_bytes("service,food\n1,2\n9,9 # café\n".encode("latin-1"))
    line = one_error(_eval_input(rules, csv))
    assert line.startswith(f"error: --input {csv}:3: not a UTF-8 text file")


def test_eval_refuses_a_column_given_twice(rules: Path, tmp_path: Path) -> None:
    csv = tmp_path / "twice.csv"
    csv.write_text("service,food,service\n1,2,3\n")
    line = one_error(_eval_input(rules, csv))
    assert line == f"error: --input {csv}:1: column 'service' appears twice (columns 1 and 3)"


def test_eval_refuses_what_the_csv_reader_cannot_read(rules: Path, tmp_path: Path) -> None:
    csv = tmp_path / "blob.csv"
    csv.write_bytes(b"service,food\n" + b"1" * 200_000 + b",2\n")
    line = one_error(_eval_input(rules, csv))
    assert line.startswith(f"error: --input {csv}:2: not a CSV file (field larger than field")


def test_fit_refuses_a_column_given_twice(rules: Path, tmp_path: Path) -> None:
    csv = tmp_path / "twice.csv"
    csv.write_text("service,food,tip,food\n1,2,5,3\n9,9,25,3\n")
    line = one_error(invoke("fit", rules, csv, "-t", "tip", "-o", tmp_path / "l.fz"))
    assert line.startswith(f"error: {csv}:1: column 'food' appears twice")
    assert not (tmp_path / "l.run").exists()


def test_fit_reads_a_csv_with_a_byte_order_mark(rules: Path, tmp_path: Path) -> None:
    csv = tmp_path / "excel.csv"
    csv.write_bytes(b"\xef\xbb\xbf" + DATA.replace("\n", "\r\n").encode())
    result = invoke("fit", rules, csv, "-t", "tip", "-o", tmp_path / "l.fz", "--epochs", "1", "-q")
    assert result.exit_code == 0, result.stderr
    assert (tmp_path / "l.fz").read_text().startswith("system tip")


def test_the_nan_notice_is_one_clean_line(rules: Path, tmp_path: Path) -> None:
    csv = tmp_path / "nan.csv"
    csv.write_text("service,food\nnan,2\n9,9\n")
    result = _eval_input(rules, csv)
    assert result.exit_code == 0, result.stderr
    assert result.stderr == (
        "note: 1 input row(s) hold NaN: tip set to the declared default there\n"
    )
    assert result.stdout.splitlines()[1] == "nan,2.0,15.0"


# ------------------------------------------------------------------------------- artifacts


@pytest.mark.parametrize("command", ["eval", "plot"])
@pytest.mark.parametrize("keep", [0, 100, 0.5, -20])
def test_a_truncated_artifact_is_not_a_readable_artifact(
    command: str, keep: float, rules: Path, tmp_path: Path
) -> None:
    whole = tmp_path / "whole.pt"
    save_artifact(compile_system(parse(TIP, "tip.fz")), whole)
    data = whole.read_bytes()
    cut = int(len(data) * keep) if isinstance(keep, float) else keep
    artifact = tmp_path / "cut.pt"
    artifact.write_bytes(data[:cut])
    extra = ["--set", "service=1", "--set", "food=2"] if command == "eval" else ["-o", "x.png"]
    line = one_error(invoke(command, artifact, *extra))
    assert line == f"error: {artifact}: not a readable fuzzc artifact (empty, truncated or damaged)"


def test_count_parameters_builds_the_state_dict_once(monkeypatch: pytest.MonkeyPatch) -> None:
    module = compile_system(parse(TIP, "tip.fz"))
    calls = []
    original = module.state_dict

    def counting(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, "state_dict", counting)
    learnable, fixed = count_parameters(module)
    assert (learnable, len(calls)) == (6, 1)
    assert fixed == sum(b.numel() for n, b in module.named_buffers() if n in original())


def test_the_artifact_json_is_the_serialised_ir() -> None:
    system = parse(TIP.replace("default 15", "default nan"), "tip.fz")
    assert math.isnan(system.outputs[0].default)
    assert json.loads(system_json(system)) == json.loads(
        json.dumps(serialize.system_to_data(system))
    )
    back = serialize.system_from_data(json.loads(system_json(system)))
    assert back == system


def test_an_artifact_with_nested_data_still_loads(tmp_path: Path) -> None:
    """Artifacts written before the IR became one JSON string."""
    module = compile_system(parse(TIP, "tip.fz"), "exact", torch.float64)
    path = tmp_path / "old.pt"
    payload = {
        "format": "fuzzc-module",
        "version": 1,
        "system": serialize.system_to_data(module.system),
        "mode": "exact",
        "dtype": "float64",
        "clamp": module.clamp,
        "layout": module.layout,
        "state_dict": module.state_dict(),
    }
    torch.save(payload, path)
    x = torch.tensor([[1.0, 2.0], [9.0, 9.0]], dtype=torch.float64)
    assert torch.equal(load_artifact(path)(x), module(x))


@pytest.mark.parametrize("damage", ["missing", "unexpected", "shape"])
def test_a_state_dict_that_does_not_fit_is_refused(damage: str, tmp_path: Path) -> None:
    path = tmp_path / "tip.pt"
    save_artifact(compile_system(parse(TIP, "tip.fz")), path)
    payload = torch.load(path, weights_only=True)
    state = payload["state_dict"]
    name = next(iter(state))
    if damage == "missing":
        del state[name]
    elif damage == "unexpected":
        state["rules.extra.weight"] = torch.ones(1)
    else:
        state[name] = torch.ones(7)
    torch.save(payload, path)
    with pytest.raises(FuzzcError, match="the state dict does not fit the system"):
        load_artifact(path)


# ------------------------------------------------------------------------- fit, import, flags


def test_fit_will_not_overwrite_the_rules_it_learns_from(rules: Path, data: Path) -> None:
    line = one_error(invoke("fit", rules, data, "-t", "tip", "-o", rules, "--epochs", "1"))
    assert f"-o {rules}: that is the rules file being fitted" in line
    assert rules.read_text() == TIP
    forced = invoke("fit", rules, data, "-t", "tip", "-o", rules, "--epochs", "1", "-q", "--force")
    assert forced.exit_code == 0, forced.stderr
    assert rules.read_text() != TIP


INVERTED = """\
Engine: inverted
InputVariable: a
  range: 10 0
  term: low Triangle 0 5 10
OutputVariable: y
  range: 0 1
  defuzzifier: Centroid 100
  default: nan
  term: hi Triangle 0 0.5 1
RuleBlock: rb
  conjunction: Minimum
  implication: Minimum
  activation: General
  rule: if a is low then y is hi
"""


def test_import_fails_when_the_result_does_not_check(tmp_path: Path) -> None:
    source, out = tmp_path / "inverted.fll", tmp_path / "inverted.fz"
    source.write_text(INVERTED)
    result = invoke("import", source, "-o", out)
    assert result.exit_code == 1 and not out.exists()
    first = result.stderr.splitlines()[0]
    assert first.startswith(f"{source}:2:1: fuzzc check: error: the universe of 'a' is inverted")
    assert "nothing written (--force writes it anyway)" in result.stderr
    forced = invoke("import", source, "-o", out, "--force")
    assert forced.exit_code == 1 and out.read_text().startswith("system inverted")


def test_import_names_a_bad_from_value(tmp_path: Path) -> None:
    source = tmp_path / "x.fll"
    source.write_text(INVERTED)
    result = invoke("import", source, "--from", "xyz")
    assert one_error(result) == "error: --from 'xyz': not a format import reads"
    assert "hint: use fll, fis or fcl" in result.stderr


def test_eval_hint_names_no_flag_eval_lacks(rules: Path, tmp_path: Path) -> None:
    odd = tmp_path / "tip.txt"
    odd.write_text(TIP)
    result = invoke("eval", odd, "--set", "service=1")
    assert one_error(result) == f"error: {odd}: cannot tell the format from the extension '.txt'"
    assert "--from" not in result.stderr and ".fz, .fll, .fis, .fcl, .pt" in result.stderr


def test_diff_takes_any_format_import_takes(rules: Path, tmp_path: Path) -> None:
    from fuzzc.interop import write_text

    system = parse(TIP, "tip.fz")
    moved = parse(TIP.replace("triangle(20, 25, 30)", "triangle(21, 26, 30)"), "moved.fz")
    (tmp_path / "tip.fll").write_text(write_text(system, "fll"))
    (tmp_path / "moved.fll").write_text(write_text(moved, "fll"))
    result = invoke("diff", tmp_path / "tip.fll", tmp_path / "moved.fll")
    assert result.exit_code == 0, result.stderr
    row = next(line for line in result.stdout.splitlines() if "high" in line)
    assert "moved" in row and "25 -> 26" in row
    same = invoke("diff", rules, tmp_path / "tip.fll")
    assert same.exit_code == 0 and "no rule added, removed or reweighted" in same.stdout


def test_plot_names_an_image_format_it_cannot_write(rules: Path, tmp_path: Path) -> None:
    result = invoke("plot", rules, "-o", tmp_path / "mf.xyz")
    assert (
        one_error(result) == f"error: -o {tmp_path / 'mf.xyz'}: matplotlib cannot write .xyz images"
    )
    assert ".png" in result.stderr and ".svg" in result.stderr
    assert list(tmp_path.iterdir()) == [rules]


def test_conform_on_a_folder_without_systems_says_so(tmp_path: Path) -> None:
    line = one_error(invoke("conform", tmp_path))
    assert line == f"error: {tmp_path}: no reference systems found"

"""Every command against a corpus of hostile inputs and unwritable outputs.

A bad file or destination must end the way every fuzzc error ends: a non-zero exit, one line of
error on stderr (hint and source excerpt lines, indented, may follow), no traceback, and no
output file (or temp file) left behind. Legitimate oddities (CRLF line ends, Excel's byte-order
mark, a symlink) must work.

A command joins the harness with one `Row` in ROWS; `test_every_command_is_in_the_table` fails
until it does.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from typer.testing import CliRunner

from fuzzc.cli import app

REPO = Path(__file__).resolve().parents[2]
runner = CliRunner()

TIP = """\
# a small learnable system for the CLI tests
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
EXPERIMENT = """\
name = "hostile"
seeds = 2
variants = ["drl", "rules"]

[tasks.cartpole]
env = "fuzzc/DriftCartPole-v0"
rules = "{rules}"
steps = 512
metric = "failure"
direction = "down"
"""
DATA = "service,food,tip\n1,2,5\n9,9,25\n5,5,15\n2,8,10\n8,2,12\n"
POINTS = "service,food\n1,2\n9,9\n5,5\n"

# Placeholders in a row's argv.
IN, OUT, RULES, CSV = "{in}", "{out}", "{rules}", "{csv}"

FAIL, OK, EITHER = "fail", "ok", "either"


@dataclass(frozen=True)
class Row:
    """One command line: IN takes each hostile input of kind `reads`, OUT each bad destination."""

    command: str
    argv: tuple[str, ...]
    reads: str | None  # the kind of file IN is (a key of GOOD), None: the row reads nothing
    out: str | None = None  # the output file's name when the row writes one (OUT)
    expect: dict[str, str] = field(default_factory=dict)  # corpus -> FAIL/OK/EITHER overrides
    skip: frozenset[str] = frozenset()  # corpora that do not apply (or cost too much)
    good: str | None = None  # for OUT cases: the kind of good input (default: `reads`)

    @property
    def id(self) -> str:
        return " ".join(a for a in self.argv if a not in (IN, OUT, RULES, CSV))[:40]


SETS = ("--set", "service=1", "--set", "food=2")
FIT = ("-t", "tip", "--epochs", "2", "-q")
ROWS: list[Row] = [
    Row("check", ("check", IN), "fz"),
    Row("show", ("show", IN), "fz"),
    Row("fmt", ("fmt", IN), "fz"),
    Row("compile", ("compile", IN, "-o", OUT), "fz", out="out.pt"),
    Row("eval", ("eval", IN, *SETS, "-o", OUT), "fz", out="out.csv"),
    Row("eval", ("eval", IN, *SETS, "-o", OUT, "--mode", "exact"), "pt", out="out.csv"),
    Row("eval", ("eval", RULES, "--input", IN, "-o", OUT), "points", out="out.csv"),
    Row("plot", ("plot", IN, "-o", OUT), "fz", out="out.png"),
    Row("plot", ("plot", IN, "-o", OUT, "--compare", RULES), "pt", out="out.png"),
    Row("import", ("import", IN, "-o", OUT), "fll", out="out.fz"),
    Row("export", ("export", IN, "--to", "fll", "-o", OUT), "fz", out="out.fll"),
    Row("export", ("export", IN, "--to", "fll", "-o", OUT), "fll", out="out.fll"),
    Row("fit", ("fit", IN, CSV, *FIT, "-o", OUT), "fz", out="learned.fz"),
    Row("fit", ("fit", RULES, IN, *FIT, "-o", OUT, "--seed", "1"), "csv", out="learned.fz"),
    Row("init", ("init", IN, "-t", "tip", "-o", OUT), "csv", out="start.fz"),
    Row("export-learned", ("export-learned", IN, "-o", OUT), "checkpoint", out="learned.fz"),
    Row("diff", ("diff", IN, RULES), "fz"),
    Row("diff", ("diff", RULES, IN), "fll"),
    Row("run", ("run", IN, "-n", "1", "-o", OUT), "envfz", out="metrics.json"),
    Row("conform", ("conform", IN), "dir"),
    Row("envs", ("envs",), None),
    Row(
        "train",
        ("train", "--env", "fuzzc/DriftCartPole-v0", "--rules", IN, "--out", OUT, "--steps", "64"),
        "envfz",
        out="run",
        # --out names a run directory: good rules mean a training run, too slow for this table
        skip=frozenset({"crlf", "bom", "symlink", "directory-out", "symlink-out", "kept-mode"}),
    ),
    Row("evaluate", ("evaluate", IN), "dir"),
    Row("explain", ("explain", IN, *SETS), "fz"),
    Row("explain", ("explain", IN, *SETS, "--html", OUT), "fz", out="report.html"),
    Row("explain", ("explain", IN, "--episode", "0", "--step", "0"), "dir"),
    # A run directory is a folder: its hostile cases fail before anything is written.
    Row("record", ("record", IN, "--max-steps", "2", "-o", "run.gif"), "dir"),
    Row("verify", ("verify", IN, "--max-boxes", "20", "--time-limit", "1"), "fz"),
    Row("export-policy", ("export-policy", IN, "-o", "policy.onnx"), "dir"),
    Row("bench", ("bench", IN, "--points", "64", "--rows", "4", "--seconds", "0.2"), "fz"),
    Row("experiment", ("experiment", IN, "--dry-run"), "toml", expect={"truncated": EITHER}),
]

# ------------------------------------------------------------------------------------ corpus


def _huge(path: Path) -> None:
    with path.open("wb") as handle:  # sparse: 65 MiB of NUL bytes, over every size cap
        handle.truncate(65 * 2**20)


def _with_bytes(transform: Callable[[bytes], bytes]) -> Callable[[Path, bytes], None]:
    return lambda path, good: path.write_bytes(transform(good))


def _non_utf8(good: bytes) -> bytes:
    return good.replace(b"\n", " caf\xe9\n".encode("latin-1"), 1)  # a Latin-1 byte on line 1


def _symlink(path: Path, good: bytes) -> None:
    target = path.with_name("target" + path.suffix)
    target.write_bytes(good)
    path.symlink_to(target.name)


# corpus name -> how to make IN from the good bytes of its kind (None: leave IN missing)
INPUTS: dict[str, Callable[[Path, bytes], None] | None] = {
    "missing": None,
    "empty": _with_bytes(lambda good: b""),
    "binary": _with_bytes(lambda good: bytes(range(256)) * 8),
    "truncated": _with_bytes(lambda good: good[: len(good) * 3 // 5]),
    "non-utf8": _with_bytes(_non_utf8),
    "bom": _with_bytes(lambda good: b"\xef\xbb\xbf" + good),
    "crlf": _with_bytes(lambda good: good.replace(b"\n", b"\r\n")),
    "huge": lambda path, good: _huge(path),
    "directory": lambda path, good: path.mkdir(),
    "symlink": _symlink,
}


def _duplicate_column(good: bytes) -> bytes:
    """The last column of the header renamed as the first: `service,...,service`."""
    header, rest = good.split(b"\n", 1)
    names = header.split(b",")
    return b",".join([*names[:-1], names[0]]) + b"\n" + rest


CSV_INPUTS: dict[str, Callable[[Path, bytes], None] | None] = {
    "nan-cell": _with_bytes(lambda good: good.replace(b"\n1,", b"\nnan,", 1)),
    "inf-cell": _with_bytes(lambda good: good.replace(b"\n1,", b"\ninf,", 1)),
    "blank-cell": _with_bytes(lambda good: good.replace(b"\n1,", b"\n,", 1)),
    "duplicate-column": _with_bytes(_duplicate_column),
}

# What each corpus must do, unless a kind or a row says otherwise.
EXPECT = {
    "missing": FAIL,
    "empty": FAIL,
    "binary": FAIL,
    "truncated": FAIL,
    "non-utf8": FAIL,
    "bom": EITHER,
    "crlf": OK,
    "huge": FAIL,
    "directory": FAIL,
    "symlink": OK,
    "nan-cell": EITHER,
    "inf-cell": EITHER,
    "blank-cell": FAIL,
    "duplicate-column": FAIL,
    "file-as-dir": FAIL,
    "empty-dir": FAIL,
}
KIND_EXPECT: dict[str, dict[str, str]] = {
    # Excel's "CSV UTF-8" starts with a byte-order mark: that is a CSV like any other.
    "csv": {"bom": OK, "truncated": EITHER},
    "points": {"bom": OK, "truncated": EITHER},
    # FLL is line by line (a cut file can still be a system); other tools' files are often
    # Latin-1, which the readers may decode with a note.
    "fll": {"truncated": EITHER, "non-utf8": EITHER},
    "fz": {"bom": EITHER},
    # Binary files: a changed byte is a damaged file.
    "pt": {"crlf": FAIL, "bom": FAIL},
    "checkpoint": {"crlf": FAIL, "bom": FAIL},
}
# Inputs that are not files: folders (conform's reference folder, evaluate's run directory).
DIR_INPUTS = ("missing", "file-as-dir", "empty-dir")


def expectation(row: Row, corpus: str) -> str:
    if corpus in row.expect:
        return row.expect[corpus]
    return KIND_EXPECT.get(row.reads or "", {}).get(corpus, EXPECT[corpus])


# ------------------------------------------------------------------------------- good files


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes | Path]:
    """The good file of each kind, made once: a .fz, its FLL, a CSV, a compiled artifact, a fit's
    checkpoint and rules bound to an environment."""
    from fuzzc.compiler.compile import compile_system, save_artifact
    from fuzzc.interop import write_text
    from fuzzc.language.parser import parse

    where = tmp_path_factory.mktemp("good")
    system = parse(TIP, "tip.fz")
    (where / "tip.fz").write_text(TIP)
    (where / "tip.csv").write_text(DATA)
    save_artifact(compile_system(system), where / "tip.pt")
    result = runner.invoke(
        app,
        ["fit", str(where / "tip.fz"), str(where / "tip.csv"), *FIT, "-o", str(where / "l.fz")],
    )
    assert result.exit_code == 0, result.output
    return {
        "fz": TIP.encode(),
        "fll": write_text(system, "fll").encode(),
        "csv": DATA.encode(),
        "points": POINTS.encode(),
        "pt": (where / "tip.pt").read_bytes(),
        "checkpoint": (where / "l.run" / "last.pt").read_bytes(),
        "envfz": (REPO / "rules" / "control.fz").read_bytes(),
        "toml": EXPERIMENT.replace("{rules}", (REPO / "rules" / "control.fz").as_posix()).encode(),
        "rules": where / "tip.fz",
        "data": where / "tip.csv",
    }


SUFFIX = {"fz": ".fz", "envfz": ".fz", "fll": ".fll", "pt": ".pt", "checkpoint": ".pt"}
SUFFIX |= {"csv": ".csv", "points": ".csv", "toml": ".toml"}


def argv(row: Row, good: dict, source: Path, out: Path | None) -> list[str]:
    values = {IN: str(source), OUT: str(out), RULES: str(good["rules"]), CSV: str(good["data"])}
    return [values.get(a, a) for a in row.argv]


def invoke(args: list[str]):  # type: ignore[no-untyped-def]
    return runner.invoke(app, args, env={"COLUMNS": "160"})


def assert_clean_failure(result, names: Path | None = None) -> None:  # type: ignore[no-untyped-def]
    """Exit non-zero with exactly one unindented line on stderr and no traceback."""
    shown = f"exit {result.exit_code}\nstdout:\n{result.stdout}\nstderr:\n{result.stderr}"
    assert result.exit_code not in (0, None), shown
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"{type(result.exception).__name__}: {result.exception}\n{shown}"
    )
    assert "Traceback" not in result.stdout + result.stderr, shown
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    headlines = [line for line in lines if not line.startswith("  ")]
    assert len(headlines) == 1, shown
    if names is not None:
        assert names.name in headlines[0], shown


def assert_nothing_left(folder: Path, before: set[Path]) -> None:
    """No new file (a partial output, a temp file, a run directory) under `folder`."""
    left = {p for p in folder.rglob("*")} - before
    assert not left, sorted(str(p) for p in left)


def assert_success(result) -> None:  # type: ignore[no-untyped-def]
    shown = f"exit {result.exit_code}\nstdout:\n{result.stdout}\nstderr:\n{result.stderr}"
    assert result.exit_code == 0, shown
    assert "Traceback" not in result.stdout + result.stderr, shown


# ------------------------------------------------------------------------------------ inputs


REGISTERED = {c.name or c.callback.__name__ for c in app.registered_commands}  # type: ignore[union-attr]


def _input_cases() -> list:  # type: ignore[type-arg]
    cases = []
    for row in ROWS:
        if row.reads is None or row.command not in REGISTERED:
            continue
        corpora = (
            DIR_INPUTS
            if row.reads == "dir"
            else (*INPUTS, *(CSV_INPUTS if row.reads in ("csv", "points") else ()))
        )
        for corpus in corpora:
            if corpus not in row.skip:
                cases.append(pytest.param(row, corpus, id=f"{row.id}-{row.reads}-{corpus}"))
    return cases


@pytest.mark.parametrize(("row", "corpus"), _input_cases())
def test_hostile_input(row: Row, corpus: str, good: dict, tmp_path: Path) -> None:
    source = tmp_path / f"in{SUFFIX.get(row.reads or '', '')}"
    if row.reads == "dir":
        if corpus == "file-as-dir":
            source.write_text("not a folder\n")
        elif corpus == "empty-dir":
            source.mkdir()
    else:
        make = {**INPUTS, **CSV_INPUTS}[corpus]
        if make is not None:
            make(source, good[row.reads])  # type: ignore[arg-type]
    out = tmp_path / "outputs" / row.out if row.out else None
    before = set(tmp_path.rglob("*"))
    result = invoke(argv(row, good, source, out))
    expected = expectation(row, corpus)
    if expected == OK or (expected == EITHER and result.exit_code == 0):
        assert_success(result)
        return
    assert_clean_failure(result, names=source)
    if corpus == "duplicate-column":
        assert "'service'" in result.stderr, result.stderr
    if row.command != "fmt":  # fmt's output is its input, changed in place
        assert_nothing_left(tmp_path, before)


# ----------------------------------------------------------------------------------- outputs


def _read_only_folder() -> Path | None:
    """A folder that refuses new files even to root (a file system's own rules, not mode bits)."""
    for candidate in (Path("/sys"), Path("/proc")):
        if not candidate.is_dir():
            continue
        try:
            fd, probe = tempfile.mkstemp(dir=candidate)
        except OSError:
            return candidate
        os.close(fd)
        Path(probe).unlink()
    return None


OUTPUTS = ("directory-out", "under-a-file", "read-only", "symlink-out", "kept-mode")


def _output_cases() -> list:  # type: ignore[type-arg]
    """The first row of each command that writes: its destination is checked the same way
    whatever it reads."""
    first: dict[str, Row] = {}
    for row in ROWS:
        if row.out is not None and row.command in REGISTERED:
            first.setdefault(row.command, row)
    return [
        pytest.param(row, corpus, id=f"{row.id}-{corpus}")
        for row in first.values()
        for corpus in OUTPUTS
        if corpus not in row.skip
    ]


def _good_input(row: Row, good: dict, folder: Path) -> Path:
    kind = row.good or row.reads
    assert kind is not None
    if kind == "dir":
        raise AssertionError("a row that writes takes a file")
    source = folder / f"in{SUFFIX[kind]}"
    source.write_bytes(good[kind])
    return source


@pytest.mark.parametrize(("row", "corpus"), _output_cases())
def test_unwritable_output(row: Row, corpus: str, good: dict, tmp_path: Path) -> None:
    assert row.out is not None
    source = _good_input(row, good, tmp_path)
    if corpus == "directory-out":
        out = tmp_path / row.out
        out.mkdir()
    elif corpus == "under-a-file":
        (tmp_path / "file.txt").write_text("a file, not a folder\n")
        out = tmp_path / "file.txt" / row.out
    elif corpus == "read-only":
        folder = _read_only_folder()
        if folder is None:
            pytest.skip("no folder here refuses new files (running as root, no /sys or /proc)")
        out = folder / "fuzzc-test" / row.out
    elif corpus == "symlink-out":
        target = tmp_path / f"target-{row.out}"
        target.write_bytes(b"old\n")
        out = tmp_path / row.out
        out.symlink_to(target.name)
    else:
        out = tmp_path / row.out
        out.write_bytes(b"old\n")
        out.chmod(0o640)
    before = set(tmp_path.rglob("*"))
    result = invoke(argv(row, good, source, out))
    if corpus == "symlink-out":
        assert_success(result)
        assert out.is_symlink(), "the link was replaced by a file"
        assert target.read_bytes() != b"old\n", "the link's target was not written"
        return
    if corpus == "kept-mode":
        assert_success(result)
        assert out.read_bytes() != b"old\n"
        assert oct(out.stat().st_mode & 0o777) == oct(0o640)
        return
    assert_clean_failure(result, names=out)
    assert_nothing_left(tmp_path, before)
    if corpus == "directory-out":
        assert not any(out.iterdir()), "something was written into the directory"


def test_fmt_keeps_mode_and_symlink(good: dict, tmp_path: Path) -> None:
    """fmt rewrites in place: the file keeps its mode, and a symlink keeps pointing at the
    (now formatted) target."""
    target = tmp_path / "real.fz"
    target.write_bytes(good["fz"])
    target.chmod(0o644)
    link = tmp_path / "link.fz"
    link.symlink_to(target.name)
    result = invoke(["fmt", str(link)])
    assert_success(result)
    assert "reformatted" in result.stdout
    assert link.is_symlink() and link.resolve() == target
    assert target.read_bytes() != good["fz"]
    assert oct(target.stat().st_mode & 0o777) == oct(0o644)
    assert invoke(["fmt", "--check", str(target)]).exit_code == 0


# ------------------------------------------------------------------------------- the table


def test_every_command_is_in_the_table() -> None:
    assert REGISTERED - {row.command for row in ROWS} == set()


def test_the_harness_has_teeth(good: dict, tmp_path: Path) -> None:
    """The checks fail on what they must catch: a traceback, two error lines, a success."""

    class Fake:
        def __init__(self, code: int, stderr: str, exception: BaseException | None) -> None:
            self.exit_code, self.stdout, self.stderr, self.exception = code, "", stderr, exception

    for fake in (
        Fake(1, "Traceback (most recent call last):\n", SystemExit(1)),
        Fake(1, "error: a\nerror: b\n", SystemExit(1)),
        Fake(1, "", OSError("boom")),
        Fake(0, "", None),
    ):
        with pytest.raises(AssertionError):
            assert_clean_failure(fake)
    (tmp_path / "left.tmp").write_text("")
    with pytest.raises(AssertionError):
        assert_nothing_left(tmp_path, set())

"""`fuzzc compile` runs without the cyclic garbage collector and ends its process without
Python's teardown (0.3 s of CPU each at 10,000 rules), and loses nothing by it: its table is
printed whole, its artifact is complete, errors still exit 1; in-process callers get the
collector back."""

from __future__ import annotations

import gc
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from fuzzc.cli import app
from fuzzc.compiler.compile import load_artifact

REPO = Path(__file__).resolve().parents[3]
TIPPER = REPO / "rules" / "tipper.fz"

# The console script's entry point, with an exit handler that says whether teardown ran.
_MAIN = """
import atexit, sys
atexit.register(lambda: print("teardown ran", file=sys.stderr))
sys.argv = ["fuzzc", *sys.argv[1:]]
from fuzzc.cli import main
main()
"""


def _fuzzc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _MAIN, *args], capture_output=True, text=True, cwd=REPO
    )


def test_compile_skips_teardown_and_keeps_its_output(tmp_path: Path) -> None:
    target = tmp_path / "tipper.pt"
    done = _fuzzc("compile", str(TIPPER), "-o", str(target))
    assert done.returncode == 0, done.stderr
    assert "teardown ran" not in done.stderr
    assert done.stdout.rstrip().endswith("┘")  # the table's last line made it out
    assert "tipper (exact) ->" in done.stdout
    assert load_artifact(target).system.name == "tipper"


def test_a_failed_compile_still_says_why_and_exits_1(tmp_path: Path) -> None:
    done = _fuzzc("compile", str(tmp_path / "missing.fz"), "-o", str(tmp_path / "m.pt"))
    assert done.returncode == 1
    assert "teardown ran" not in done.stderr
    missing = tmp_path / "missing.fz"
    assert done.stderr.strip() == f"error: {missing}: cannot read: No such file or directory"
    assert not (tmp_path / "m.pt").exists()


def test_other_commands_tear_down_as_usual() -> None:
    done = _fuzzc("check", str(TIPPER))
    assert done.returncode == 0, done.stderr
    assert "teardown ran" in done.stderr


def test_in_process_callers_get_the_collector_back(tmp_path: Path) -> None:
    assert gc.isenabled()
    result = CliRunner().invoke(app, ["compile", str(TIPPER), "-o", str(tmp_path / "t.pt")])
    assert result.exit_code == 0, result.output
    assert gc.isenabled()
    result = CliRunner().invoke(app, ["compile", str(tmp_path / "missing.fz")])
    assert result.exit_code == 1
    assert gc.isenabled()

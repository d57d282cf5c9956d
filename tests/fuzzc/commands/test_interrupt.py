"""Ctrl-C in any command: one line, exit 130, no traceback, no output file."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]


def test_ctrl_c_in_fuzzc_run_is_one_line_and_exit_130(tmp_path: Path) -> None:
    out = tmp_path / "metrics.json"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fuzzc.cli",
            "run",
            str(REPO / "rules" / "nav.fz"),
            "--episodes",
            "20000",
            "-o",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    time.sleep(6)  # past the imports, inside the episodes
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["interrupted: nothing more was written"], stderr
    assert not out.exists()

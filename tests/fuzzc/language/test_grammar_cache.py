"""The analysed grammar is kept between processes in a folder only its user can write."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fuzzc.language.parser import grammar_cache

REPO = Path(__file__).resolve().parents[3]
ERROR = "s.fz:4:1: error: expected ',' or ')' after an argument of triangle(...), found 'end'"

# In a fresh process: parse a file with an error, print the error and where the cache went.
_PARSE = """
from fuzzc.errors import FuzzcError
from fuzzc.language.parser import grammar_cache, parse
try:
    parse('system s\\ninput x [0, 1]\\n    term a triangle(0, 0.5\\nend\\n', 's.fz')
except FuzzcError as err:
    print(err.render().splitlines()[0])
print(grammar_cache())
"""


def _fresh(env: dict[str, str]) -> list[str]:
    done = subprocess.run(
        [sys.executable, "-c", _PARSE],
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
        env={**os.environ, **env},
    )
    return done.stdout.splitlines()


def test_the_cache_lives_under_xdg_cache_home(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("FUZZC_NO_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    where = grammar_cache()
    assert isinstance(where, str)
    assert Path(where).parent == tmp_path / "fuzzc"
    assert (tmp_path / "fuzzc").stat().st_mode & 0o777 == 0o700


def test_no_cache_in_a_folder_others_can_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("FUZZC_NO_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    (tmp_path / "fuzzc").mkdir(mode=0o700)
    (tmp_path / "fuzzc").chmod(0o777)
    assert grammar_cache() is False


def test_no_cache_when_turned_off_or_unwritable(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("FUZZC_NO_CACHE", "1")
    assert grammar_cache() is False
    monkeypatch.delenv("FUZZC_NO_CACHE")
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "file"))  # not a folder
    assert grammar_cache() is False


def test_a_cached_grammar_parses_and_reports_errors_as_a_fresh_one(tmp_path: Path) -> None:
    env = {"XDG_CACHE_HOME": str(tmp_path)}
    uncached = _fresh({**env, "FUZZC_NO_CACHE": "1"})
    assert uncached == [ERROR, "False"]
    assert not (tmp_path / "fuzzc").exists()
    first = _fresh(env)  # builds the tables and writes the cache
    cache = Path(first[1])
    assert first == [ERROR, str(tmp_path / "fuzzc" / cache.name)]
    size = cache.stat().st_size
    assert size > 10_000
    assert _fresh(env) == first  # reads it
    # Cut short, as by a crash while writing: Lark cannot read it, builds again, rewrites it.
    cache.write_bytes(cache.read_bytes()[: size // 2])
    assert _fresh(env) == first
    assert cache.stat().st_size > 0.9 * size  # whole again (pickled sets vary in size a little)

"""Output files: written atomically, with the mode a user expects, through symlinks; and a
destination that cannot be written is refused before any work (fuzzc.files)."""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

import pytest

from fuzzc.errors import FuzzcError
from fuzzc.files import check_writable, write_atomic


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture
def umask_027():  # type: ignore[no-untyped-def]
    old = os.umask(0o027)
    yield
    os.umask(old)


def test_a_new_file_gets_the_umask_mode_not_0600(tmp_path: Path, umask_027: None) -> None:
    write_atomic(tmp_path / "new.txt", "x")
    assert oct(mode(tmp_path / "new.txt")) == oct(0o640)
    os.umask(0o022)
    write_atomic(tmp_path / "other.txt", b"x")
    assert oct(mode(tmp_path / "other.txt")) == oct(0o644)


def test_an_existing_file_keeps_its_mode(tmp_path: Path) -> None:
    path = tmp_path / "rules.fz"
    path.write_text("old")
    for kept in (0o644, 0o600, 0o755):
        path.chmod(kept)
        write_atomic(path, "new")
        assert (oct(mode(path)), path.read_text()) == (oct(kept), "new")


def test_a_symlink_is_followed_and_kept(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    target = tmp_path / "real" / "rules.fz"
    target.write_text("old")
    target.chmod(0o644)
    link = tmp_path / "link.fz"
    link.symlink_to(Path("real") / "rules.fz")
    write_atomic(link, "new")
    assert link.is_symlink() and link.resolve() == target.resolve()
    assert target.read_text() == "new" and oct(mode(target)) == oct(0o644)
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["link.fz", "real", "rules.fz"]


def test_a_dangling_symlink_creates_its_target(tmp_path: Path) -> None:
    link = tmp_path / "out.pt"
    link.symlink_to("made.pt")
    write_atomic(link, b"data")
    assert link.is_symlink() and (tmp_path / "made.pt").read_bytes() == b"data"


def test_parent_folders_are_created(tmp_path: Path) -> None:
    write_atomic(tmp_path / "a" / "b" / "c.txt", "x")
    assert (tmp_path / "a" / "b" / "c.txt").read_text() == "x"


@pytest.mark.parametrize("check", [check_writable, lambda path: write_atomic(path, "x")])
def test_a_directory_is_refused_with_its_name(tmp_path: Path, check) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "out").mkdir()
    with pytest.raises(FuzzcError, match=r"out: cannot write: it is a directory"):
        check(tmp_path / "out")
    assert list((tmp_path / "out").iterdir()) == []


@pytest.mark.parametrize("check", [check_writable, lambda path: write_atomic(path, "x")])
def test_a_path_under_a_file_is_refused(tmp_path: Path, check) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "file.txt").write_text("a file")
    with pytest.raises(FuzzcError, match=r"file.txt/sub/out.pt: cannot write: .*file.txt is not"):
        check(tmp_path / "file.txt" / "sub" / "out.pt")
    assert (tmp_path / "file.txt").read_text() == "a file"


def _refusing_folder() -> Path:
    """A folder where creating a file fails even for root (a file system's rules, not modes)."""
    for candidate in (Path("/sys"), Path("/proc")):
        try:
            fd, probe = tempfile.mkstemp(dir=candidate)
        except OSError:
            return candidate
        os.close(fd)
        Path(probe).unlink()
    pytest.skip("no folder here refuses new files to this user")


@pytest.mark.parametrize("check", [check_writable, lambda path: write_atomic(path, "x")])
def test_a_folder_that_refuses_files_is_an_error_naming_the_path(check) -> None:  # type: ignore[no-untyped-def]
    folder = _refusing_folder()
    with pytest.raises(FuzzcError, match=rf"^{folder}/out.pt: cannot write: {folder}"):
        check(folder / "out.pt")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only (0555) folder")
def test_a_read_only_folder_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(FuzzcError, match="Permission denied"):
            check_writable(folder / "out.pt")
        with pytest.raises(FuzzcError, match="Permission denied"):
            write_atomic(folder / "out.pt", "x")
    finally:
        folder.chmod(0o755)


def test_check_writable_leaves_nothing_behind(tmp_path: Path) -> None:
    check_writable(tmp_path / "new" / "out.pt")
    check_writable(tmp_path / "out.pt")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_leaves_the_old_file_and_no_temp_file(tmp_path: Path) -> None:
    path = tmp_path / "out.txt"
    path.write_text("old")

    with pytest.raises(TypeError):
        write_atomic(path, 3.5)  # type: ignore[arg-type]
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]

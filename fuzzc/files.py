"""Reading and writing files safely: what every stage that touches the disk shares.

Every failure to write becomes a one-line `FuzzcError` naming the path, so a command never ends
in a traceback; `check_writable` lets a command find out before it spends minutes on the work.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from fuzzc.errors import FuzzcError


def _target(path: Path) -> Path:
    """The file a write to `path` really changes: a symlink's target, so the link stays."""
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _umask() -> int:
    # The only portable way to read the umask is to set it; put it straight back.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _nearest_existing(directory: Path) -> Path:
    while not directory.exists() and directory != directory.parent:
        directory = directory.parent
    return directory


def _cannot(path: Path, reason: str, hint: str | None = None) -> FuzzcError:
    return FuzzcError(f"{path}: cannot write: {reason}", hint=hint)


def _place(path: Path, target: Path) -> Path:
    """The nearest existing folder the write goes into; errors for a folder or a file in the way."""
    if target.is_dir():
        raise _cannot(path, "it is a directory", hint="name a file inside it")
    directory = _nearest_existing(target.parent)
    if not directory.is_dir():
        raise _cannot(path, f"{directory} is not a directory")
    return directory


def check_writable(path: str | Path) -> None:
    """Raise a one-line FuzzcError unless `write_atomic(path, ...)` can succeed.

    Tried for real (a temporary file created and removed next to the destination): permission
    bits say nothing for root, read-only mounts and /proc-like file systems."""
    path = Path(path)
    directory = _place(path, _target(path))
    try:
        fd, probe = tempfile.mkstemp(dir=directory, prefix=".fuzzc-probe.", suffix=".tmp")
    except OSError as err:
        raise _cannot(path, f"{directory}: {err.strerror or err}") from None
    os.close(fd)
    Path(probe).unlink(missing_ok=True)


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write a file so that a crash never leaves it half-written: temp file, then rename.

    An existing file keeps its mode and a symlink keeps pointing at the (rewritten) target; a new
    file gets the mode the user's umask gives (not mkstemp's 0600). Any OS failure is a
    FuzzcError naming `path`."""
    path = Path(path)
    target = _target(path)
    _place(path, target)
    try:
        mode = stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    except OSError as err:
        raise _cannot(path, err.strerror or str(err)) from None
    tmp: str | None = None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as handle:
            os.fchmod(handle.fileno(), mode)
            handle.write(data.encode() if isinstance(data, str) else data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
        tmp = None
    except OSError as err:
        where = str(err.filename or "")
        if Path(where).name.startswith(f".{target.name}."):  # our temp file: name its folder
            where = str(target.parent)
        reason = err.strerror or str(err)
        raise _cannot(path, f"{where}: {reason}" if where else reason) from None
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)

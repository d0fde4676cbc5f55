"""Atomic file output: a reader never sees a half-written firmware file or image."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from stampgen.errors import StampgenError, UsageError


def read_input(path: str | os.PathLike[str]) -> bytes:
    """An input file's bytes, failing the same way for every command and option.

    A missing file (or a folder) is a bad argument: `FILE: no such file`, exit 2, like click's
    own usage errors; a file that exists but cannot be read (EACCES, EIO) is exit 1.
    """
    p = Path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise missing_file(p) from None
    except IsADirectoryError:
        raise UsageError(f"{p}: is a folder, not a file") from None
    except OSError as exc:
        raise StampgenError(f"{p}: cannot read ({exc.strerror or exc})") from None


def missing_file(path: str | os.PathLike[str]) -> UsageError:
    """The one error for an input file that is not there (exit 2)."""
    return UsageError(f"{Path(path)}: no such file")


def write_atomic(path: str | os.PathLike[str], data: bytes | str) -> Path:
    """Write *data* to *path* via a temporary file in the same folder and an atomic rename."""
    target = Path(path)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    folder = target.parent if str(target.parent) else Path(".")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise StampgenError(f"{folder}: cannot write here ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _final_mode(target))
        os.replace(tmp, target)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise StampgenError(f"{target}: cannot write ({exc.strerror or exc})") from None
    return target


def _final_mode(target: Path) -> int:
    """mkstemp makes 0600 files: keep an existing file's mode, else honour the umask like open()."""
    try:
        return target.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask

"""Atomic file output: a reader never sees a half-written firmware file or image."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from stampgen.errors import StampgenError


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

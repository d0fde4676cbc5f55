"""File output that never destroys what the user named.

- A reader never sees a half-written firmware file or image: regular files are written to a
  temporary file in the same folder and renamed over the target.
- A path that exists and is not a regular file (/dev/null, a FIFO, a terminal) is written in
  place: renaming over it would replace a device node by a plain file (root can do that).
- A symlink is written through: the link stays and its target gets the new content atomically.
- An output that is the same file as an input is refused before anything is written
  (`refuse_same_file`), so `tokenize prog.bs2 -o prog.bs2` cannot overwrite the source.
"""

from __future__ import annotations

import errno
import os
import stat
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import IO, NoReturn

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

PathLike = str | os.PathLike[str]


def write_atomic(path: PathLike, data: bytes | str) -> Path:
    """Write *data* to *path*: atomically for a (new) regular file, in place for a device."""
    target = Path(path)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    real = _real_target(target)
    if real is None:
        _write_in_place(target, payload)
        return target
    tmp = _make_temp(real)
    try:
        with os.fdopen(tmp.fd, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        tmp.commit()
    except OSError as exc:
        tmp.discard()
        raise StampgenError(f"{target}: cannot write ({exc.strerror or exc})") from None
    except BaseException:  # Ctrl-C: no temporary file left behind either
        tmp.discard()
        raise
    return target


def refuse_same_file(outputs: Iterable[tuple[str, PathLike | None]],
                     inputs: Iterable[PathLike | None]) -> None:
    """StampgenError naming both if an output is an input (also through links and hardlinks).

    `outputs` are (what the user called it, e.g. "-o/--output", path); None entries are skipped.
    Paths that do not exist yet cannot be the same file as anything.
    """
    ins = [Path(p) for p in inputs if p is not None and _exists(p)]
    for label, out in outputs:
        if out is None or not _exists(out):
            continue
        for src in ins:
            try:
                same = os.path.samefile(out, src)
            except OSError:
                continue
            if same:
                raise StampgenError(
                    f"{label} {out} is the same file as the input {src}: refusing to overwrite "
                    "it (choose another output)")


def same_path(a: PathLike, b: PathLike) -> bool:
    """Whether two outputs name one file (the same file if it exists, else the same path)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


class AtomicStream:
    """A text output written as it is produced, published under its name only by `commit`.

    Memory stays bounded however long the output grows. Until `commit` the data lives in a
    temporary file beside the target; `keep_partial` moves it to `NAME.partial` instead (an
    interrupted run), so NAME itself is never left half-written. A device or FIFO target is
    written directly (there is nothing to rename over).
    """

    def __init__(self, path: PathLike) -> None:
        self.path = Path(path)
        real = _real_target(self.path)
        self._tmp: _Temp | None = None
        try:
            if real is None:
                self.file: IO[str] = open(  # noqa: SIM115 (closed by commit/keep_partial)
                    _open_in_place(self.path), "w", encoding="utf-8", newline="")
            else:
                self._tmp = _make_temp(real)
                self.file = os.fdopen(self._tmp.fd, "w", encoding="utf-8", newline="")
        except OSError as exc:
            raise StampgenError(f"{self.path}: cannot write ({exc.strerror or exc})") from None

    def commit(self) -> None:
        """Flush, and give the finished output its name."""
        try:
            self.file.flush()
            if self._tmp is not None:
                os.fsync(self.file.fileno())
            self.file.close()
            if self._tmp is not None:
                self._tmp.commit()
        except OSError as exc:
            self._close_quietly()
            if self._tmp is not None:
                self._tmp.discard()
            raise StampgenError(f"{self.path}: cannot write ({exc.strerror or exc})") from None

    def keep_partial(self) -> Path | None:
        """Keep what was written as NAME.partial (NAME untouched); None if nothing could be kept."""
        self._close_quietly()
        if self._tmp is None:
            return None
        partial = self._tmp.final.with_name(self._tmp.final.name + ".partial")
        try:
            self._tmp.commit(partial)
        except OSError:
            self._tmp.discard()
            return None
        return partial

    def _close_quietly(self) -> None:
        try:
            self.file.close()
        except OSError:
            pass


def write_error(path: PathLike, exc: OSError) -> StampgenError:
    """The one-line error for a failed write to *path*."""
    return StampgenError(f"{path}: cannot write ({exc.strerror or exc})")


#: what a failing write to stdout/stderr raises (a file's own errors carry its name)
_OUTPUT_ERRNOS = frozenset(
    getattr(errno, name) for name in ("EPIPE", "ENOSPC", "EIO", "EDQUOT", "EFBIG", "EBADF",
                                      "EAGAIN", "EROFS") if hasattr(errno, name))


def output_failed(exc: OSError) -> NoReturn:
    """stdout or stderr cannot be written (a closed pipe, a full disk, /dev/full): exit 1.

    Silent for a closed pipe (`stampgen ... | head -1`), else one line if stderr still works.
    The failed stream is then pointed at /dev/null, so that the interpreter's final flush does
    not print "Exception ignored ... BrokenPipeError" after us. Any other OSError is raised
    again (an unexpected one keeps its traceback).
    """
    if exc.filename is not None or exc.errno not in _OUTPUT_ERRNOS:
        raise exc
    if exc.errno != errno.EPIPE:
        try:
            sys.stderr.write(f"stampgen: error: cannot write the output "
                             f"({exc.strerror or exc})\n")
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            try:
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, stream.fileno())
                os.close(devnull)
            except (OSError, ValueError, AttributeError):  # not a real file (click's CliRunner)
                pass
    sys.exit(1)


# ---- helpers --------------------------------------------------------------------------------


class _Temp:
    """A mkstemp file beside `final`, renamed onto it (with the mode open() would give)."""

    def __init__(self, fd: int, name: str, final: Path) -> None:
        self.fd, self.name, self.final = fd, name, final

    def commit(self, final: Path | None = None) -> None:
        dest = final or self.final
        os.chmod(self.name, _final_mode(dest))
        os.replace(self.name, dest)

    def discard(self) -> None:
        try:
            os.unlink(self.name)
        except OSError:
            pass


def _make_temp(real: Path) -> _Temp:
    folder = real.parent if str(real.parent) else Path(".")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise StampgenError(f"{folder}: cannot write here ({exc.strerror or exc})") from None
    return _Temp(fd, tmp, real)


def _real_target(target: Path) -> Path | None:
    """Where the atomic rename must land (a symlink's final target), or None: write in place.

    None means the path exists and is not a regular file (a device, FIFO, socket, terminal),
    reached directly or through links; a folder is a StampgenError.
    """
    try:
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise StampgenError(f"{target}: cannot write (a loop of symbolic links)") from None
        st = None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise StampgenError(f"{target}: cannot write (it is a folder; name a file)")
    if st is not None and not stat.S_ISREG(st.st_mode):
        return None
    if target.is_symlink():  # the link stays; its (possibly not yet existing) target is written
        return Path(os.path.realpath(target))
    return target


def _open_in_place(target: Path) -> int:
    """Open an existing non-regular file for writing without creating or truncating anything."""
    return os.open(target, os.O_WRONLY | getattr(os, "O_NOCTTY", 0))


def _write_in_place(target: Path, payload: bytes) -> None:
    try:
        fd = _open_in_place(target)
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
    except OSError as exc:
        raise StampgenError(f"{target}: cannot write ({exc.strerror or exc})") from None


def _exists(path: PathLike) -> bool:
    try:
        os.stat(path)
    except (OSError, ValueError):
        return False
    return True


def _final_mode(target: Path) -> int:
    """mkstemp makes 0600 files: keep an existing file's mode, else honour the umask like open()."""
    try:
        return target.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


__all__ = [
    "AtomicStream", "output_failed", "refuse_same_file", "same_path", "write_atomic", "write_error",
]

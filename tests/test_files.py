"""write_atomic and AtomicStream: whole files or nothing, with the permissions a plain open()
would give; devices, symlinks and inputs named as outputs are never destroyed."""

from __future__ import annotations

import errno
import os
import stat
import threading
from pathlib import Path

import pytest

from stampgen.errors import StampgenError
from stampgen.files import (
    AtomicStream,
    output_failed,
    refuse_same_file,
    same_path,
    write_atomic,
)


def test_new_file_gets_umask_mode(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        out = write_atomic(tmp_path / "a.bs2", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o644
    assert out.read_text() == "x"


def test_existing_mode_kept_and_no_temp_left(tmp_path: Path) -> None:
    target = tmp_path / "b.bin"
    target.write_bytes(b"old")
    target.chmod(0o600)
    write_atomic(target, b"new")
    assert target.read_bytes() == b"new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o600
    assert [p.name for p in tmp_path.iterdir()] == ["b.bin"]


def test_unwritable_folder_is_an_expected_error(tmp_path: Path) -> None:
    blocker = tmp_path / "plain-file"  # a folder that cannot exist, even for root
    blocker.write_text("")
    with pytest.raises(StampgenError, match="cannot write here"):
        write_atomic(blocker / "c.bs2", "x")


def test_target_is_a_folder_keeps_nothing_half_written(tmp_path: Path) -> None:
    (tmp_path / "d").mkdir()
    with pytest.raises(StampgenError, match="cannot write"):
        write_atomic(tmp_path / "d", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


# ---- what the user named is never destroyed (issue 9, section 2) ----------------------------
# Devices are exercised with a FIFO and a pseudo-terminal only: a regression must never be able
# to replace a real device node such as /dev/null (the tests run as root).


def read_fifo_in_thread(fifo: Path) -> tuple[threading.Thread, list[bytes]]:
    """A reader for *fifo* (a FIFO's writer waits for one); its data lands in the list."""
    got: list[bytes] = []

    def reader() -> None:
        with open(fifo, "rb") as fh:
            got.append(fh.read())

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    return t, got


def test_fifo_is_written_in_place_not_renamed_over(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    t, got = read_fifo_in_thread(fifo)
    write_atomic(fifo, b"\x01\x02image")
    t.join(timeout=60)
    assert got == [b"\x01\x02image"]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]  # no temporary left


def test_terminal_device_is_written_in_place(tmp_path: Path) -> None:
    master, slave = os.openpty()
    try:
        name = os.ttyname(slave)
        before = os.stat(name)
        write_atomic(name, b"abc")  # no newline: the line discipline would make it CR LF
        assert os.read(master, 100) == b"abc"
        after = os.stat(name)
        assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev
    finally:
        os.close(master)
        os.close(slave)


def test_symlink_stays_and_its_target_gets_the_content(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    target = tmp_path / "real" / "image.bin"
    target.write_bytes(b"old")
    target.chmod(0o640)
    link = tmp_path / "link.bin"
    link.symlink_to(Path("real") / "image.bin")  # relative, as `ln -s` makes them
    write_atomic(link, b"new")
    assert link.is_symlink() and os.readlink(link) == str(Path("real") / "image.bin")
    assert target.read_bytes() == b"new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert sorted(p.name for p in (tmp_path / "real").iterdir()) == ["image.bin"]


def test_dangling_symlink_creates_its_target(tmp_path: Path) -> None:
    link = tmp_path / "out.csv"
    link.symlink_to(tmp_path / "made.csv")
    write_atomic(link, "a,b\n")
    assert link.is_symlink() and (tmp_path / "made.csv").read_text() == "a,b\n"


def test_symlink_loop_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    with pytest.raises(StampgenError, match="loop of symbolic links"):
        write_atomic(tmp_path / "a", "x")
    assert (tmp_path / "a").is_symlink() and (tmp_path / "b").is_symlink()


def test_same_file_refused_through_links_and_hardlinks(tmp_path: Path) -> None:
    src = tmp_path / "prog.bs2"
    src.write_text("source")
    (tmp_path / "soft.bin").symlink_to(src)
    os.link(src, tmp_path / "hard.bin")
    for out in (src, tmp_path / "soft.bin", tmp_path / "hard.bin", tmp_path / "." / "prog.bs2"):
        with pytest.raises(StampgenError) as err:
            refuse_same_file([("-o/--output", out), ("--packets", None)], [None, src])
        assert str(out) in err.value.message and str(src) in err.value.message
        assert "\n" not in err.value.message
    other = tmp_path / "other.bin"
    refuse_same_file([("-o", other)], [src])  # not there yet: cannot be the input
    other.write_text("x")
    refuse_same_file([("-o", other)], [src, tmp_path / "missing.bs2"])
    assert src.read_text() == "source"


def test_same_path_of_two_outputs(tmp_path: Path) -> None:
    assert same_path(tmp_path / "x.bin", tmp_path / "." / "x.bin")  # neither exists
    assert not same_path(tmp_path / "x.bin", tmp_path / "y.bin")


def test_stream_is_published_only_on_commit(tmp_path: Path) -> None:
    out = tmp_path / "trace.csv"
    out.write_text("previous run\n")
    out.chmod(0o604)
    s = AtomicStream(out)
    s.file.write("t_us,pin\n" * 1000)
    s.file.flush()
    assert out.read_text() == "previous run\n"  # readers still see the old, complete file
    s.commit()
    assert out.read_text() == "t_us,pin\n" * 1000
    assert stat.S_IMODE(out.stat().st_mode) == 0o604
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace.csv"]


def test_stream_kept_as_partial_leaves_the_name_alone(tmp_path: Path) -> None:
    out = tmp_path / "trace.csv"
    out.write_text("previous run\n")
    s = AtomicStream(out)
    s.file.write("t_us\n1\n")
    kept = s.keep_partial()
    assert kept == tmp_path / "trace.csv.partial"
    assert kept.read_text() == "t_us\n1\n" and out.read_text() == "previous run\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace.csv", "trace.csv.partial"]


def test_stream_into_a_fifo_and_through_a_symlink(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    t, got = read_fifo_in_thread(fifo)
    s = AtomicStream(fifo)
    s.file.write("row\n")
    s.commit()
    t.join(timeout=60)
    assert got == [b"row\n"] and stat.S_ISFIFO(os.lstat(fifo).st_mode)
    target = tmp_path / "t.csv"
    (tmp_path / "l.csv").symlink_to(target)
    s = AtomicStream(tmp_path / "l.csv")
    s.file.write("x\n")
    s.commit()
    assert (tmp_path / "l.csv").is_symlink() and target.read_text() == "x\n"


def test_output_failed_passes_on_other_errors() -> None:
    # only a failing write to stdout/stderr becomes one line; a file's error (it carries the
    # name) or a network error is not an output failure and keeps its traceback
    for exc in (ConnectionResetError(errno.ECONNRESET, "Connection reset by peer"),
                FileNotFoundError(errno.ENOENT, "No such file or directory", "x.bin")):
        with pytest.raises(type(exc)):
            output_failed(exc)
    with pytest.raises(SystemExit) as stop:
        output_failed(BrokenPipeError(errno.EPIPE, "Broken pipe"))
    assert stop.value.code == 1

"""Smaller bridge defects found with real clients (issue 9, section 7): the pty's line
settings, `--link` onto an existing path, and stampbc's identify-only session."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from stampgen.bridge import protocol, servers
from stampgen.bridge.testing import MemLink
from stampgen.bridge.virtual import BOOT_WINDOW_PTY_S, SIGNOFF_IDLE_S, State, VirtualStamp

CLI = [sys.executable, "-c", "from stampgen.cli import main; main()"]
WALL = float(os.environ.get("STAMPGEN_TEST_WALL_S", "30"))
needs_pty = pytest.mark.skipif(os.name != "posix", reason="pseudo-terminals are POSIX only")


@contextmanager
def pty_server(stamp: VirtualStamp) -> Iterator[str]:
    """serve_pty in a thread; yields the slave's path."""
    paths: list[str] = []
    done = threading.Event()
    server = threading.Thread(
        target=servers.serve_pty,
        args=(stamp,),
        daemon=True,
        kwargs={"announce": paths.append, "say": lambda text: None, "until": done.is_set},
    )
    server.start()
    try:
        deadline = time.monotonic() + WALL
        while not paths:
            assert time.monotonic() < deadline and server.is_alive(), "no pty announced"
            time.sleep(0.01)
        yield paths[0]
    finally:
        done.set()
        server.join(WALL)


def read_exactly(fd: int, n: int) -> bytes:
    import select

    got = b""
    deadline = time.monotonic() + WALL
    while len(got) < n and time.monotonic() < deadline:
        if select.select([fd], [], [], 0.05)[0]:
            got += os.read(fd, n - len(got))
    return got


@needs_pty
def test_pty_starts_at_9600_baud_raw() -> None:
    """On main the pty kept Linux's default of 38400 baud."""
    import termios

    stamp = VirtualStamp(runner_factory=lambda image: None)
    with pty_server(stamp) as path:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        try:
            iflag, oflag, cflag, lflag, ispeed, ospeed, _ = termios.tcgetattr(fd)
        finally:
            os.close(fd)
    assert ispeed == ospeed == termios.B9600
    assert cflag & termios.CSIZE == termios.CS8 and not cflag & termios.PARENB
    assert not lflag & (termios.ICANON | termios.ECHO | termios.ISIG)
    assert not oflag & termios.OPOST and not iflag & (termios.ICRNL | termios.IXON)


@needs_pty
def test_stampbc_style_host_that_never_sets_termios() -> None:
    """stampbc opens the device, flushes (the reset on a pty) and talks, with no tcsetattr:
    it gets the BS2's replies, and its identify-only session (no packets, no sign-off) ends
    in the program running once the line has been idle for SIGNOFF_IDLE_S, as a download
    without sign-off does.  On main: echo only (38400 garbles), then download mode forever."""
    import termios

    stamp = VirtualStamp(boot_window_s=BOOT_WINDOW_PTY_S, runner_factory=lambda image: None)
    with pty_server(stamp) as path:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
        try:
            termios.tcflush(fd, termios.TCIFLUSH)
            for byte, reply in ((0x42, 0xBE), (0x53, 0xAD), (0x32, 0xCE), (0x00, 0x10)):
                os.write(fd, bytes([byte]))
                assert read_exactly(fd, 2) == bytes([byte, reply])
            last = time.monotonic()
            assert stamp.state is State.WAIT_PKT
            deadline = last + SIGNOFF_IDLE_S + WALL
            while stamp.state is not State.RUNNING:
                assert time.monotonic() < deadline, stamp.state
                time.sleep(0.05)
            assert time.monotonic() - last >= SIGNOFF_IDLE_S - 0.1
        finally:
            os.close(fd)


@pytest.mark.parametrize("model", [protocol.BS2, protocol.BS2SX], ids=lambda m: m.name)
def test_identify_only_runs_the_program_after_the_same_idle_time(model: protocol.Model) -> None:
    """Identification without packets or sign-off (BS2: waiting for packets; BS2sx: for its
    slot byte) follows the rule of a download without sign-off: idle SIGNOFF_IDLE_S -> run.
    On main both stayed in download mode forever."""
    stamp = VirtualStamp(model, paced=False, runner_factory=lambda image: None)
    link = MemLink(stamp)
    protocol.identify(link, target=model)
    waiting = State.WAIT_PKT if model.slots == 0 else State.WAIT_SLOT
    assert stamp.state is waiting
    link.run_for(SIGNOFF_IDLE_S - 0.1)
    assert stamp.state is waiting
    link.run_for(0.2)
    assert stamp.state is State.RUNNING
    assert stamp.log[-1].endswith(" run")


# ---- --link ----------------------------------------------------------------------------------
def virtual_stamp_run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*CLI, "virtual-stamp", *args], capture_output=True, timeout=WALL
    )


@needs_pty
def test_link_onto_an_existing_file_is_refused(tmp_path: Path) -> None:
    """On main: a FileExistsError traceback."""
    target = tmp_path / "stamp"
    target.write_text("keep me\n")
    result = virtual_stamp_run("--pty", "--link", str(target))
    assert result.returncode == 2
    assert result.stderr.decode() == (
        f"stampgen: error: --link {target}: a file is already there; use --force to replace it\n"
    )
    assert target.read_text() == "keep me\n" and not target.is_symlink()


@needs_pty
@pytest.mark.parametrize("dangling", [False, True], ids=["symlink", "dangling-symlink"])
def test_link_onto_an_existing_symlink_is_refused(tmp_path: Path, dangling: bool) -> None:
    """On main the symlink was silently replaced, and deleted on exit (the run would hang
    here until the timeout)."""
    pointee = tmp_path / "real"
    if not dangling:
        pointee.write_text("x")
    link = tmp_path / "ttyStamp"
    link.symlink_to(pointee)
    result = virtual_stamp_run("--pty", "--link", str(link))
    assert result.returncode == 2
    assert result.stderr.decode() == (
        f"stampgen: error: --link {link}: a symlink is already there; use --force to replace "
        "it\n"
    )
    assert os.readlink(link) == str(pointee)


@needs_pty
def test_link_force_replaces_a_symlink_and_removes_only_its_own(tmp_path: Path) -> None:
    link = tmp_path / "ttyStamp"
    link.symlink_to(tmp_path / "old")
    proc = subprocess.Popen(
        [*CLI, "virtual-stamp", "--pty", "--instant", "--link", str(link), "--force"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert proc.stdout is not None
        announced = proc.stdout.readline().decode().strip()
        assert announced == str(link)
        assert os.readlink(link).startswith("/dev/")
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=WALL)
    assert proc.returncode == 0, err.decode()
    assert not os.path.lexists(link)  # it was ours: removed on exit


def test_link_needs_pty() -> None:
    result = virtual_stamp_run("--rfc2217", "0", "--link", "/tmp/nowhere")
    assert result.returncode == 2 and b"--link PATH needs --pty" in result.stderr

"""`stampgen emulate` on a real pseudo-terminal, as a person runs it (issue 12 section 4).

The process gets a pty as stdin and stdout; the test plays the person at the keyboard.
Waits are on the expected text (generous limits), never on guessed windows.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(os.name != "posix", reason="pseudo-terminals are POSIX only")

CLI = [sys.executable, "-c", "from stampgen.cli import main; main()"]
HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
LIMIT = 30.0  # seconds: generous, only reached when something is broken


def _controlling_terminal() -> None:
    """In the child: the pty on stdin becomes its controlling terminal, so that Ctrl-C there
    is a SIGINT, as in a person's shell."""
    import fcntl
    import termios

    fcntl.ioctl(0, termios.TIOCSCTTY, 0)


def spawn(slave: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*CLI, *args], stdin=slave, stdout=slave, stderr=subprocess.PIPE,
        start_new_session=True, preexec_fn=_controlling_terminal,
    )


@contextmanager
def on_a_terminal(*args: str) -> Iterator[tuple[int, subprocess.Popen]]:
    """`stampgen ARGS` with stdin and stdout on a new pty; yields (master fd, process)."""
    import pty

    master, slave = pty.openpty()
    proc = spawn(slave, *args)
    os.close(slave)
    try:
        yield master, proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        os.close(master)


def read_until(master: int, done: Callable[[bytes], bool], seen: bytes = b"") -> bytes:
    deadline = time.monotonic() + LIMIT
    while not done(seen) and time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                seen += os.read(master, 1024)
            except OSError:  # EIO: the process has closed the terminal
                break
    return seen


KEYS_SRC = HEAD + (
    "x VAR Word\n"
    'DEBUG CLS, "ready", CR\n'
    "DEBUGIN DEC x\n"
    'DEBUG "got ", DEC x * 2, CR, 27, "]2;pwned", 7, 233, CR\n'
    "PAUSE 1000\n"
    'DEBUG CRSRXY, 4, 2, "tick"\n'
    "DO : LOOP\n"  # runs until the person stops it
)


def test_emulate_is_a_debug_terminal(tmp_path: Path) -> None:
    """Keys reach DEBUGIN (Enter is CR), DEBUG is rendered by monitor's screen model (ANSI),
    ESC is shown not obeyed, 233 is cp1252 'e acute', time is real, Ctrl-] stops on a fresh
    line with exit 0."""
    src = tmp_path / "keys.bs2"
    src.write_text(KEYS_SRC)
    with on_a_terminal("emulate", str(src)) as (master, proc):
        seen = read_until(master, lambda s: b"ready\r" in s)
        assert b"\x1b[2J\x1b[Hready\r" in seen, seen  # CLS as ANSI, CR as a new line
        typed_at = time.monotonic()  # the PAUSE below cannot start before the keys come
        os.write(master, b"21\r")  # what typing 2, 1, Enter sends
        seen = read_until(master, lambda s: "\u00e9\r".encode() in s, seen)  # the 2nd line
        assert b"21\r" in seen  # the typed keys, shown as the hardware echo shows them
        tail = seen[seen.index(b"got 42"):]
        # the title-setting escape is visible text: U+241B, then BELL as a beep, then e acute
        assert b"got 42\r" in tail
        assert "\u241b]2;pwned\a\u00e9".encode() in tail, tail
        assert b"\x1b]" not in seen
        seen = read_until(master, lambda s: b"tick" in s, seen)
        assert time.monotonic() - typed_at >= 0.9  # PAUSE 1000 took real time (lower bound)
        assert b"\x1b[3;5Htick" in seen  # CRSRXY 4, 2 -> row 3, column 5
        os.write(master, b"\x1d")  # Ctrl-]
        assert proc.wait(LIMIT) == 0
        seen = read_until(master, lambda s: s.endswith(b"\n"), seen)
        # the prompt on a fresh line below the screen (the tty's ONLCR puts a CR before LF)
        assert seen.endswith(b"tick\x1b[999;1H\r\r\n"), seen[-40:]
        assert proc.stderr is not None
        assert b"stopped with Ctrl-]" in proc.stderr.read()


def test_emulate_stops_on_ctrl_c_and_restores_the_terminal(tmp_path: Path) -> None:
    import termios

    src = tmp_path / "loop.bs2"
    src.write_text(HEAD + 'DEBUG "running", CR\nDO : LOOP\n')
    master, slave = os.openpty()
    before = termios.tcgetattr(slave)
    proc = spawn(slave, "emulate", str(src), "--fast")
    try:
        seen = read_until(master, lambda s: b"running" in s)
        assert b"running" in seen
        os.write(master, b"\x03")  # Ctrl-C: the terminal sends SIGINT
        assert proc.wait(LIMIT) == 130
        assert proc.stderr is not None and b"stampgen: interrupted" in proc.stderr.read()
        assert termios.tcgetattr(slave) == before  # echo and line editing are back
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        os.close(slave)
        os.close(master)


def test_emulate_on_a_terminal_with_input_given_does_not_read_the_keyboard(
    tmp_path: Path,
) -> None:
    """--input is all DEBUGIN gets, as before: the run ends when the program wants more."""
    src = tmp_path / "din.bs2"
    src.write_text(HEAD + 'x VAR Word\nDEBUGIN DEC x\nDEBUG "x=", DEC x, CR\nDEBUGIN DEC x\n')
    with on_a_terminal("emulate", str(src), "--input", r"7\r", "--fast") as (master, proc):
        seen = read_until(master, lambda s: b"x=7" in s)
        assert proc.wait(LIMIT) == 0, seen
        assert proc.stderr is not None and b"waits for more DEBUGIN" in proc.stderr.read()

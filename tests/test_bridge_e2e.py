"""End to end, in separate processes: `virtual-stamp --pty` / `--rfc2217`, `flash`, `monitor`.

Every subprocess has a timeout and is killed in a finally block.  Nothing waits for a guessed
time: monitoring stops on the last text expected (`--until`), servers are waited on through
their log, and each wall limit (conftest.wall) is only where a test gives up.
"""

from __future__ import annotations

import os
import queue
import select
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from conftest import wall

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
CLI = [sys.executable, "-c", "from stampgen.cli import main; main()"]
FAST = ["--no-progress"]  # default timeouts and 3 identification rounds: robust under load
LIMIT = ["--duration", f"{wall(60):g}"]  # monitoring gives up here (exit 50 with --until)
DEBUG_20_END = "bA = 0\r"  # the last line debug_20.bs2 prints
needs_pty = pytest.mark.skipif(os.name != "posix", reason="pseudo-terminals are POSIX only")


def stampgen(*args: str, timeout: float = 90, stdin: bytes = b"") -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], input=stdin, capture_output=True, timeout=wall(timeout))


class Served:
    """A running `stampgen virtual-stamp`: its port, and its stderr log as it comes."""

    def __init__(self, proc: subprocess.Popen, port: str, log: list[str]) -> None:
        self.proc, self.port, self.log = proc, port, log

    def wait_for_log(self, needle: str, count: int = 1, timeout: float = 30) -> None:
        """Block until `needle` is in `count` log lines (a reset, a run): no guessed sleeps."""
        deadline = time.monotonic() + wall(timeout)
        while sum(needle in line for line in self.log) < count:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise AssertionError(f"no {needle!r} x{count} in the log: {self.log}")
            time.sleep(0.02)


@contextmanager
def virtual_stamp(*args: str) -> Iterator[tuple[str, Served]]:
    """Start `stampgen virtual-stamp ARGS`; yield (the port it prints, the server)."""
    proc = subprocess.Popen(
        [*CLI, "virtual-stamp", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        assert proc.stdout is not None and proc.stderr is not None
        lines: queue.Queue[bytes] = queue.Queue()
        log: list[str] = []
        # Threads, not select(): select() does not take pipes on Windows.  Draining stderr
        # also keeps a chatty server from blocking on a full pipe.
        threading.Thread(target=lambda: lines.put(proc.stdout.readline()), daemon=True).start()
        threading.Thread(
            target=lambda: log.extend(line.decode(errors="replace") for line in proc.stderr),
            daemon=True,
        ).start()
        try:
            port = lines.get(timeout=wall(30)).decode().strip()
        except queue.Empty:
            raise AssertionError(f"virtual-stamp printed no port within {wall(30):g} s") from None
        assert port, log
        if port.startswith("rfc2217://"):
            # pyserial's RFC 2217 client gives the server 3 s to negotiate at open, too short
            # for a server starved on a loaded machine (seen: "Remote does not accept parameter
            # change"); its timeout option only matters when the answer is late.
            port += f"?timeout={wall(30):g}"
        yield port, Served(proc, port, log)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=wall(10))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=wall(10))


def text(result: subprocess.CompletedProcess) -> str:
    return result.stdout.decode("latin-1")


@needs_pty
def test_pty_flash_then_monitor_reads_debug_output() -> None:
    pytest.importorskip("stampgen.vm.machine")
    with virtual_stamp("--pty", "--instant") as (port, _):
        flashed = stampgen("flash", str(CORPUS / "debug_20.bs2"), "--port", port, *FAST)
        assert flashed.returncode == 0, flashed.stderr.decode()
        assert b"every packet acknowledged" in flashed.stderr
        # Opening the pty flushes it: the virtual Stamp resets and, after its boot window (1 s on
        # a pty, where BREAK is invisible), runs the program from EEPROM.
        shown = stampgen("monitor", "--port", port, "--until", DEBUG_20_END, *LIMIT)
        assert shown.returncode == 0, shown.stderr.decode()
        assert text(shown) == "Value: 0\nbA = 0\n"


DEBUGIN_SRC = """' {$STAMP BS2}
' {$PBASIC 2.5}
x VAR Word
DEBUGIN DEC x
DEBUG "got ", DEC x * 2, CR
END
"""


@needs_pty
def test_pty_paced_flash_with_monitor_and_debugin(tmp_path: Path) -> None:
    """Paced Stamp; the keys piped into `flash --monitor` reach DEBUGIN (21 * 2 = 42)."""
    pytest.importorskip("stampgen.vm.machine")
    src = tmp_path / "din.bs2"
    src.write_text(DEBUGIN_SRC)
    with virtual_stamp("--pty") as (port, _):
        result = stampgen(
            "flash",
            str(src),
            "--port",
            port,
            "--monitor",
            "--until",
            "got 42\r",
            *LIMIT,
            *FAST,
            stdin=b"21\r",
        )
        assert result.returncode == 0, result.stderr.decode()
        assert b"sign-off byte 0x00 was not echoed" not in result.stderr  # not late either
        assert text(result) == "21\ngot 42\n"  # the hardware echo of "21" CR, then the answer
        hidden = stampgen(
            "flash",
            str(src),
            "--port",
            port,
            "--monitor",
            "--until",
            "got 42\r",
            *LIMIT,
            "--no-echo",
            *FAST,
            stdin=b"21\r",
        )
        assert text(hidden) == "got 42\n"


@needs_pty
@pytest.mark.parametrize(
    ("fault", "code", "message"),
    [
        ("noecho", 20, b"nothing echoed"),
        ("noreply", 21, b"does not answer"),
        ("model=BS2e", 23, b"is a BS2e firmware 1.0"),
        ("nak1", 31, b"NAK 0x01"),
        ("nak2@2", 32, b"NAK 0x02"),
        ("noack", 34, b"not acknowledged"),
        ("close@2", 13, b"vanished while in use"),
    ],
)
def test_pty_faults(fault: str, code: int, message: bytes) -> None:
    with virtual_stamp("--pty", "--instant", "--fault", fault) as (port, _):
        # Short timeouts only where the outcome is the timeout itself and cannot depend on load:
        # with noecho nothing ever comes back.  noreply needs each echo within the timeout
        # (a late echo reads as "nothing echoed") and noack the whole packet's echo, so those
        # keep timeouts that a busy 2-core CI machine meets.
        short = {
            "noecho": ["--retries", "1", "--id-timeout", "0.05"],
            "noreply": ["--retries", "1", "--id-timeout", f"{wall(0.4):g}"],
        }.get(fault, [])
        result = stampgen("flash", str(CORPUS / "boebot_maneuvers.json"), "--port", port, *short)
        assert result.returncode == code, result.stderr.decode()
        lines = result.stderr.strip().splitlines()
        assert [x for x in lines if x.startswith(b"stampgen: error: ")] == [lines[-1]]
        assert message in lines[-1]


@needs_pty
def test_pty_garbage_after_reset_still_flashes(tmp_path: Path) -> None:
    link = str(tmp_path / "stamp")  # --link: a stable name for the pty
    with virtual_stamp("--pty", "--instant", "--fault", "garbage=5", "--link", link) as (port, _):
        assert port == link and os.path.realpath(link).startswith("/dev/")
        result = stampgen("flash", str(CORPUS / "boebot_maneuvers.json"), "--port", port, *FAST)
        assert result.returncode == 0, result.stderr.decode()


def test_rfc2217_flash_monitor_and_identify() -> None:
    pytest.importorskip("stampgen.vm.machine")
    with virtual_stamp("--rfc2217", "0", "--instant") as (url, _):
        assert url.startswith("rfc2217://127.0.0.1:")
        flashed = stampgen(
            "flash",
            str(CORPUS / "debug_20.bs2"),
            "--port",
            url,
            "--monitor",
            "--until",
            DEBUG_20_END,
            *LIMIT,
            *FAST,
        )
        assert flashed.returncode == 0, flashed.stderr.decode()
        assert text(flashed) == "Value: 0\nbA = 0\n"
        # A later client: DTR is carried, so --reset restarts the stored program.
        shown = stampgen("monitor", "--port", url, "--reset", "--until", DEBUG_20_END, *LIMIT)
        assert text(shown) == "Value: 0\nbA = 0\n"
        ident = stampgen("identify", "--port", url)
        assert ident.returncode == 0 and text(ident).startswith("BS2 firmware 1.0")


def test_rfc2217_nak_fault() -> None:
    with virtual_stamp("--rfc2217", "0", "--instant", "--fault", "nak2@1") as (url, _):
        result = stampgen("flash", str(CORPUS / "debug_20.json"), "--port", url, *FAST)
        assert result.returncode == 32 and b"EEPROM write error" in result.stderr


@needs_pty
def test_monitor_reports_a_vanished_port() -> None:
    with virtual_stamp("--pty", "--instant") as (port, server):
        monitor = subprocess.Popen(
            [*CLI, "monitor", "--port", port, *LIMIT],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        try:
            # Opening the pty flushes it: the server logs a reset once the monitor has the port.
            server.wait_for_log(" reset")
            server.proc.terminate()  # the "USB cable" is pulled
            _, err = monitor.communicate(timeout=wall(30))
        finally:
            if monitor.poll() is None:
                monitor.kill()
                monitor.wait(wall(10))
        assert monitor.returncode == 13, err.decode()
        assert err.decode().strip().endswith(")") and "vanished while in use" in err.decode()


def test_rfc2217_port_closing_mid_download() -> None:
    with virtual_stamp("--rfc2217", "0", "--instant", "--fault", "close@2") as (url, _):
        result = stampgen("flash", str(CORPUS / "boebot_maneuvers.json"), "--port", url, *FAST)
        assert result.returncode == 13 and b"vanished while in use" in result.stderr


@contextmanager
def monitor_on_a_terminal(*args: str) -> Iterator[tuple[int, subprocess.Popen]]:
    """`stampgen monitor ARGS` with stdin and stdout on a pseudo-terminal, as for a user;
    yields (the terminal's master fd, the process), always killed and closed."""
    import pty

    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [*CLI, "monitor", *args], stdin=slave, stdout=slave, stderr=subprocess.PIPE
    )
    os.close(slave)
    try:
        yield master, proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(wall(10))
        os.close(master)


def read_until(master: int, done: Callable[[bytes], bool], timeout: float = 30) -> bytes:
    """What the terminal shows, read until `done(seen)` or the (scaled) timeout."""
    seen = b""
    deadline = time.monotonic() + wall(timeout)
    while not done(seen) and time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            seen += os.read(master, 1024)
    return seen


@needs_pty
def test_monitor_on_a_terminal_renders_ansi_and_quits_on_ctrl_bracket() -> None:
    """Keys raw, control codes as ANSI, Ctrl-] quits."""
    pytest.importorskip("stampgen.vm.machine")
    url = f"bs2sim://?instant&image={CORPUS / 'debug_20.json'}"
    with monitor_on_a_terminal("--port", url) as (master, proc):
        seen = read_until(master, lambda seen: b"bA = 0" in seen)
        # CR is rendered as CR LF (the terminal's own output processing may add another CR).
        assert b"Value: 0\r" in seen and b"\nbA = 0" in seen, seen
        os.write(master, b"\x1d")  # Ctrl-]
        assert proc.wait(timeout=wall(30)) == 0


KEY_CODE_SRC = """' {$STAMP BS2}
' {$PBASIC 2.5}
key VAR Byte
DEBUG "ready", CR
DEBUGIN key
DEBUG "key ", DEC key, CR
END
"""


@needs_pty
def test_monitor_on_a_terminal_sends_enter_as_cr(tmp_path: Path) -> None:
    """The Debug Terminal sends CR (13) for Enter; a tty's ICRNL must not turn it into LF (10)."""
    pytest.importorskip("stampgen.vm.machine")
    src = tmp_path / "key.bs2"
    src.write_text(KEY_CODE_SRC)
    url = f"bs2sim://?instant&image={src}"
    with monitor_on_a_terminal("--port", url, "--no-echo") as (master, proc):
        read_until(master, lambda seen: b"ready" in seen)
        os.write(master, b"\r")  # what the Enter key sends to a terminal
        seen = read_until(master, lambda seen: b"key " in seen and seen.endswith(b"\n"))
        assert b"key 13" in seen, seen
        os.write(master, b"\x1d")  # Ctrl-]
        assert proc.wait(timeout=wall(30)) == 0


def _monitor_until(port: str, stdin: bytes, needle: bytes, timeout: float | None = None) -> bytes:
    """`stampgen monitor --port PORT` with `stdin` piped in; its stdout up to `needle`
    (waited for, not a guessed window), then the monitor is stopped."""
    proc = subprocess.Popen(
        [*CLI, "monitor", "--port", port], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    seen = bytearray()
    try:
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdin.write(stdin)
        proc.stdin.close()  # `echo 42 |`: all of it at once, then EOF
        chunks: queue.Queue[bytes] = queue.Queue()
        threading.Thread(
            target=lambda: [chunks.put(c) for c in iter(lambda: proc.stdout.read1(64), b"")],
            daemon=True,
        ).start()
        deadline = time.monotonic() + (wall(30) if timeout is None else timeout)
        while needle not in seen and time.monotonic() < deadline:
            try:
                seen += chunks.get(timeout=0.2)
            except queue.Empty:
                if proc.poll() is not None:
                    break
        return bytes(seen)
    finally:
        proc.kill()
        proc.wait(5)


@pytest.mark.parametrize("where", ["bs2sim", "pty"])
def test_echo_42_into_monitor_reaches_debugin_whole(where: str, tmp_path: Path) -> None:
    """Issue 9 section 7: the README's `echo 42 | stampgen monitor` gave the program "2":
    opening the port resets the Stamp, and a byte inside its boot window was taken for a
    downloader's and eaten.  The monitor holds piped input until the program runs."""
    pytest.importorskip("stampgen.vm.machine")
    if where == "pty" and os.name != "posix":
        pytest.skip("pseudo-terminals are POSIX only")
    src = tmp_path / "din.bs2"
    src.write_text(DEBUGIN_SRC)
    if where == "bs2sim":
        seen = _monitor_until(f"bs2sim://?instant&image={src}", b"42\n", b"got ")
    else:
        with virtual_stamp("--pty", "--instant", "--image", str(src)) as (port, _):
            seen = _monitor_until(port, b"42\n", b"got ")
    # the hardware echo of "42" LF, then the program's answer
    assert seen.startswith(b"42\ngot 84"), seen


TITLE_SRC = """' {$STAMP BS2}
' {$PBASIC 2.5}
DEBUG "x", 27, "]2;pwned", 7, 27, "[31m", "y"
END
"""


@needs_pty
def test_monitor_on_a_terminal_shows_escapes_and_quits_on_a_fresh_line(tmp_path: Path) -> None:
    """Issue 9 section 3: a program's ESC "]2;..." BEL would retitle the user's terminal and
    ESC "[31m" recolour it; the monitor shows them (U+241B) and ends on a fresh line."""
    pytest.importorskip("stampgen.vm.machine")
    src = tmp_path / "title.bs2"
    src.write_text(TITLE_SRC)
    url = f"bs2sim://?instant&image={src}"
    with monitor_on_a_terminal("--port", url) as (master, proc):
        seen = read_until(master, lambda seen: seen.endswith(b"y"))
        assert "x\u241b]2;pwned\a\u241b[31my".encode() in seen, seen
        assert b"\x1b]" not in seen and b"\x1b[31m" not in seen
        os.write(master, b"\x1d")  # Ctrl-]
        assert proc.wait(timeout=wall(30)) == 0
        seen += read_until(master, lambda rest: (seen + rest).endswith(b"\n"))
        assert seen.endswith(b"y\r\r\n"), seen  # CR LF, the tty's ONLCR adds a CR

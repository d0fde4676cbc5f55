"""The RFC 2217 virtual Stamp as a network service whose input is hostile (issue 9, section 1).

Expected replies are hand-built from RFC 2217: a server answers command C with C + 100 and the
value now in force, inside IAC SB 44 ... IAC SE.  The virtual BS2 runs at 9600 8N1, so a
query or a malformed SET-BAUDRATE is answered with 9600 = 0x00002580, SET-DATASIZE with 8,
SET-PARITY with 1 (NONE), SET-STOPSIZE with 1 (one stop bit).
"""

from __future__ import annotations

import errno
import os
import queue
import random
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import serial

from stampgen.bridge import errors, servers, telnet
from stampgen.bridge.telnet import (
    COM_PORT,
    DO,
    DONT,
    IAC,
    SB,
    SE,
    WILL,
    ComPortServer,
    Data,
    Malformed,
    Negotiation,
    Subnegotiation,
    TelnetParser,
)
from stampgen.bridge.transport import SerialLink, open_error, register_url_handlers
from stampgen.cli_errors import exit_code

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
CLI = [sys.executable, "-c", "from stampgen.cli import main; main()"]
#: Generous wall limit for anything a busy machine may slow down (raise it with the env var).
WALL = float(os.environ.get("STAMPGEN_TEST_WALL_S", "30"))


def sb(*payload: int) -> bytes:
    return bytes([IAC, SB, COM_PORT, *payload, IAC, SE])


# ---- the parser, alone ---------------------------------------------------------------------------
def test_parser_events_and_any_split_gives_the_same_events() -> None:
    stream = (
        b"ab" + bytes([IAC, IAC]) + b"c"  # an escaped 0xFF is data
        + bytes([IAC, WILL, COM_PORT])
        + sb(1, 0, 0, 0x25, 0x80)
        + sb(0, 0x41, IAC, IAC, 0x42)  # IAC IAC inside SB is one 0xFF
        + bytes([IAC, SE])  # no SB open
        + bytes([IAC, 0x07])  # not a telnet command
        + bytes([IAC, 241])  # NOP: valid, dropped silently
        + bytes([IAC, SB, COM_PORT, 5, IAC, DO, 3])  # IAC DO inside SB ends it
        + b"z"
    )
    expected = [
        Data(b"ab\xffc"),
        Negotiation(WILL, COM_PORT),
        Subnegotiation(COM_PORT, bytes([1, 0, 0, 0x25, 0x80])),
        Subnegotiation(COM_PORT, bytes([0, 0x41, 0xFF, 0x42])),
        Malformed("IAC SE without IAC SB: dropped"),
        Malformed("IAC 0x07 is not a telnet command: dropped"),
        Malformed("IAC DO inside a subnegotiation: the subnegotiation is dropped"),
        Negotiation(DO, 3),
        Data(b"z"),
    ]
    assert TelnetParser().feed(stream) == expected
    for cut in range(1, len(stream)):
        parser = TelnetParser()
        events = parser.feed(stream[:cut]) + parser.feed(stream[cut:])
        merged: list[object] = []
        for event in events:  # a cut inside data splits one Data event in two
            if merged and isinstance(event, Data) and isinstance(merged[-1], Data):
                merged[-1] = Data(merged[-1].data + event.data)
            else:
                merged.append(event)
        assert merged == expected, cut


def test_an_unterminated_subnegotiation_is_bounded_and_reported_once() -> None:
    parser = TelnetParser(max_subneg=256)
    events = parser.feed(bytes([IAC, SB, COM_PORT]))
    for _ in range(1024):  # 4 MiB, never terminated
        events += parser.feed(bytes(4096))
    assert events == [Malformed("subnegotiation longer than 256 bytes: dropped")]
    # It is skipped up to its IAC SE; what follows is parsed normally.
    assert parser.feed(bytes([IAC, SE]) + sb(7) + b"x") == [
        Subnegotiation(COM_PORT, b"\x07"),
        Data(b"x"),
    ]
    exactly = TelnetParser(max_subneg=4).feed(bytes([IAC, SB, 44, 1, 2, 3, IAC, SE]))
    assert exactly == [Subnegotiation(44, b"\x01\x02\x03")]  # 4 bytes with the option: kept


# ---- one session on a real bs2sim port ---------------------------------------------------------
@pytest.fixture
def session() -> Iterator[ComPortServer]:
    register_url_handlers()
    port = serial.serial_for_url("bs2sim://?instant", do_not_open=True, timeout=0)
    port.dtr = False
    port.open()
    try:
        yield ComPortServer(port)
    finally:
        port.close()


#: The issue's list (each killed the server on main) plus other malformed messages, with the
#: answer RFC 2217 calls for, or b"" when the message is dropped.
MALFORMED = [
    ("SET-BAUDRATE no value", sb(1), sb(101, 0, 0, 0x25, 0x80)),
    ("SET-BAUDRATE 3 bytes", sb(1, 0, 0x25, 0x80), sb(101, 0, 0, 0x25, 0x80)),
    ("SET-BAUDRATE 5 bytes", sb(1, 0, 0, 0x25, 0x80, 1), sb(101, 0, 0, 0x25, 0x80)),
    ("SET-DATASIZE no value", sb(2), sb(102, 8)),
    ("SET-DATASIZE 9", sb(2, 9), sb(102, 8)),
    ("SET-PARITY no value", sb(3), sb(103, 1)),
    ("SET-PARITY 9", sb(3, 9), sb(103, 1)),
    ("SET-STOPSIZE no value", sb(4), sb(104, 1)),
    ("SET-STOPSIZE 9", sb(4, 9), sb(104, 1)),
    ("SET-CONTROL no value", sb(5), b""),
    ("SET-CONTROL 200", sb(5, 200), b""),
    ("SET-LINESTATE-MASK no value", sb(10), sb(110, 0)),
    ("SET-MODEMSTATE-MASK no value", sb(11), sb(111, IAC, IAC)),  # mask 255, escaped
    ("PURGE-DATA 7", sb(12, 7), b""),
    ("PURGE-DATA no value", sb(12), b""),
    ("unknown command 99", sb(99, 1), b""),
    ("server-side code 101 from a client", sb(101, 0, 0, 0, 0), b""),
    ("no command", bytes([IAC, SB, COM_PORT, IAC, SE]), b""),
    ("no option", bytes([IAC, SB, IAC, SE]), b""),
    ("option not negotiated", bytes([IAC, SB, 24, 1, IAC, SE]), b""),
    ("bare IAC SE", bytes([IAC, SE]), b""),
    ("IAC + non-command", bytes([IAC, 0x10]), b""),
]


@pytest.mark.parametrize(("what", "message", "answer"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_each_malformed_message_is_answered_or_dropped_with_one_problem(
    session: ComPortServer, what: str, message: bytes, answer: bytes
) -> None:
    assert session.receive(message) == answer
    assert len(session.problems) == 1, session.problems
    # The session still works: a well-formed query gets its answer.
    session.problems.clear()
    assert session.receive(sb(1, 0, 0, 0, 0)) == sb(101, 0, 0, 0x25, 0x80)
    assert session.problems == []


def test_well_formed_commands_are_applied_and_answered(session: ComPortServer) -> None:
    port = session.port
    assert session.receive(sb(1, 0, 0, 0x4B, 0x00)) == sb(101, 0, 0, 0x4B, 0x00)  # 19200
    assert port.baudrate == 19200 and port.stamp.host_baud == 19200
    # 255 baud: the 0xFF value byte is doubled in the answer (RFC 854 data transparency).
    assert session.receive(sb(1, 0, 0, 0, IAC, IAC)) == sb(101, 0, 0, 0, IAC, IAC)
    assert session.receive(sb(3, 3)) == sb(103, 3) and port.parity == "E"
    assert session.receive(sb(4, 3)) == sb(104, 3) and port.stopbits == 1.5
    assert session.receive(sb(5, 8)) == sb(105, 8) and port.dtr is True
    assert session.receive(sb(5, 7)) == sb(105, 8)  # query DTR
    assert session.receive(sb(5, 2)) == sb(105, 1)  # XON/XOFF refused: no flow control
    assert session.receive(sb(0)) == sb(100, *telnet.SIGNATURE)
    assert session.problems == []


def test_negotiation_answers_once_and_never_loops(session: ComPortServer) -> None:
    # The client's WILL COM-PORT-OPTION is accepted once; with it agreed, the server tells the
    # modem lines at once: RTS is on (pyserial's default), DSR follows it (the board's
    # DSR-RTS loopback): DSR 0x20, nothing else.
    assert session.receive(bytes([IAC, WILL, COM_PORT])) == bytes([IAC, DO, COM_PORT]) + sb(
        107, 0x20
    )
    assert session.receive(bytes([IAC, WILL, COM_PORT])) == b""
    assert session.receive(bytes([IAC, WILL, 31])) == bytes([IAC, DONT, 31])  # NAWS: no
    # RTS off: DSR drops (state 0x00 + delta-DSR 0x02), told before the answer, so a client
    # that reads DSR right after its RTS answer sees the new level; RTS on: 0x20 + 0x02.
    assert session.receive(sb(5, 12)) == sb(107, 0x02) + sb(105, 12)
    assert session.receive(sb(5, 11)) == sb(107, 0x22) + sb(105, 11)
    assert session.receive(sb(5, 11)) == sb(105, 11)  # no change, no notification


def test_session_survives_seeded_hostile_streams(session: ComPortServer) -> None:
    """1,500 hostile inputs through one session: no exception, every problem one line."""
    rng = random.Random(9)
    for _ in range(1500):
        session.receive(hostile(rng))
        assert all("\n" not in line for line in session.problems)
        session.problems.clear()
    # Whatever state the garbage left, a closed SB plus a fresh query gets its answer.
    tail = session.receive(bytes([IAC, SE, IAC, SE]) + sb(1, 0, 0, 0, 0))
    baud = int(session.port.baudrate).to_bytes(4, "big")
    assert tail.endswith(telnet.subnegotiation(101, baud))


# ---- live servers -----------------------------------------------------------------------------
class Served:
    """A running `stampgen virtual-stamp`: its URL, and its stderr lines as they come."""

    def __init__(self, proc: subprocess.Popen, url: str, log: list[str]) -> None:
        self.proc, self.url, self.log = proc, url, log
        host, _, number = url.split("?")[0].removeprefix("rfc2217://").rpartition(":")
        self.address = (host.strip("[]"), int(number))

    def count(self, *needles: str) -> int:
        return sum(any(n in line for n in needles) for line in list(self.log))

    def wait_for(self, *needles: str, count: int = 1, timeout: float = WALL) -> None:
        deadline = time.monotonic() + timeout
        while self.count(*needles) < count:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise AssertionError(f"no {needles!r} x{count} in the log: {self.log[-20:]}")
            time.sleep(0.02)


@contextmanager
def virtual_stamp(*args: str) -> Iterator[Served]:
    proc = subprocess.Popen(
        [*CLI, "virtual-stamp", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        assert proc.stdout is not None and proc.stderr is not None
        lines: queue.Queue[bytes] = queue.Queue()
        log: list[str] = []
        threading.Thread(target=lambda: lines.put(proc.stdout.readline()), daemon=True).start()
        threading.Thread(
            target=lambda: log.extend(line.decode(errors="replace") for line in proc.stderr),
            daemon=True,
        ).start()
        try:
            url = lines.get(timeout=WALL).decode().strip()
        except queue.Empty:
            raise AssertionError("virtual-stamp printed no URL") from None
        assert url.startswith("rfc2217://"), log
        # pyserial's RFC 2217 client gives the server 3 s to negotiate at open: too short for a
        # server starved on a loaded machine (tests/test_bridge_e2e.py does the same)
        yield Served(proc, f"{url}?timeout={WALL:g}", log)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def stampgen(*args: str, timeout: float = 4 * WALL) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, timeout=timeout)


def flash_and_read_debug(url: str) -> None:
    """A real flash through our flasher, then the program's DEBUG output read back through our
    transport: a DTR pulse restarts the stored program, and we wait for its text (an event,
    not a time window)."""
    result = stampgen("flash", str(CORPUS / "debug_20.bs2"), "--port", url, "--no-progress")
    assert result.returncode == 0, result.stderr.decode()
    assert b"every packet acknowledged" in result.stderr
    expected = b"Value: 0\nbA = 0\n".replace(b"\n", b"\r")  # DEBUG's CR, before rendering
    with SerialLink(url) as link:
        link.pulse_reset()
        got = b""
        deadline = time.monotonic() + WALL
        while expected not in got and time.monotonic() < deadline:
            got += link.read_available()
    assert got.endswith(expected), got


def test_each_malformed_message_on_a_live_server_is_one_log_line() -> None:
    """On main each of these killed the server with a traceback (struct.error, KeyError,
    TypeError); now each is one line and the server goes on serving."""
    pytest.importorskip("stampgen.vm.machine")
    with virtual_stamp("--rfc2217", "0", "--instant") as server:
        for n, (what, message, answer) in enumerate(MALFORMED, 1):
            with socket.create_connection(server.address, timeout=WALL) as sock:
                sock.sendall(message)
                if answer:
                    got = b""
                    while answer not in got:
                        chunk = sock.recv(4096)
                        assert chunk, f"{what}: closed before the answer"
                        got += chunk
            server.wait_for(" disconnected (", count=n)
            assert server.proc.poll() is None, what
        problems = [line for line in server.log if ": " in line and "client " in line
                    and "connected" not in line]
        assert len(problems) == len(MALFORMED), problems
        assert all(line.count("\n") == 1 for line in server.log)
        assert not any("Traceback" in line for line in server.log)
        flash_and_read_debug(server.url)


def test_unterminated_subnegotiation_does_not_grow_memory() -> None:
    """64 MiB of one SB grew the server by about 65 MB on main; the parser keeps 256 bytes."""
    status = Path("/proc/self/status")
    if not status.exists():
        pytest.skip("needs /proc to read the server's RSS")

    def rss_kib(pid: int) -> int:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
        raise AssertionError("no VmRSS")

    with virtual_stamp("--rfc2217", "0", "--instant") as server:
        with socket.create_connection(server.address, timeout=WALL) as sock:
            sock.sendall(bytes([IAC, SB, COM_PORT, 0]))
            sock.sendall(b"A" * (1 << 20))
            server.wait_for("subnegotiation longer than 256 bytes")
            before = rss_kib(server.proc.pid)
            block = b"A" * (1 << 20)
            for _ in range(64):
                sock.sendall(block)
            sock.sendall(bytes([IAC, SE]) + sb(1, 0, 0, 0, 0))  # the SB ends; a query follows
            got = b""
            while sb(101, 0, 0, 0x25, 0x80) not in got:
                chunk = sock.recv(4096)
                assert chunk
                got += chunk
            after = rss_kib(server.proc.pid)
        assert after - before < 8 * 1024, (before, after)  # KiB
        assert server.count("subnegotiation longer than") == 1


def test_second_client_is_told_busy_at_once_and_the_server_survives() -> None:
    """On main the second client waited in the backlog, failed with "does not support
    RFC2217" (exit 10), and the server then died on its dead socket (EPIPE, exit 1)."""
    pytest.importorskip("stampgen.vm.machine")
    register_url_handlers()
    with virtual_stamp("--rfc2217", "0", "--instant") as server:
        first = serial.serial_for_url(server.url, timeout=1)
        try:
            server.wait_for(" connected")
            # Our flasher: the exit code and the words of a busy local port.
            result = stampgen("flash", str(CORPUS / "debug_20.bs2"), "--port", server.url)
            local_busy = open_error(OSError(errno.EBUSY, "Device or resource busy"), server.url)
            assert result.returncode == exit_code(errors.PortBusy) == 11
            assert result.stderr.decode() == f"stampgen: error: {local_busy.message}\n"
            # At once: PortBusy comes only from the server's refusal; pyserial's own path would
            # be its 3 s negotiation timeout and "does not support RFC2217" (PortNotFound).
            with pytest.raises(errors.PortBusy):
                SerialLink(server.url)
            # Any other client reads the banner, then the end of the stream.
            with socket.create_connection(server.address, timeout=WALL) as sock:
                got = b""
                while chunk := sock.recv(4096):
                    got += chunk
            assert got == telnet.BUSY_BANNER + bytes([IAC, DONT, COM_PORT])
            assert server.count("refused: busy") == 3
        finally:
            first.close()
        server.wait_for(" disconnected (")
        assert server.proc.poll() is None
        flash_and_read_debug(server.url)


def test_server_survives_a_flasher_killed_at_any_moment() -> None:
    """Paced downloads killed at several points (reset, identification, mid-packets): each
    costs only that client; then a full flash works."""
    pytest.importorskip("stampgen.vm.machine")
    with virtual_stamp("--rfc2217", "0") as server:
        moments = ((" connected", 0.0), (" reset", 0.0), (" reset", 0.05), (" run", 0.0))
        for n, (needle, later) in enumerate(moments, 1):
            seen = server.count(needle)
            proc = subprocess.Popen(
                [*CLI, "flash", str(CORPUS / "boebot_maneuvers.json"), "--port", server.url,
                 "--no-progress", "--monitor", "--duration", "30"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )
            try:
                server.wait_for(needle, count=seen + 1)
                time.sleep(later)  # a moment inside the download, not a wait for anything
            finally:
                proc.kill()
                proc.wait(timeout=WALL)
            server.wait_for(" disconnected (", count=n)
            assert server.proc.poll() is None
        flash_and_read_debug(server.url)


def test_idle_client_is_dropped_and_the_next_one_is_served() -> None:
    """On main one silent connection blocked everyone forever (and --idle-timeout did not
    exist)."""
    with virtual_stamp("--rfc2217", "0", "--instant", "--idle-timeout", "0.5") as server:
        silent = socket.create_connection(server.address, timeout=WALL)
        try:
            server.wait_for(" connected")
            start = time.monotonic()
            got = b""
            while chunk := silent.recv(4096):  # the greeting, then the server closes
                got += chunk
            assert time.monotonic() - start >= 0.4
            assert got.startswith(bytes([IAC, WILL, 0]))
        finally:
            silent.close()
        server.wait_for("disconnected (idle for 0.5 s)")
        ident = stampgen("identify", "--port", server.url)
        assert ident.returncode == 0, ident.stderr.decode()
        assert ident.stdout.startswith(b"BS2 firmware 1.0")


def _ipv6_loopback() -> bool:
    if not socket.has_ipv6:
        return False
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_STREAM) as probe:
            probe.bind(("::1", 0))
    except OSError:
        return False
    return True


def test_ipv6_listen_addresses_parse() -> None:
    assert servers.parse_host_port("[::1]:0") == ("::1", 0)
    assert servers.parse_host_port("::1:4000") == ("::1", 4000)
    assert servers.parse_host_port("[::1]:65535") == ("::1", 65535)
    for bad in ("[::1]", "[::1]:x", "[::1:0"):
        with pytest.raises(errors.BridgeError, match="IPv6"):
            servers.parse_host_port(bad)


@pytest.mark.skipif(not _ipv6_loopback(), reason="no IPv6 loopback here")
@pytest.mark.parametrize("address", ["[::1]:0", "::1:0"])
def test_ipv6_loopback_serves_like_ipv4(address: str) -> None:
    """Refused on main (an AF_INET socket cannot bind ::1)."""
    with virtual_stamp("--rfc2217", address, "--instant") as server:
        assert server.url.startswith("rfc2217://[::1]:")
        ident = stampgen("identify", "--port", server.url)
        assert ident.returncode == 0, ident.stderr.decode()
        assert ident.stdout.startswith(b"BS2 firmware 1.0")


# ---- acceptance: thousands of hostile connections -----------------------------------------------
FUZZ_CONNECTIONS = int(os.environ.get("STAMPGEN_RFC2217_FUZZ", "2000"))


def hostile(rng: random.Random) -> bytes:
    """One connection's worth of bad input: random bytes, truncated / oversized / malformed
    IAC SB sequences, negotiation storms, valid commands with wrong values, mixed."""
    kind = rng.randrange(7)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 600))
    if kind == 1:  # truncated SB: no IAC SE
        return bytes([IAC, SB, COM_PORT, rng.randrange(256)]) + rng.randbytes(rng.randrange(5))
    if kind == 2:  # oversized SB, terminated or not
        body = rng.randbytes(rng.randrange(257, 3000)).replace(b"\xff", b"")
        return bytes([IAC, SB, COM_PORT]) + body + (bytes([IAC, SE]) if rng.random() < 0.5 else b"")
    if kind == 3:  # a COM-PORT command (mostly a real one) with a random value and length
        value = rng.randbytes(rng.randrange(0, 6))
        return sb(rng.randrange(13) if rng.random() < 0.8 else rng.randrange(256), *value)
    if kind == 4:  # negotiation storm
        return b"".join(
            bytes([IAC, rng.choice((WILL, 252, DO, DONT)), rng.randrange(256)])
            for _ in range(rng.randrange(1, 40))
        )
    if kind == 5:  # IAC followed by anything, anywhere
        return b"".join(bytes([IAC, rng.randrange(256)]) + rng.randbytes(rng.randrange(3))
                        for _ in range(rng.randrange(1, 20)))
    return b"".join(hostile(rng) for _ in range(rng.randrange(2, 5)))


def hit(address: tuple[str, int], rng: random.Random) -> None:
    """One connection: send the bad input in random pieces, maybe read, then hang up in one
    of three ways (close, reset, half-close)."""
    data = hostile(rng)
    with socket.create_connection(address, timeout=WALL) as sock:
        way = rng.randrange(4)
        try:
            while data:
                cut = rng.randrange(1, len(data) + 1)
                sock.sendall(data[:cut])
                data = data[cut:]
            if way == 1:  # RST instead of FIN
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00" * 2)
            elif way == 2:
                sock.shutdown(socket.SHUT_WR)
                sock.settimeout(WALL)
                while sock.recv(4096):  # the server hangs up when it sees our EOF
                    pass
            elif way == 3:
                sock.settimeout(0.001)
                try:
                    sock.recv(4096)
                except (TimeoutError, BlockingIOError):
                    pass
        except OSError:
            pass  # the server may hang up first (busy, too long): that is fine


def test_thousands_of_hostile_connections_then_a_real_flash() -> None:
    """>= 2,000 seeded malformed connections on loopback; the server stays up, logs one line
    per problem, and then flashes a program whose DEBUG output reads back."""
    pytest.importorskip("stampgen.vm.machine")
    rng = random.Random(20261217)
    with virtual_stamp("--rfc2217", "0", "--instant") as server:
        for _ in range(FUZZ_CONNECTIONS):
            hit(server.address, rng)
            assert server.proc.poll() is None, server.log[-10:]
        server.wait_for(" disconnected (", "refused: busy", count=FUZZ_CONNECTIONS,
                        timeout=4 * WALL)
        log = list(server.log)
        assert not any("Traceback" in line or "Error:" in line for line in log), log[-10:]
        known = ("client ", "virtual ")
        assert all(line.startswith(known) and line.endswith("\n") for line in log), [
            line for line in log if not line.startswith(known)
        ][:5]
        assert sum("more malformed messages" in line for line in log) > 0  # the cap worked
        flash_and_read_debug(server.url)


def test_help_states_the_bounds_in_force() -> None:
    """The limits in `virtual-stamp --help` are the ones the server applies."""
    from click.testing import CliRunner

    from stampgen.cli import main

    shown = " ".join(CliRunner().invoke(main, ["virtual-stamp", "--help"]).output.split())
    assert f"longer than {telnet.MAX_SUBNEG} bytes is dropped" in shown
    assert f"({servers.PROBLEM_LINES} per connection)" in shown
    assert f"at most {servers.OUT_LIMIT // 1024} KiB wait" in shown
    assert f"[default: {servers.IDLE_TIMEOUT_S:g};" in shown

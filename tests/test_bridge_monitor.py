"""The DEBUG terminal's rendering (pure), echo removal, and port selection / open errors."""

from __future__ import annotations

import errno
import io
import time

import pytest
import serial
from conftest import wall

from stampgen.bridge import errors
from stampgen.bridge.monitor import DebugRenderer, EchoFilter, TextWatch, run_monitor
from stampgen.bridge.ports import PortInfo, choose_port, describe, filter_ports, port_advice
from stampgen.bridge.transport import open_error
from stampgen.errors import UsageError

# protocol.md 7: control codes 0..15 and what the Debug Terminal does with them.
ANSI_CASES = [
    (b"\x00", "\x1b[2J\x1b[H"),  # CLS: clear screen, cursor home
    (b"\x01", "\x1b[H"),  # HOME
    (b"\x02\x05\x03", "\x1b[4;6H"),  # CRSRXY x=5 y=3 -> 1-based row 4, column 6
    (b"\x03\x04\x05\x06", "\x1b[D\x1b[C\x1b[A\x1b[B"),  # left, right, up, down
    (b"\x07", "\a"),  # BELL
    (b"\x08", "\b"),  # BKSP: "back up cursor to left one space" (MAN20 Table 5.6), no erase
    (b"\x09", "\t"),  # TAB
    (b"\x0a", "\x1bD"),  # LF: down one line, same column
    (b"\x0b", "\x1b[K"),  # CLREOL
    # CLRDN: "clears the characters that appear below, and on, the cursor's current line";
    # the cursor is not moved: erase the whole line (2K), then below the cursor (J).
    (b"\x0c", "\x1b[2K\x1b[J"),
    (b"\x0d", "\r\n"),  # CR
    (b"A\x0d\x0aB", "A\r\n\x1bDB"),  # CR then LF: each acts, the LF moves down once more
    (b"\x0e\x09", "\x1b[10G"),  # CRSRX 9 -> column 10
    (b"\x0f\x02", "\x1b[3d"),  # CRSRY 2 -> row 3
    (b"\x02\x0d\x00A", "\x1b[1;14HA"),  # arguments are data, even when they look like codes
]


@pytest.mark.parametrize(("data", "expected"), ANSI_CASES)
def test_ansi_rendering(data: bytes, expected: str) -> None:
    assert DebugRenderer("ansi").feed(data) == expected


def test_arguments_split_across_reads() -> None:
    r = DebugRenderer("ansi")
    assert r.feed(b"X\x02") == "X"
    assert r.feed(b"\x01") == ""
    assert r.feed(b"\x02Y") == "\x1b[3;2HY"


def test_text_rendering_for_pipes() -> None:
    r = DebugRenderer("text")
    assert r.feed(b"Value: 0\rbA = 0\r") == "Value: 0\nbA = 0\n"
    assert r.feed(b"a\r\nb\n\rc\n") == "a\nb\nc\n"  # CR LF and LF CR count once
    assert r.feed(b"\x00\x02\x01\x01x\x07\x09y") == "x\ty"  # cursor codes and args dropped
    assert r.feed(bytes([0xB0])) == "\u00b0"  # bytes >= 128 shown as Latin-1


def test_echo_filter_removes_only_what_was_typed() -> None:
    f = EchoFilter()
    f.sent(b"42\r")
    assert f.filter(b"4") == b""
    assert f.filter(b"2\rgot 84\r") == b"got 84\r"


class _FakeLink:
    def __init__(self, chunks: list[bytes]) -> None:
        self.chunks = chunks
        self.written = bytearray()

    def read_available(self, wait: float = 0.05) -> bytes:
        return self.chunks.pop(0) if self.chunks else b""

    def write(self, data: bytes) -> None:
        self.written += data


class _EchoLink(_FakeLink):
    """The hardware echo: what is written comes back."""

    def write(self, data: bytes) -> None:
        super().write(data)
        self.chunks.append(bytes(data))


def test_run_monitor_raw_and_rendered() -> None:
    # --until: the monitor stops on the last output it waits for, not after a guessed window
    out = io.BytesIO()
    link = _FakeLink([b"HI\r", b"\x00X", b"late"])
    n = run_monitor(link, out=out, raw=True, duration=wall(30), until=b"X")
    assert n == 5 and out.getvalue() == b"HI\r\x00X" and link.chunks == [b"late"]
    out = io.BytesIO()
    run_monitor(_FakeLink([b"HI\r", b"\x00X"]), out=out, ansi=True, duration=wall(30), until=b"X")
    assert out.getvalue() == b"HI\r\n\x1b[2J\x1b[HX"


def test_text_watch_matches_across_reads() -> None:
    watch = TextWatch(b"bA = 0\r")
    assert [watch.feed(chunk) for chunk in (b"Value: 0\rb", b"A = ", b"0", b"\r")] == [
        False, False, False, True,
    ]
    assert TextWatch(b"\r").feed(b"x\r") and not TextWatch(b"").feed(b"anything")
    lone = TextWatch(b"ab")
    assert not lone.feed(b"a") and not lone.feed(b"xb")  # "a", "xb": no "ab" across the join


class _WaitingLink(_FakeLink):
    """Like a port: a read with nothing to give waits `wait` seconds."""

    def read_available(self, wait: float = 0.05) -> bytes:
        if not self.chunks:
            time.sleep(wait)
        return super().read_available(wait)


def test_until_not_seen_within_the_duration_is_an_error() -> None:
    out = io.BytesIO()
    with pytest.raises(errors.UntilTimeout, match=r"'done\\r': not in the Stamp's output") as exc:
        run_monitor(_WaitingLink([b"working\r"]), out=out, duration=0.5, until=b"done\r")
    assert exc.value.exit_code == 50 and "(8 bytes received)" in exc.value.message
    assert out.getvalue() == b"working\n"  # what came is still shown


def test_run_monitor_sends_piped_input() -> None:
    """Stops on the echo of the piped keys: the keyboard thread may run late on a busy machine."""
    link = _EchoLink([])
    run_monitor(link, out=io.BytesIO(), duration=wall(30), stdin=io.BytesIO(b"7\r"), until=b"7\r")
    assert bytes(link.written) == b"7\r"


def _port(
    device: str, vid: int | None = None, desc: str = "", maker: str | None = None
) -> PortInfo:
    return PortInfo(device, desc, vid, 0x6001 if vid else None, maker)


def test_choose_port_rules() -> None:
    ftdi = _port("/dev/ttyUSB0", 0x0403, "FT232R USB UART")
    other = _port("/dev/ttyACM0", 0x2341, "Arduino")
    assert choose_port("COM7", [], {}) == "COM7"
    assert choose_port(None, [ftdi, other], {"STAMPGEN_PORT": "/dev/x"}) == "/dev/x"
    assert choose_port(None, [ftdi, other], {}) == "/dev/ttyUSB0"
    with pytest.raises(UsageError, match="no Parallax/FTDI adapter found"):
        choose_port(None, [other], {})
    with pytest.raises(UsageError, match="several likely Stamp ports"):
        choose_port(None, [ftdi, _port("/dev/ttyUSB1", 0x0403)], {})


def test_port_listing_marks_and_filters() -> None:
    ftdi = _port("/dev/cu.usbserial-A1", 0x0403, "FT232R USB UART")
    assert describe(ftdi).startswith("* /dev/cu.usbserial-A1") and "[0403:6001 FTDI]" in describe(
        ftdi
    )
    parallax = _port("COM5", None, "USB Serial Port", "Parallax Inc.")
    assert parallax.likely
    kept = filter_ports(
        [ftdi, _port("/dev/tty.usbserial-A1", 0x0403), _port("/dev/cu.Bluetooth-Incoming-Port")],
        platform="darwin",
    )
    assert [p.device for p in kept] == ["/dev/cu.usbserial-A1"]


@pytest.mark.parametrize(
    ("exc", "platform", "error", "needle"),
    [
        (
            serial.SerialException(
                errno.EACCES,
                "could not open port /dev/ttyUSB0: [Errno 13] Permission denied: '/dev/ttyUSB0'",
            ),
            "linux",
            errors.PortPermission,
            "dialout",
        ),
        (
            serial.SerialException(
                errno.EAGAIN,
                "Could not exclusively lock port /dev/ttyUSB0: "
                "[Errno 11] Resource temporarily unavailable",
            ),
            "linux",
            errors.PortBusy,
            "another program",
        ),
        (
            serial.SerialException(
                "could not open port 'COM3': PermissionError(13, 'Access is denied.', None, 5)"
            ),
            "win32",
            errors.PortBusy,
            "another program",
        ),
        (
            serial.SerialException(
                errno.ENOENT,
                "could not open port /dev/ttyUSB9: [Errno 2] No "
                "such file or directory: '/dev/ttyUSB9'",
            ),
            "linux",
            errors.PortNotFound,
            "stampgen ports",
        ),
        (
            ConnectionRefusedError(errno.ECONNREFUSED, "Connection refused"),
            "linux",
            errors.PortNotFound,
            "connection refused",
        ),
    ],
)
def test_open_errors_name_the_fix(exc: Exception, platform: str, error: type, needle: str) -> None:
    got = open_error(exc, "PORT", platform)
    assert isinstance(got, error) and needle in got.message
    assert (
        len(
            {
                errors.PortPermission.exit_code,
                errors.PortBusy.exit_code,
                errors.PortNotFound.exit_code,
                errors.PortLost.exit_code,
            }
        )
        == 4
    )


def test_macos_tty_port_advice() -> None:
    assert "use /dev/cu.usbserial-A1" in (port_advice("/dev/tty.usbserial-A1", "darwin") or "")
    assert port_advice("/dev/ttyUSB0", "linux") is None


def test_rfc2217_address_parsing() -> None:
    from stampgen.bridge.servers import parse_host_port

    assert parse_host_port("4000") == ("127.0.0.1", 4000)  # loopback unless a host is given
    assert parse_host_port("0.0.0.0:4001") == ("0.0.0.0", 4001)
    assert parse_host_port(":0") == ("127.0.0.1", 0)
    with pytest.raises(errors.BridgeError, match=r"expected \[HOST:\]PORT") as exc:
        parse_host_port("localhost:http")
    assert exc.value.exit_code == 2


def test_run_monitor_reraises_a_failed_keystroke_write() -> None:
    """The keyboard thread's write fails (port gone): the monitor must not end as a success."""

    class _Gone(_FakeLink):
        def write(self, data: bytes) -> None:
            raise errors.PortLost("PORT vanished while in use")

    with pytest.raises(errors.PortLost):
        run_monitor(_Gone([]), out=io.BytesIO(), duration=wall(30), stdin=io.BytesIO(b"x"))

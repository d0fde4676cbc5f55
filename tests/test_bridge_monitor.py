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
from stampgen.cli_errors import exit_code, message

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
    assert out.getvalue() == b"HI\r\n\x1b[2J\x1b[HX\r\n"  # and the prompt on a fresh line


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
    assert exit_code(exc.value) == 50 and "(8 bytes received)" in exc.value.message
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
    with pytest.raises(errors.BridgeValueError, match="no Parallax/FTDI adapter found") as exc:
        choose_port(None, [other], {})
    assert "give port PORT" in exc.value.message and exit_code(exc.value) == 2
    assert message(exc.value).endswith("give --port PORT or set STAMPGEN_PORT")  # the CLI's words
    with pytest.raises(errors.BridgeValueError, match="several likely Stamp ports") as exc:
        choose_port(None, [ftdi, _port("/dev/ttyUSB1", 0x0403)], {})
    assert message(exc.value).endswith("choose one with --port PORT or set STAMPGEN_PORT")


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
                exit_code(errors.PortPermission),
                exit_code(errors.PortBusy),
                exit_code(errors.PortNotFound),
                exit_code(errors.PortLost),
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
    assert exit_code(exc.value) == 2


def test_run_monitor_reraises_a_failed_keystroke_write() -> None:
    """The keyboard thread's write fails (port gone): the monitor must not end as a success."""

    class _Gone(_FakeLink):
        def write(self, data: bytes) -> None:
            raise errors.PortLost("PORT vanished while in use")

    with pytest.raises(errors.PortLost):
        run_monitor(_Gone([]), out=io.BytesIO(), duration=wall(30), stdin=io.BytesIO(b"x"))


# ---- issue 9 section 3: the Stamp cannot reach the user's terminal through its escapes ------

C0_C1 = {chr(c) for c in [*range(0x20), *range(0x7F, 0xA0)]}


@pytest.mark.parametrize("mode", ["ansi", "text"])
def test_no_byte_from_the_stamp_becomes_a_terminal_control(mode: str) -> None:
    """Every byte that is not a Parallax code (16..255) comes out as printable text: no ESC,
    no DEL, no C1 character (U+0080-U+009F, which UTF-8 terminals may obey as CSI, OSC...)."""
    r = DebugRenderer(mode)
    for byte in range(16, 256):
        shown = r.feed(bytes([byte]))
        assert shown and not set(shown) & C0_C1, (byte, shown)


def test_escape_sequences_are_shown_not_obeyed() -> None:
    # DEBUG 27, "]2;TITLE", 7 would set the terminal's title, 27, "[31m" recolour it
    r = DebugRenderer("ansi")
    assert r.feed(b"\x1b]2;TITLE\x07") == "\u241b]2;TITLE\a"  # BELL is Parallax's beep
    assert r.feed(b"\x1b[31mred") == "\u241b[31mred"
    assert DebugRenderer("text").feed(b"\x1b[31m\x7f\x9b\x10") == "\u241b[31m\u2421\u203a\u2410"


def test_bytes_above_127_are_windows_1252_characters() -> None:
    """The Debug Terminal draws 128-255 with the Windows font (cp1252); not U+FFFD, not C1."""
    r = DebugRenderer("text")
    euro, quotes, degree = "\u20ac", "\u201c\u201d", "\u00b0"  # cp1252 0x80, 0x93 0x94, 0xB0
    shown = r.feed(bytes([0x80, 0x93, 0x94, 0xB0, 0xE9, 0xFF]))
    assert shown == euro + quotes + degree + "\u00e9\u00ff"
    # the five bytes Windows-1252 leaves undefined: a bracketed hex code
    assert r.feed(bytes([0x81, 0x8D, 0x8F, 0x90, 0x9D])) == "".join(
        f"\u27e8{b:02X}\u27e9" for b in (0x81, 0x8D, 0x8F, 0x90, 0x9D)
    )


def test_arguments_of_cursor_codes_are_positions_not_characters() -> None:
    # CRSRXY 27, 13: an ESC as an argument is a column number, never written out
    assert DebugRenderer("ansi").feed(b"\x02\x1b\x0dA") == "\x1b[14;28HA"


@pytest.mark.parametrize(
    ("data", "ending"),
    [
        (b"", ""),  # nothing shown: the prompt's line is already fresh
        (b"Value: 5", "\r\n"),  # an unterminated line
        (b"Value: 5\r", ""),  # CR already started a new line
        (b"x\x00", ""),  # CLS: an empty screen, cursor home
        (b"x\r\x01y", "\x1b[999;1H\r\n"),  # HOME: text may be below the cursor: go below it
        (b"\x02\x03\x04A\r", "\x1b[999;1H\r\n"),  # CRSRXY too, even after a CR
        (b"\x00\x0f\x05", "\x1b[999;1H\r\n"),  # CRSRY
    ],
)
def test_the_session_ends_on_a_fresh_line(data: bytes, ending: str) -> None:
    r = DebugRenderer("ansi")
    r.feed(data)
    assert r.close() == ending
    assert DebugRenderer("text").close() == ""  # a pipe keeps the Stamp's own lines


def test_run_monitor_on_a_terminal_leaves_a_fresh_line() -> None:
    out = io.BytesIO()
    run_monitor(_FakeLink([b"Value: 5"]), out=out, ansi=True, duration=wall(30), until=b"5")
    assert out.getvalue() == b"Value: 5\r\n"
    out = io.BytesIO()
    run_monitor(_FakeLink([b"Value: 5"]), out=out, raw=True, ansi=True, duration=wall(30),
                until=b"5")
    assert out.getvalue() == b"Value: 5"  # --raw: the bytes and nothing else


def test_keyboard_failures_reach_the_caller() -> None:
    """An unexpected error reading stdin ends the monitor with that error, not silently;
    an unreadable stdin (OSError, as pytest's captured one) is just the end of input."""

    class _Broken(io.BytesIO):
        def read(self, n: int | None = -1) -> bytes:
            raise RuntimeError("keyboard driver bug")

        def fileno(self) -> int:
            raise io.UnsupportedOperation("no fd")

    with pytest.raises(RuntimeError, match="keyboard driver bug"):
        run_monitor(_FakeLink([]), out=io.BytesIO(), duration=5, stdin=_Broken())

    class _Unreadable(_Broken):
        def read(self, n: int | None = -1) -> bytes:
            raise OSError("reading from stdin while output is captured")

    assert run_monitor(_FakeLink([b"ok"]), out=io.BytesIO(), duration=0.2,
                       stdin=_Unreadable()) == 2


class _Stop(Exception):
    pass


def test_piped_input_is_held_until_the_program_runs() -> None:
    """Nothing goes out during the hold; then all of it, in order, with later keys after."""
    import time

    class _Clocked(_FakeLink):
        def __init__(self) -> None:
            super().__init__([])
            self.times: list[float] = []

        def write(self, data: bytes) -> None:
            self.times.append(time.monotonic())
            super().write(data)

        def read_available(self, wait: float = 0.05) -> bytes:
            if self.written:
                raise _Stop  # seen what we came for: no wall-clock window to guess
            time.sleep(wait)
            return b""

    link = _Clocked()
    start = time.monotonic()
    with pytest.raises(_Stop):
        run_monitor(link, out=io.BytesIO(), stdin=io.BytesIO(b"42\n"), hold_input=0.4)
    assert bytes(link.written) == b"42\n" and len(link.times) == 1
    assert link.times[0] - start >= 0.4

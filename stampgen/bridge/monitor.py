"""The DEBUG terminal: the Stamp's control characters rendered, keystrokes sent as DEBUGIN.

`DebugRenderer` is pure: bytes in, text out, with state for the argument bytes of CRSRXY,
CRSRX and CRSRY (they may arrive in separate reads).  Two renderings:

* ``ansi`` (stdout is a terminal): each control code becomes its ANSI/VT100 escape, with the
  meaning protocol.md 7's table and the manual's Table 5.6 give it: CLS, HOME, CRSRXY, cursor
  moves, BELL, BKSP (cursor back, nothing erased), TAB, LF (down one line, same column),
  CLREOL (the cursor's character and those right of it), CLRDN (the cursor's whole line and
  every line below it; the cursor stays), CR (first column of the next line), CRSRX, CRSRY;
  every code acts on its own (a CR LF pair moves down two lines, as the table reads);
* ``text`` (a pipe or file): CR is a newline (CR LF / LF CR count once), TAB stays a tab,
  the other control codes and their arguments are dropped.

In both, no byte from the Stamp reaches the user's terminal as a control of its own (a program
sending ESC "]2;title" BEL must not retitle or recolour it): every other control byte (16-31
with ESC, DEL, and the code page's holes) is shown as a visible placeholder, and bytes 128-255
are the characters the Debug Terminal shows (`char`).  `--raw` bypasses the renderer and
writes the bytes as they came.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable
from typing import BinaryIO, Protocol

from stampgen.bridge.errors import UntilTimeout

CTRL_RIGHT_BRACKET = 0x1D  # Ctrl-]: quit, like telnet and miniterm

(
    CLS,
    HOME,
    CRSRXY,
    CRSRLF,
    CRSRRT,
    CRSRUP,
    CRSRDN,
    BELL,
    BKSP,
    TAB,
    LF,
    CLREOL,
    CLRDN,
    CR,
    CRSRX,
    CRSRY,
) = range(16)

_ANSI_SIMPLE = {
    CLS: "\x1b[2J\x1b[H",
    HOME: "\x1b[H",
    CRSRLF: "\x1b[D",
    CRSRRT: "\x1b[C",
    CRSRUP: "\x1b[A",
    CRSRDN: "\x1b[B",
    BELL: "\a",
    BKSP: "\b",
    TAB: "\t",
    LF: "\x1bD",  # IND: down one line, same column, scrolls at the bottom
    CLREOL: "\x1b[K",
    CLRDN: "\x1b[2K\x1b[J",  # erase the whole cursor line, then everything below
    CR: "\r\n",
}
_ARGS = {CRSRXY: 2, CRSRX: 1, CRSRY: 1}
#: Codes after which the cursor may sit above text already shown (see `DebugRenderer.close`).
_ADDRESSING = {HOME, CRSRXY, CRSRUP, CRSRY}

# Bytes 128-255: the Debug Terminal is a Windows program, and Parallax's support says the
# characters it draws for them have "nothing to do with the Stamp itself and [...] all to do
# with the display font configured in Windows" (forums.parallax.com/discussion/97491).  The
# Windows ANSI code page of a Western system, Windows-1252, is therefore the assumption; its five
# undefined bytes would be C1 controls (U+0081...) and get a placeholder like the other controls.
CODE_PAGE = "cp1252"


def char(byte: int) -> str:
    """What the terminal shows for a byte that is not a Parallax control code (16..255).

    Printable ASCII and Windows-1252 characters as themselves; every other control byte as a
    harmless visible placeholder: 16-31 and DEL as their Unicode control pictures (ESC is
    U+241B), Windows-1252's undefined 0x81 0x8D 0x8F 0x90 0x9D as a bracketed hex code.
    """
    if 32 <= byte < 127:
        return chr(byte)
    if byte < 32:
        return chr(0x2400 + byte)
    if byte == 127:
        return "\u2421"
    try:
        return bytes((byte,)).decode(CODE_PAGE)
    except UnicodeDecodeError:
        return f"\u27e8{byte:02X}\u27e9"


class DebugRenderer:
    """Stateful translation of the DEBUG byte stream (see the module doc)."""

    def __init__(self, mode: str = "text") -> None:
        if mode not in ("ansi", "text"):
            raise ValueError("mode must be 'ansi' or 'text'")
        self.mode = mode
        self._pending: int | None = None  # control code waiting for its arguments
        self._args: list[int] = []
        self._last = -1
        self._fresh = True  # the cursor is at the start of an empty line
        self._addressed = False  # cursor moved up/absolutely since the last CLS

    def feed(self, data: bytes) -> str:
        out: list[str] = []
        for byte in data:
            if self._pending is not None:
                self._args.append(byte)
                if len(self._args) == _ARGS[self._pending]:
                    out.append(self._cursor(self._pending, self._args))
                    self._pending = None
                    self._args = []
                self._last = -1
                continue
            if byte in _ARGS:
                self._pending = byte
            elif byte < 16:
                out.append(self._control(byte))
            else:
                out.append(char(byte))
            self._track(byte)
            self._last = byte
        return "".join(out)

    def _track(self, byte: int) -> None:
        """Where the cursor is, roughly: enough for `close` to reach a fresh line."""
        if byte == CLS:
            self._fresh, self._addressed = True, False
        elif byte == CR or (byte == LF and self.mode == "text"):
            self._fresh = True
        else:
            self._fresh = False
            if byte in _ADDRESSING or byte in _ARGS:
                self._addressed = True

    def close(self) -> str:
        """What to write at the end (Ctrl-]) so the shell's prompt starts a fresh line below
        everything shown.  Only on a terminal: a pipe keeps the lines the Stamp sent."""
        if self.mode != "ansi":
            return ""
        if self._addressed:  # text may sit below the cursor: go to the bottom row first
            return "\x1b[999;1H\r\n"
        return "" if self._fresh else "\r\n"

    def _control(self, byte: int) -> str:
        if self.mode == "ansi":
            return _ANSI_SIMPLE.get(byte, "")
        if byte == CR or byte == LF:
            if (byte == LF and self._last == CR) or (byte == CR and self._last == LF):
                self._last = -1
                return ""
            return "\n"
        if byte == TAB:
            return "\t"
        return ""

    def _cursor(self, code: int, args: list[int]) -> str:
        if self.mode != "ansi":
            return ""
        if code == CRSRXY:
            return f"\x1b[{args[1] + 1};{args[0] + 1}H"
        if code == CRSRX:
            return f"\x1b[{args[0] + 1}G"
        return f"\x1b[{args[0] + 1}d"


class EchoFilter:
    """Removes the hardware echo of what we typed, when the user asked for --no-echo."""

    def __init__(self) -> None:
        self._pending = bytearray()
        self._lock = threading.Lock()

    def sent(self, data: bytes) -> None:
        with self._lock:
            self._pending += data

    def filter(self, data: bytes) -> bytes:
        with self._lock:
            out = bytearray()
            for byte in data:
                if self._pending and self._pending[0] == byte:
                    del self._pending[0]
                else:
                    out.append(byte)
            return bytes(out)


class TextWatch:
    """Has `text` come in yet?  Scripts and tests stop on the output they wait for instead of
    guessing how long it takes (a loaded machine misses any fixed window); a match may span
    two reads."""

    def __init__(self, text: bytes) -> None:
        self.text = text
        self.seen = False
        self._tail = b""

    def feed(self, data: bytes) -> bool:
        if self.text and not self.seen:
            window = self._tail + data
            self.seen = self.text in window
            keep = len(self.text) - 1
            self._tail = window[-keep:] if keep else b""
        return self.seen


class StreamLink(Protocol):
    def read_available(self, wait: float = ...) -> bytes: ...

    def write(self, data: bytes) -> None: ...


class Keyboard:
    """Keystrokes from stdin: raw single keys on a terminal, plain bytes from a pipe.

    A stdin that cannot be read (closed, or an OSError such as pytest's captured stdin) is
    the end of input, like EOF.  Any other failure goes to `on_error` (the caller re-raises it
    in its own thread) instead of dying silently with this thread.
    """

    def __init__(
        self,
        stdin: BinaryIO | None,
        on_key: Callable[[bytes], None],
        on_quit: Callable[[], None],
        on_error: Callable[[BaseException], None] | None = None,
    ) -> None:
        self.stdin = stdin
        self.on_key = on_key
        self.on_quit = on_quit
        self.on_error = on_error
        self.is_tty = False
        self._restore: Callable[[], None] | None = None

    def start(self) -> None:
        if self.stdin is None:
            return
        try:
            fd = self.stdin.fileno()
            is_tty = os.isatty(fd)
        except (OSError, ValueError, AttributeError):
            fd, is_tty = -1, False
        if is_tty and os.name == "posix":
            import termios
            import tty

            saved = termios.tcgetattr(fd)
            tty.setcbreak(fd)
            # Enter must reach DEBUGIN as CR (13), as the Debug Terminal sends it; the tty's
            # ICRNL would turn it into LF, which ends DEC input but not a STR ...\CR.
            mode = termios.tcgetattr(fd)
            mode[0] &= ~termios.ICRNL
            termios.tcsetattr(fd, termios.TCSANOW, mode)
            self._restore = lambda: termios.tcsetattr(fd, termios.TCSADRAIN, saved)
        self.is_tty = is_tty
        threading.Thread(target=self._loop, args=(fd, is_tty), daemon=True).start()

    def _loop(self, fd: int, is_tty: bool) -> None:
        try:
            while True:
                if is_tty and os.name == "nt":  # pragma: no cover - Windows console
                    import msvcrt

                    data = msvcrt.getch()
                elif fd >= 0:
                    data = os.read(fd, 1 if is_tty else 256)
                else:
                    assert self.stdin is not None
                    data = self.stdin.read(1)
                if not data:
                    return  # EOF: keep monitoring, just no more input
                if is_tty and CTRL_RIGHT_BRACKET in data:
                    self.on_quit()
                    return
                self.on_key(data)
        except (OSError, ValueError):
            return  # stdin closed or unreadable: no more input, keep going
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            if self.on_error is None:
                raise
            self.on_error(exc)

    def stop(self) -> None:
        if self._restore is not None:
            self._restore()
            self._restore = None


def _enable_windows_vt() -> None:  # pragma: no cover - Windows console
    """Windows 10+ consoles understand the ANSI escapes once VT processing is switched on."""
    try:
        import ctypes

        kernel32 = ctypes.windll.kernel32  # type: ignore[attr-defined]
        handle = kernel32.GetStdHandle(-11)  # STD_OUTPUT_HANDLE
        mode = ctypes.c_uint32()
        if kernel32.GetConsoleMode(handle, ctypes.byref(mode)):
            kernel32.SetConsoleMode(
                handle, mode.value | 0x0004
            )  # ENABLE_VIRTUAL_TERMINAL_PROCESSING
    except (AttributeError, OSError):
        pass


def run_monitor(
    link: StreamLink,
    *,
    out: BinaryIO | None = None,
    raw: bool = False,
    ansi: bool | None = None,
    duration: float | None = None,
    echo: bool = True,
    stdin: BinaryIO | None = None,
    initial: bytes = b"",
    tap: Callable[[bytes], None] | None = None,
    hold_input: float = 0.0,
    until: bytes = b"",
) -> int:
    """Show the DEBUG stream until Ctrl-], `duration` seconds, the bytes `until`, or the port
    goes away.

    `tap`, if given, also gets every received chunk as it arrives (without the echo of the
    keys typed), e.g. to record telemetry.  Input from stdin is held back for `hold_input`
    seconds (sent in order afterwards): a Stamp just reset by opening the port takes a byte
    in its boot window for a downloader's and eats it.  On a terminal the session ends on a
    fresh line.  Returns the bytes received.  PortLost propagates; `until` not seen within
    `duration` raises UntilTimeout.
    """
    stream = out if out is not None else sys.stdout.buffer
    if ansi is None:
        ansi = getattr(stream, "isatty", lambda: False)()
    if ansi and os.name == "nt":  # pragma: no cover - Windows console
        _enable_windows_vt()
    renderer = DebugRenderer("ansi" if ansi else "text")
    echo_filter = None if echo else EchoFilter()
    quit_flag = threading.Event()
    failed: list[BaseException] = []  # an error in the keyboard thread, raised by this one
    release_at = time.monotonic() + hold_input
    held = bytearray()  # input waiting for release_at
    send_lock = threading.Lock()  # keys and the release of held input go out in order

    def fail(exc: BaseException) -> None:
        failed.append(exc)
        quit_flag.set()

    def write(data: bytes) -> None:
        if echo_filter is not None:
            echo_filter.sent(data)
        try:
            link.write(data)
        except Exception as exc:  # noqa: BLE001 - re-raised below, in the caller's thread
            fail(exc)

    def send(data: bytes) -> None:
        with send_lock:
            if held or time.monotonic() < release_at:
                held.extend(data)
            else:
                write(data)

    def release() -> None:
        if held and time.monotonic() >= release_at:
            with send_lock:
                write(bytes(held))
                held.clear()

    keyboard = Keyboard(stdin, send, quit_flag.set, fail)
    keyboard.start()
    received = 0
    end = None if duration is None else time.monotonic() + duration
    watch = TextWatch(until)

    def show(data: bytes) -> None:
        if echo_filter is not None:
            data = echo_filter.filter(data)
        if tap is not None:
            tap(data)
        watch.feed(data)
        if raw:
            stream.write(data)
        else:
            stream.write(renderer.feed(data).encode("utf-8", "replace"))
        stream.flush()

    try:
        if initial:
            received += len(initial)
            show(initial)
        while not quit_flag.is_set() and not watch.seen and (
            end is None or time.monotonic() < end
        ):
            release()
            wait = 0.05 if end is None else max(0.0, min(0.05, end - time.monotonic()))
            data = link.read_available(wait)
            if data:
                received += len(data)
                show(data)
    finally:
        keyboard.stop()
        if not raw:
            stream.write(renderer.close().encode("utf-8"))
            stream.flush()
    if failed:
        raise failed[0]  # e.g. PortLost: the user must not see a clean exit
    if until and duration is not None and not watch.seen and not quit_flag.is_set():
        raise UntilTimeout(
            f"--until {until.decode('latin-1')!r}: not in the Stamp's output within "
            f"{duration:g} s ({received} bytes received)"
        )
    return received

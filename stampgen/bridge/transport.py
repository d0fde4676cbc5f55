"""The real link: a pyserial port with the reset sequence, timeouts and clear open errors.

Every port name or URL goes through `serial.serial_for_url` (so `rfc2217://`, `socket://` and
our `bs2sim://` work wherever a device does), opened with exclusive access and DTR set low
before open, so pyserial leaves it low (Linux and macOS still pulse it during the open itself;
pyserial cannot prevent that, issues #124/#729).  Reads block until the requested bytes are
there or the deadline passes: there is no fixed sleep per byte or per packet.
"""

from __future__ import annotations

import errno
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial
from serial import rfc2217

from stampgen.bridge import errors
from stampgen.bridge.protocol import hexb

#: pyserial read slice; a read returns as soon as its bytes are in, this only bounds the wait.
POLL_S = 0.05


def register_url_handlers() -> None:
    """Make `bs2sim://` known to pyserial (idempotent)."""
    package = "stampgen.bridge.urlhandler"
    if package not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(package)


@dataclass(frozen=True)
class ResetTiming:
    """Attention sequence, protocol.md section 2 (minimums 2/36/20 ms; we add a margin)."""

    settle_s: float = 0.005  # DTR deasserted before the pulse (SBL)
    atn_pulse_s: float = 0.005  # DTR asserted inside the BREAK
    break_hold_s: float = 0.040  # BREAK kept after DTR is released
    relax_s: float = 0.020  # after the BREAK, before the RX flush

    def steps(self) -> list[tuple[str, bool | float]]:
        """The attention sequence as data, so every link (this serial one, the in-memory one of
        the tests) runs the same steps: ("dtr", level), ("break", on), ("sleep", s), ("flush",).

        BREAK goes on before the DTR pulse: whichever ATN edge a Stamp (or a virtual one)
        samples SIN on, the line is already in break (Parallax-IDE's order: setBreak, then DTR).
        """
        return [
            ("dtr", False),
            ("sleep", self.settle_s),
            ("break", True),
            ("dtr", True),
            ("sleep", self.atn_pulse_s),
            ("dtr", False),
            ("sleep", self.break_hold_s),
            ("break", False),
            ("sleep", self.relax_s),
            ("flush", True),
        ]


class Rfc2217Client(rfc2217.Serial):
    """pyserial's RFC 2217 client, plus one thing: a server that refuses COM-PORT-OPTION
    during the open (our virtual Stamp does so when it is busy with another client, after a
    "busy" banner) fails the open at once with EBUSY, instead of pyserial's misleading "does
    not seem to support RFC2217" three seconds later."""

    _refused = False
    _opening = False

    def open(self) -> None:
        self._refused, self._opening = False, True
        try:
            super().open()
        finally:
            self._opening = False

    def _telnet_negotiate_option(self, command: bytes, option: bytes) -> None:
        if self._opening and command == rfc2217.DONT and option == rfc2217.COM_PORT_OPTION:
            self._refused = True
        super()._telnet_negotiate_option(command, option)

    def _reconfigure_port(self) -> None:
        if self._opening and self._refused:
            said = self._said().decode("ascii", "replace").strip()
            if "busy" in said.lower():
                raise serial.SerialException(errno.EBUSY, f"resource busy ({said})")
            raise serial.SerialException(f"the server refused RFC 2217 ({said or 'no reason'})")
        super()._reconfigure_port()

    def _said(self) -> bytes:
        """The text the server sent before refusing (read() would refuse too: by now the
        server has hung up and pyserial's reader thread has ended)."""
        said = bytearray()
        pending = getattr(self, "_read_buffer", None)
        while pending is not None and len(said) < 4096:
            try:
                byte = pending.get_nowait()
            except Exception:  # noqa: BLE001 - queue.Empty: all read
                break
            if byte is None:  # pyserial's end-of-stream mark
                break
            said += byte
        return bytes(said)


def open_url(url: str, **kwargs: Any) -> Any:
    """`serial.serial_for_url`, with `Rfc2217Client` for rfc2217:// URLs."""
    if not url.lower().startswith("rfc2217://"):
        return serial.serial_for_url(url, **kwargs)
    do_not_open = kwargs.pop("do_not_open", False)
    port = Rfc2217Client(None, **kwargs)
    port.port = url
    if not do_not_open:
        port.open()
    return port


def open_error(exc: BaseException, port: str, platform: str = sys.platform) -> errors.BridgeError:
    """Turn pyserial's open failure into one line that names the fix."""
    text = str(exc)
    code = getattr(exc, "errno", None)
    low = text.lower()
    if "exclusively lock" in low or code in (errno.EBUSY, errno.EAGAIN) or "resource busy" in low:
        return errors.PortBusy(
            f"{port} is busy: another program (a serial terminal, the Parallax editor, another "
            "stampgen) has it open; close that program and try again"
        )
    if "access is denied" in low and platform.startswith("win"):
        return errors.PortBusy(
            f"{port}: access is denied, usually because another program has the port open; "
            "close it and try again"
        )
    if code == errno.EACCES or "permission denied" in low:
        if platform.startswith("linux"):
            hint = (
                "add yourself to the 'dialout' group ('uucp' on Arch): sudo usermod -aG "
                "dialout $USER, then log out and in again"
            )
        elif platform == "darwin":
            hint = "check the device's permissions (ls -l) or the adapter's driver"
        else:
            hint = "check that you may use this port"
        return errors.PortPermission(f"permission denied opening {port}: {hint}")
    if (
        code == errno.ENOENT
        or "no such file" in low
        or "filenotfound" in low
        or ("could not open port" in low and "cannot find the file" in low)
    ):
        return errors.PortNotFound(
            f"{port}: no such port (`stampgen ports` lists the serial ports here)"
        )
    if "connection refused" in low:
        return errors.PortNotFound(f"{port}: connection refused (is the server running?)")
    return errors.PortNotFound(f"could not open {port}: {text}")


def _lost(port: str, exc: BaseException) -> errors.PortLost:
    return errors.PortLost(
        f"{port} vanished while in use (cable unplugged or device closed): {exc}"
    )


class SerialLink:
    """protocol.Link on a pyserial port: exclusive, 8N1, DTR/BREAK reset, deadline reads."""

    def __init__(
        self,
        port: str,
        *,
        baud: int = 9600,
        timing: ResetTiming | None = None,
        trace: Callable[[str], None] | None = None,
        opener: Callable[..., Any] | None = None,
        reset_dtr: bool = True,
    ) -> None:
        register_url_handlers()
        self.port = port
        self.timing = timing or ResetTiming()
        self.trace = trace
        self.modem_lines = reset_dtr
        self._t0 = time.monotonic()
        opener = opener or open_url
        try:
            ser = opener(
                port,
                do_not_open=True,
                baudrate=baud,
                bytesize=8,
                parity="N",
                stopbits=1,
                timeout=POLL_S,
                # pyserial's RFC 2217 client has no write timeout (NotImplementedError)
                write_timeout=None if port.lower().startswith("rfc2217://") else 2.0,
                exclusive=True,
            )
            ser.dtr = False  # stored until open: opening must not reset the Stamp
            ser.rts = False
            ser.open()
        except (serial.SerialException, OSError, ValueError, NotImplementedError) as exc:
            raise open_error(exc, port) from None
        self.ser = ser
        self.lost = False
        self._trace(f"open {port} at {baud} baud")

    # ---- protocol.Link ------------------------------------------------------------------------
    def set_baud(self, baud: int) -> None:
        if self.ser.baudrate != baud:
            self._trace(f"baud {baud}")
            self._io(lambda: setattr(self.ser, "baudrate", baud))

    def reset(self) -> None:
        """DTR pulse inside a BREAK, then flush RX (protocol.md 2).  Ports without modem lines
        (a pseudo-terminal) raise OSError on DTR: we carry on, and the flush is then the reset
        signal the virtual Stamp watches for (protocol.md 8)."""
        self._trace("reset: DTR pulse inside BREAK, then flush")
        for step, value in self.timing.steps():
            if step == "dtr":
                self._lines(dtr=bool(value))
            elif step == "break":
                self._lines(brk=bool(value))
            elif step == "sleep":
                time.sleep(float(value))
            else:
                self._io(self.ser.reset_input_buffer)

    def pulse_reset(self) -> None:
        """Reset without BREAK: the Stamp restarts its program (monitor --reset).  RX is flushed
        first: a flush after the pulse could throw away the restarted program's first output
        (it did, over RFC 2217 on a loaded machine, where each line change is a round trip).
        On a pty the flush is itself the reset (protocol.md 8)."""
        self._trace("reset: flush, then DTR pulse, no BREAK")
        self._io(self.ser.reset_input_buffer)
        self._lines(dtr=True)
        time.sleep(self.timing.atn_pulse_s)
        self._lines(dtr=False)

    def write(self, data: bytes) -> None:
        self._trace(f"write {len(data)}: {hexb(data)}")
        self._io(lambda: self.ser.write(data))

    def read(self, n: int, timeout: float) -> bytes:
        if timeout <= 0:  # a poll: only what has already arrived (pyserial's read would wait)
            waiting = self._io(lambda: self.ser.in_waiting)
            got = bytes(self._io(lambda: self.ser.read(min(n, waiting)))) if waiting else b""
            if got:
                self._trace(f"read {len(got)} already waiting: {hexb(got)}")
            return got
        deadline = time.monotonic() + timeout
        buf = bytearray()
        while len(buf) < n:
            want = n - len(buf)
            buf += self._io(lambda want=want: self.ser.read(want))
            if len(buf) < n and time.monotonic() >= deadline:
                break
        self._trace(f"read {len(buf)}/{n}: {hexb(buf)}")
        return bytes(buf)

    def loopback(self) -> bool | None:
        """Does DSR follow RTS (the Parallax boards' DSR-RTS link)?  None: no modem lines."""
        if not self.modem_lines:
            return None
        try:
            seen = []
            for level in (True, False):
                self.ser.rts = level
                seen.append(bool(self.ser.dsr))
        except (OSError, serial.SerialException, NotImplementedError):
            return None
        if seen == [True, True]:
            return None  # DSR stuck high: a port that fakes it (socket://), not a loopback test
        return seen == [True, False]

    # ---- for the monitor ---------------------------------------------------------------------
    def read_available(self, wait: float = POLL_S) -> bytes:
        """Whatever arrives within about `wait` seconds (for streaming DEBUG output)."""
        first = self._io(lambda: self.ser.read(1))
        if not first:
            return b""
        waiting = self._io(lambda: self.ser.in_waiting)
        rest = self._io(lambda: self.ser.read(waiting)) if waiting else b""
        return first + rest

    def close(self) -> None:
        """Close with DTR low (a directly wired ATN must not hold the Stamp in reset, protocol.md
        7); skip that on a lost port, where it could only time out."""
        try:
            if not self.lost and self.modem_lines:
                self.ser.dtr = False
        except (OSError, serial.SerialException):
            pass
        try:
            self.ser.close()
        except (OSError, serial.SerialException):
            pass

    def __enter__(self) -> SerialLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- internals -----------------------------------------------------------------------------
    def _lines(self, dtr: bool | None = None, brk: bool | None = None) -> None:
        if dtr is not None and self.modem_lines:
            try:
                self.ser.dtr = dtr
            except OSError as exc:  # ENOTTY/EINVAL: pty, socat pair
                if exc.errno not in (errno.ENOTTY, errno.EINVAL, errno.ENOSYS):
                    self.lost = True
                    raise _lost(self.port, exc) from None
                self.modem_lines = False
                self._trace("no modem lines on this port (pty?): DTR skipped")
            except serial.SerialException as exc:
                self.lost = True
                raise _lost(self.port, exc) from None
        if brk is not None:
            try:
                self.ser.break_condition = brk
            except OSError as exc:
                if exc.errno not in (errno.ENOTTY, errno.EINVAL, errno.ENOSYS):
                    self.lost = True
                    raise _lost(self.port, exc) from None
            except serial.SerialException as exc:
                self.lost = True
                raise _lost(self.port, exc) from None

    def _io(self, fn: Callable[[], Any]) -> Any:
        try:
            return fn()
        except serial.SerialTimeoutException as exc:
            self.lost = True
            raise errors.PortLost(
                f"{self.port}: write timed out (port stuck or gone): {exc}"
            ) from None
        except (serial.SerialException, OSError) as exc:
            self.lost = True
            raise _lost(self.port, exc) from None

    def _trace(self, text: str) -> None:
        if self.trace is not None:
            self.trace(f"TRACE +{time.monotonic() - self._t0:7.3f} {text}")

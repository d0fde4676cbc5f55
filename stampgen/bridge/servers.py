"""Serving a virtual Stamp to other programs: over a pseudo-terminal or over RFC 2217.

* Pseudo-terminal (POSIX): the host opens the slave like any serial device.  A pty carries no
  DTR or BREAK, so the master runs in packet mode (TIOCPKT) and a *receive flush* by the host
  (tcflush TCIFLUSH, step 7 of the reset sequence) is taken as the reset, as protocol.md 8
  proposes; `Serial.open()` flushes too, which resets the Stamp just as DTR-on-open does on
  real hardware.
* RFC 2217 (any OS): a telnet server whose port is a `bs2sim://` object, so DTR and BREAK
  arrive as real line-state changes.  Bound to 127.0.0.1 unless a host is given.

Both loops sleep exactly until the Stamp's next scheduled byte (select with a timeout): no
polling delays are added to the wire timing.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import sys
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

from stampgen.bridge.errors import BridgeError
from stampgen.bridge.virtual import VirtualStamp

Say = Callable[[str], None]
#: Bytes kept for a host that is not reading before the oldest are dropped.
PTY_BACKLOG = 4096


def _stop_on_signals() -> list[bool]:
    stop = [False]

    def handler(signum: int, frame: FrameType | None) -> None:
        stop[0] = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, handler)
        except ValueError:  # not the main thread (a server run inside a test): `until` stops it
            break
    return stop


def serve_pty(
    stamp: VirtualStamp,
    *,
    announce: Say,
    say: Say,
    link: str | None = None,
    until: Callable[[], bool] | None = None,
) -> None:
    """Create a pty pair, announce the slave's path, serve until a signal or the port closes."""
    if os.name != "posix":
        raise BridgeError(
            "--pty needs a POSIX system (Linux, macOS); use --rfc2217 on Windows", exit_code=2
        )
    import fcntl
    import pty
    import termios
    import tty

    master, slave = pty.openpty()
    tty.setraw(slave)  # no line discipline between the host and the Stamp
    fcntl.ioctl(master, termios.TIOCPKT, b"\x01\x00\x00\x00")
    os.set_blocking(master, False)
    path = os.ttyname(slave)
    if link:
        if os.path.islink(link):
            os.unlink(link)
        os.symlink(path, link)
    announce(link or path)
    say(f"virtual {stamp.model.name} on {path}: Ctrl-C stops it")
    stop = _stop_on_signals()
    tell = _LogTail(stamp, say)
    # We keep the slave open ourselves so the master does not see EIO between hosts.
    pending = bytearray()  # bytes for the host that the pty did not take yet
    try:
        while not stop[0] and not (until is not None and until()):
            now = time.monotonic()
            wake = stamp.next_wakeup(now)
            timeout = 0.2 if wake is None else min(0.2, max(0.0, wake - now))
            try:
                readable, writable, _ = select.select(
                    [master], [master] if pending else [], [], timeout
                )
            except InterruptedError:
                continue
            now = time.monotonic()
            if readable:
                try:
                    chunk = os.read(master, 4096)
                except OSError:  # EAGAIN, or EIO while no host has the slave open
                    chunk = b""
                if chunk:
                    if chunk[0] == 0:
                        stamp.host_baud = _pty_baud(termios, slave)
                        stamp.receive(chunk[1:], now)
                    elif chunk[0] & termios.TIOCPKT_FLUSHREAD:
                        pending.clear()
                        stamp.reset(now)
            if stamp.closed:
                tell()
                say("virtual Stamp: the port closes now (fault injection)")
                return
            pending += stamp.poll(time.monotonic())
            tell()
            _write_some(master, pending)
    finally:
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if link and os.path.islink(link):
            os.unlink(link)


def _write_some(master: int, pending: bytearray) -> None:
    """Hand the host what the pty takes now; keep the rest (bounded) for the next round."""
    if not pending:
        return
    try:
        del pending[: os.write(master, bytes(pending))]
    except BlockingIOError:
        pass
    if len(pending) > PTY_BACKLOG:
        # Nobody is reading: the bytes are lost, as they would be on a wire.
        del pending[: len(pending) - PTY_BACKLOG]


def _pty_baud(termios, fd: int) -> int | None:  # type: ignore[no-untyped-def]
    """The host's line speed as set on the slave (protocol.md 8: the master can read it)."""
    try:
        speed = termios.tcgetattr(fd)[4]
    except OSError:
        return None
    for baud in (300, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200):
        if getattr(termios, f"B{baud}", None) == speed:
            return baud
    return None


class _LogTail:
    """Tells the operator what the Stamp did (resets, runs, faults) as it happens: each call
    says the log lines that are new since the last one."""

    def __init__(self, stamp: VirtualStamp, say: Say) -> None:
        self.stamp, self.say, self.shown = stamp, say, 0

    def __call__(self) -> None:
        for line in self.stamp.log[self.shown :]:
            self.say(f"virtual Stamp: {line}")
        self.shown = len(self.stamp.log)


def parse_host_port(text: str) -> tuple[str, int]:
    """'[HOST:]PORT' -> (host, port); host defaults to the loopback address."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host = "127.0.0.1"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise BridgeError(
            f"--rfc2217 {text!r}: expected [HOST:]PORT with PORT 0..65535", exit_code=2
        )
    return host or "127.0.0.1", int(port)


class _Conn:
    """What PortManager writes its telnet replies through."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock

    def write(self, data: bytes) -> None:
        self.sock.sendall(data)


def serve_rfc2217(
    url: str,
    address: tuple[str, int],
    *,
    announce: Say,
    say: Say,
    until: Callable[[], bool] | None = None,
) -> None:
    """Serve the bs2sim port `url` to one RFC 2217 client at a time."""
    import serial
    from serial import rfc2217

    from stampgen.bridge.transport import register_url_handlers

    register_url_handlers()
    port = serial.serial_for_url(url, do_not_open=True, timeout=0)
    port.dtr = False
    port.open()
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        server.bind(address)
    except OSError as exc:
        raise BridgeError(
            f"--rfc2217 {address[0]}:{address[1]}: cannot listen ({exc.strerror})", exit_code=2
        ) from None
    server.listen(1)
    host, number = server.getsockname()[:2]
    announce(f"rfc2217://{host}:{number}")
    say(f"virtual {port.stamp.model.name} at rfc2217://{host}:{number}: Ctrl-C stops it")
    stop = _stop_on_signals()
    tell = _LogTail(port.stamp, say)
    try:
        while not stop[0] and not (until is not None and until()):
            readable, _, _ = select.select([server], [], [], 0.2)
            if not readable:
                continue
            client, peer = server.accept()
            say(f"client {peer[0]}:{peer[1]} connected")
            try:
                _serve_client(port, client, rfc2217, stop, until, tell)
            finally:
                client.close()
                if not port.stamp.closed:
                    port.dtr = False  # the client hung up: its DTR drops
            tell()
            if port.stamp.closed:
                say("virtual Stamp: the port closes now (fault injection)")
                return
            say("client disconnected")
    finally:
        server.close()
        port.close()


def _serve_client(
    port: Any,
    client: socket.socket,
    rfc2217: Any,
    stop: list[bool],
    until: Callable[[], bool] | None,
    tell: Callable[[], None],
) -> None:
    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    manager = rfc2217.PortManager(port, _Conn(client))
    stamp: VirtualStamp = port.stamp
    while not stop[0] and not (until is not None and until()):
        now = time.monotonic()
        wake = stamp.next_wakeup(now)
        timeout = 0.2 if wake is None else min(0.2, max(0.0, wake - now))
        readable, _, _ = select.select([client], [], [], timeout)
        if readable:
            try:
                data = client.recv(4096)
            except OSError:
                return
            if not data:
                return
            payload = b"".join(manager.filter(data))
            if stamp.closed:
                return
            if payload:
                port.write(payload)
        if stamp.closed:
            return
        out = stamp.poll(time.monotonic())
        tell()
        if out:
            port._rx += out  # keep pyserial semantics for anyone reading the port object
            data_out = bytes(port._rx)
            port._rx.clear()
            try:
                client.sendall(b"".join(manager.escape(data_out)))
            except OSError:
                return
        manager.check_modem_lines()


def stderr_say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)

"""Serving a virtual Stamp to other programs: over a pseudo-terminal or over RFC 2217.

* Pseudo-terminal (POSIX): the host opens the slave like any serial device.  A pty carries no
  DTR or BREAK, so the master runs in packet mode (TIOCPKT) and a *receive flush* by the host
  (tcflush TCIFLUSH, step 7 of the reset sequence) is taken as the reset, as protocol.md 8
  proposes; `Serial.open()` flushes too, which resets the Stamp just as DTR-on-open does on
  real hardware.
* RFC 2217 (any OS): a telnet server whose port is a `bs2sim://` object, so DTR and BREAK
  arrive as real line-state changes.  Bound to 127.0.0.1 unless a host is given (IPv6 works
  too).  Its input is treated as hostile: telnet is parsed by `stampgen.bridge.telnet` (bounded,
  every malformed message one log line), one client at a time (others are told "busy"), idle
  clients are dropped, and no client's disconnect ends the server.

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

from stampgen.bridge.errors import BridgeError, BridgeValueError
from stampgen.bridge.telnet import MAX_SUBNEG, ComPortServer, escape, refusal
from stampgen.bridge.virtual import VirtualStamp
from stampgen.errors import literal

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
    force: bool = False,
    until: Callable[[], bool] | None = None,
) -> None:
    """Create a pty pair, announce the slave's path, serve until a signal or the port closes."""
    if os.name != "posix":
        raise BridgeValueError(
            "{pty} needs a POSIX system (Linux, macOS); use {rfc2217} on Windows",
            name="pty", names=("pty", "rfc2217"))
    import fcntl
    import pty
    import termios
    import tty

    stop = _stop_on_signals()  # before the link and the announce: cleanup must run
    master, slave = pty.openpty()
    _line_like_an_adapter(slave, termios, tty)
    fcntl.ioctl(master, termios.TIOCPKT, b"\x01\x00\x00\x00")
    os.set_blocking(master, False)
    path = os.ttyname(slave)
    try:
        if link:
            _make_link(link, path, force)
    except BaseException:
        os.close(master)
        os.close(slave)
        raise
    announce(link or path)
    say(f"virtual {stamp.model.name} on {path}: Ctrl-C stops it")
    tell = _LogTail(stamp, say)
    # We keep the slave open ourselves so the master does not see EIO between hosts.
    pending = bytearray()  # bytes for the host that the pty did not take yet
    try:
        while not stop[0] and not (until is not None and until()):
            now = time.monotonic()
            wake = stamp.next_wakeup(now)
            timeout = 0.2 if wake is None else min(0.2, max(0.0, wake - now))
            try:
                readable, _, _ = select.select(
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
        if link and _links_to(link, path):
            os.unlink(link)  # only our own link: never what replaced it meanwhile


def _line_like_an_adapter(fd: int, termios, tty) -> None:  # type: ignore[no-untyped-def]
    """Raw 9600 8N1, what a USB adapter starts with: a host that never sets termios (stampbc)
    then talks at the Stamp's speed, where the pty's own default (38400) would garble it."""
    tty.setraw(fd)  # no line discipline between the host and the Stamp
    attrs = termios.tcgetattr(fd)
    attrs[2] |= termios.CLOCAL | termios.CREAD
    attrs[4] = attrs[5] = termios.B9600
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


def _make_link(link: str, target: str, force: bool) -> None:
    """`link` -> `target`; an existing path is refused unless `force` (then replaced
    atomically), a directory always."""
    if os.path.isdir(link) and not os.path.islink(link):
        raise BridgeValueError(f"link {link}: is a directory", name="link", value=link)
    try:
        if not force:
            os.symlink(target, link)  # fails if anything is there: no check-then-act race
            return
        temp = f"{link}.{os.getpid()}.tmp"
        os.symlink(target, temp)
        try:
            os.replace(temp, link)
        except OSError:
            os.unlink(temp)
            raise
    except FileExistsError:
        what = "a symlink" if os.path.islink(link) else "a file"
        raise BridgeValueError(
            f"{{link}} {literal(link)}: {what} is already there; use {{force}} to replace it",
            name="link", value=link, names=("link", "force")) from None
    except OSError as exc:
        raise BridgeValueError(
            f"link {link}: cannot create the link ({exc.strerror})", name="link", value=link
        ) from None


def _links_to(link: str, target: str) -> bool:
    try:
        return os.readlink(link) == target
    except OSError:
        return False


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
        robot = self.stamp.robot
        if robot is not None:
            line = robot.report_if_settled()
            if line:
                self.say(f"virtual Stamp: {line}")  # what a person would measure on the floor


def parse_host_port(text: str) -> tuple[str, int]:
    """'[HOST:]PORT' -> (host, port); host defaults to the loopback address.  An IPv6 host may
    be bracketed ('[::1]:4000') or bare ('::1:4000': the last colon separates the port)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host = "127.0.0.1"
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not port.isdigit() or not 0 <= int(port) <= 65535 or "[" in host or "]" in host:
        raise BridgeValueError(
            f"rfc2217 {text!r}: expected [HOST:]PORT with PORT 0..65535 (IPv6: [::1]:PORT)",
            name="rfc2217", value=text)
    return host or "127.0.0.1", int(port)


#: Defaults of the RFC 2217 server's bounds (documented in `virtual-stamp --help`).
IDLE_TIMEOUT_S = 120.0  # a client with no traffic either way for this long is dropped
OUT_LIMIT = 65536  # bytes queued for a client that does not read before it is dropped
HELD_LIMIT = PTY_BACKLOG  # Stamp output kept while the client has suspended the flow
PROBLEM_LINES = 10  # malformed messages logged per connection (one line each)
REFUSED_LIMIT = 16  # refused connections lingering until their peer has read "busy"
REFUSED_LINGER_S = 1.0
RECV_SIZE = 4096


def listen(address: tuple[str, int]) -> socket.socket:
    """A listening TCP socket on `address`, IPv4 or IPv6 as the host says."""
    host, port = address
    try:
        family, kind, proto, _, sockaddr = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )[0]
    except (socket.gaierror, UnicodeError) as exc:
        raise BridgeValueError(
            f"rfc2217 {host}:{port}: cannot listen ({getattr(exc, 'strerror', exc)})",
            name="rfc2217", value=address) from None
    server = socket.socket(family, kind, proto)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        server.bind(sockaddr)
        server.listen(8)
    except OSError as exc:
        server.close()
        raise BridgeValueError(
            f"rfc2217 {host}:{port}: cannot listen ({exc.strerror})", name="rfc2217",
            value=address) from None
    server.setblocking(False)
    return server


def _url(sock: socket.socket) -> str:
    host, number = sock.getsockname()[:2]
    return f"rfc2217://[{host}]:{number}" if ":" in host else f"rfc2217://{host}:{number}"


def _peer(addr: Any) -> str:
    if isinstance(addr, tuple) and len(addr) >= 2:
        host, port = addr[0], addr[1]
        return f"[{host}]:{port}" if ":" in str(host) else f"{host}:{port}"
    return str(addr)


class _Client:
    """The connection being served: its telnet session and what waits to be sent to it."""

    def __init__(self, sock: socket.socket, peer: str, session: ComPortServer, now: float):
        self.sock, self.peer, self.session = sock, peer, session
        self.out = bytearray(session.greeting())
        self.held = bytearray()  # Stamp output while the client suspended the flow
        self.last_traffic = now
        self.logged = 0


def serve_rfc2217(
    url: str,
    address: tuple[str, int],
    *,
    announce: Say,
    say: Say,
    until: Callable[[], bool] | None = None,
    idle_timeout: float = IDLE_TIMEOUT_S,
    max_subneg: int = MAX_SUBNEG,
) -> None:
    """Serve the bs2sim port `url` to one RFC 2217 client at a time.

    One select loop, non-blocking sockets: a second client is told "busy" at once and closed,
    a client that disconnects at any moment (EOF, ECONNRESET, EPIPE) only ends its own
    session, one that is silent for `idle_timeout` seconds (0: never) is dropped, and every
    buffer is bounded (see the constants above).  Only the close fault ends the server.
    """
    import serial

    from stampgen.bridge.transport import register_url_handlers

    register_url_handlers()
    port = serial.serial_for_url(url, do_not_open=True, timeout=0)
    port.dtr = False
    port.open()
    try:
        server = listen(address)
    except BridgeError:
        port.close()
        raise
    loop = _Rfc2217Loop(port, server, say, idle_timeout, max_subneg)
    stop = _stop_on_signals()  # before the announce: a client may stop us right after it
    announce(_url(server))
    say(f"virtual {port.stamp.model.name} at {_url(server)}: Ctrl-C stops it")
    try:
        while not stop[0] and not (until is not None and until()):
            if loop.step():
                return
    finally:
        loop.close()
        port.close()


class _Rfc2217Loop:
    """The server's state between select() calls (see serve_rfc2217)."""

    def __init__(
        self, port: Any, server: socket.socket, say: Say, idle_timeout: float, max_subneg: int
    ) -> None:
        self.port, self.server, self.say = port, server, say
        self.stamp: VirtualStamp = port.stamp
        self.idle_timeout, self.max_subneg = idle_timeout, max_subneg
        self.client: _Client | None = None
        self.refused: list[tuple[socket.socket, float]] = []
        self.tell = _LogTail(self.stamp, say)
        self.accept_paused_until = 0.0

    def step(self) -> bool:
        """One round of the loop; True when the Stamp's port closed (the close fault)."""
        now = time.monotonic()
        client = self.client
        deadlines = [now + 0.2]
        wake = self.stamp.next_wakeup(now)
        if wake is not None:
            deadlines.append(wake)
        if client is not None and self.idle_timeout > 0:
            deadlines.append(client.last_traffic + self.idle_timeout)
        deadlines += [t for _, t in self.refused]
        if self.accept_paused_until > now:
            deadlines.append(self.accept_paused_until)
        timeout = max(0.0, min(deadlines) - now)
        readers = [sock for sock, _ in self.refused]
        if self.accept_paused_until <= now:
            readers.append(self.server)
        if client is not None:
            readers.append(client.sock)
        writers = [client.sock] if client is not None and client.out else []
        try:
            readable, _, _ = select.select(readers, writers, [], timeout)
        except InterruptedError:
            return False
        if self.server in readable:
            self._accept()
        for sock, _ in list(self.refused):
            if sock in readable:
                self._drain_refused(sock)
        if client is not None and client.sock in readable:
            self._receive(client)
        if self.stamp.closed:
            self.tell()
            self.say("virtual Stamp: the port closes now (fault injection)")
            return True
        self._stamp_output()
        client = self.client
        if client is not None:
            client.out += client.session.modem_update()
            if client.out:  # non-blocking: what the socket takes now, the rest next round
                self._send(client)
        self._timeouts(time.monotonic())
        self.tell()
        return False

    # ---- connections ----------------------------------------------------------------------------
    def _accept(self) -> None:
        try:
            sock, addr = self.server.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:  # EMFILE, ENFILE, ENOBUFS: wait a little rather than spin
            self.say(f"rfc2217: cannot accept a connection ({exc.strerror}); retrying in 0.5 s")
            self.accept_paused_until = time.monotonic() + 0.5
            return
        peer = _peer(addr)
        sock.setblocking(False)
        if self.client is not None:
            self._refuse(sock, peer)
            return
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:
            pass
        session = ComPortServer(self.port, max_subneg=self.max_subneg)
        self.client = _Client(sock, peer, session, time.monotonic())
        self.say(f"client {peer} connected")

    def _refuse(self, sock: socket.socket, peer: str) -> None:
        """Tell a second client "busy", half-close, and keep reading what it sent until it
        closes (closing with unread data would reset the connection and lose the banner)."""
        assert self.client is not None
        self.say(f"client {peer} refused: busy (serving {self.client.peer})")
        try:
            sock.send(refusal())
            sock.shutdown(socket.SHUT_WR)
        except OSError:
            sock.close()
            return
        if len(self.refused) >= REFUSED_LIMIT:
            self.refused.pop(0)[0].close()
        self.refused.append((sock, time.monotonic() + REFUSED_LINGER_S))

    def _drain_refused(self, sock: socket.socket) -> None:
        try:
            if sock.recv(RECV_SIZE):
                return
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            pass
        self._forget_refused(sock)

    def _forget_refused(self, sock: socket.socket) -> None:
        self.refused = [(s, t) for s, t in self.refused if s is not sock]
        sock.close()

    def _drop(self, client: _Client, why: str) -> None:
        if self.client is client:
            self.client = None
        try:
            client.sock.close()
        except OSError:
            pass
        self._flush_problems(client)
        if not self.stamp.closed:
            try:
                self.port.dtr = False  # the client hung up: its DTR drops
                self.port.break_condition = False
            except (OSError, ValueError):
                pass
        self.say(f"client {client.peer} disconnected ({why})")

    # ---- data ------------------------------------------------------------------------------
    def _receive(self, client: _Client) -> None:
        try:
            data = client.sock.recv(RECV_SIZE)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop(client, exc.strerror or type(exc).__name__)
            return
        if not data:
            self._drop(client, "it hung up")
            return
        client.last_traffic = time.monotonic()
        try:
            client.out += client.session.receive(data)
        except Exception as exc:  # noqa: BLE001 - a bug must cost one client, not the service
            self._drop(client, f"internal error: {type(exc).__name__}: {exc}")
            return
        self._flush_problems(client)

    def _flush_problems(self, client: _Client) -> None:
        problems, client.session.problems = client.session.problems, []
        for text in problems:
            client.logged += 1
            if client.logged <= PROBLEM_LINES:
                self.say(f"client {client.peer}: {text}")
            elif client.logged == PROBLEM_LINES + 1:
                self.say(f"client {client.peer}: more malformed messages (not logged)")

    def _stamp_output(self) -> None:
        """Whatever the Stamp sent is on the wire: to the client, or lost if nobody listens."""
        out = self.stamp.poll(time.monotonic())
        client = self.client
        if client is None:
            return
        if client.session.suspended:
            client.held += out
            del client.held[: max(0, len(client.held) - HELD_LIMIT)]
            return
        if client.held:
            out, client.held = bytes(client.held) + out, bytearray()
        if out:
            client.out += escape(out)

    def _send(self, client: _Client) -> None:
        try:
            sent = client.sock.send(client.out)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop(client, exc.strerror or type(exc).__name__)
            return
        if sent:
            del client.out[:sent]
            client.last_traffic = time.monotonic()

    def _timeouts(self, now: float) -> None:
        for sock, deadline in list(self.refused):
            if now >= deadline:
                self._forget_refused(sock)
        client = self.client
        if client is None:
            return
        if len(client.out) > OUT_LIMIT:
            self._drop(client, f"it reads nothing: more than {OUT_LIMIT} bytes queued")
        elif self.idle_timeout > 0 and now >= client.last_traffic + self.idle_timeout:
            self._drop(client, f"idle for {self.idle_timeout:g} s")

    def close(self) -> None:
        if self.client is not None:
            self._drop(self.client, "the server stops")
        for sock, _ in self.refused:
            sock.close()
        self.refused = []
        self.server.close()


def stderr_say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)

"""Our halves against *other* implementations written from protocol.md alone.

* `flash` against a foreign Stamp: a stateless responder on a pty master, no packet mode (so
  it never sees our resets), that sprays the reflected-break 0x00 bytes at odd moments;
* our virtual Stamp against foreign host sequences: Parallax-IDE's (BREAK first, then DTR,
  130 ms pause before 'B'), stampbc's (no sign-off), plain pyserial without our transport.
"""

from __future__ import annotations

import functools
import json
import os
import socket
import threading
import time
from pathlib import Path

import pytest
import serial
from click.testing import CliRunner
from conftest import wall

from stampgen.bridge.image import split_packets
from stampgen.bridge.transport import register_url_handlers
from stampgen.bridge.urlhandler import protocol_bs2sim
from stampgen.cli import main

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
needs_pty = pytest.mark.skipif(os.name != "posix", reason="pseudo-terminals are POSIX only")


def golden_raw(name: str) -> bytes:
    return bytes.fromhex(json.loads((CORPUS / f"{name}.json").read_text())["packet_bytes"])


class ForeignStamp(threading.Thread):
    """A minimal BS2 as someone else might write it: echo, answer B/S/2/version, ACK packets.

    It keeps no reset state at all and ignores the pty's packet mode, so our host's resets
    (DTR/BREAK fail silently on a pty, the flush is invisible to it) must not matter.  With
    `tcp=True` it listens on a loopback TCP port instead (for `socket://`, which has no modem
    lines and no BREAK at all).
    """

    def __init__(self, tcp: bool = False) -> None:
        super().__init__(daemon=True)
        self.received = bytearray()
        self.packets: list[bytes] = []
        self.stop = False
        self._packet = bytearray()
        self._last = -1
        self.server: socket.socket | None = None
        if tcp:
            self.server = socket.create_server(("127.0.0.1", 0))
            self.path = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
            return
        import pty
        import tty

        self.master, self.slave = pty.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def respond(self, byte: int) -> bytes:
        """The hardware echo, plus the firmware's reply if this byte gets one."""
        self.received.append(byte)
        out = bytes([byte])
        if self._packet or byte >= 0x80:
            self._packet.append(byte)
            if len(self._packet) == 18:
                self.packets.append(bytes(self._packet))
                out += b"\x00" if sum(self._packet) % 256 == 0 else b"\x01"
                self._packet.clear()
        elif byte in b"BS2":
            out += bytes([(256 - byte) & 0xFF])
        elif byte == 0 and self._last == ord("2"):
            out += b"\x10"
        self._last = byte
        return out

    def run(self) -> None:
        import select

        if self.server is not None:
            conn, _ = self.server.accept()
            fd, read, write = conn, lambda: conn.recv(256), conn.sendall
        else:
            fd, read = self.master, lambda: os.read(self.master, 256)
            write = functools.partial(os.write, self.master)
        while not self.stop:
            ready, _, _ = select.select([fd], [], [], 0.05)
            if not ready:
                continue
            try:
                data = read()
            except OSError:
                continue
            if not data and self.server is not None:
                return  # the host hung up
            for byte in data:
                write(self.respond(byte))

    def close(self) -> None:
        self.stop = True
        if self.server is not None:
            self.server.close()
        else:
            self.join(wall(10))
            os.close(self.master)
            os.close(self.slave)


@needs_pty
def test_our_flash_against_a_foreign_stamp() -> None:
    stamp = ForeignStamp()
    stamp.start()
    try:
        result = CliRunner().invoke(
            main,
            ["flash", str(CORPUS / "boebot_maneuvers.json"), "--port", stamp.path, "--no-progress"],
        )
        assert result.exit_code == 0, result.stderr
        raw = golden_raw("boebot_maneuvers")
        assert b"".join(stamp.packets) == raw  # byte-identical to the corpus
        assert bytes(stamp.received) == b"BS2\x00" + raw + b"\x00"
    finally:
        stamp.close()


def test_our_flash_over_socket_url() -> None:
    """socket:// (raw TCP, no DTR, no BREAK, no flush signal) is accepted like any port."""
    stamp = ForeignStamp(tcp=True)
    stamp.start()
    try:
        result = CliRunner().invoke(
            main, ["flash", str(CORPUS / "debug_20.json"), "--port", stamp.path, "--no-progress"]
        )
        assert result.exit_code == 0, result.stderr
        raw = golden_raw("debug_20")
        assert b"".join(stamp.packets) == raw
        assert bytes(stamp.received) == b"BS2\x00" + raw + b"\x00"
    finally:
        stamp.close()


def _ide_style_session(port: serial.SerialBase, raw: bytes, sign_off: bool) -> bytes:
    """Parallax-IDE's order (protocol.md 2): setBreak; flush; DTR off; DTR on; 60 ms; clearBreak;
    flush; then ~130 ms before 'B'.  Modem-line errors (pty) are ignored, as the spec says."""

    def dtr(level: bool) -> None:
        try:
            port.dtr = level
        except OSError:
            pass

    port.break_condition = True
    port.reset_input_buffer()
    dtr(False)
    dtr(True)
    time.sleep(0.06)
    port.break_condition = False
    port.reset_input_buffer()
    time.sleep(0.13)
    for byte, reply in ((0x42, 0xBE), (0x53, 0xAD), (0x32, 0xCE)):
        port.write(bytes([byte]))
        assert port.read(2) == bytes([byte, reply])
    port.write(b"\x00")
    version = port.read(2)
    for i in range(0, len(raw), 18):
        port.write(raw[i : i + 18])
        assert port.read(19) == raw[i : i + 18] + b"\x00"
    if sign_off:
        port.write(b"\x00")
        assert port.read(1) == b"\x00"
    return version


def test_ide_style_host_against_bs2sim() -> None:
    register_url_handlers()
    raw = golden_raw("debug_20")
    port = serial.serial_for_url("bs2sim://ide?instant", timeout=wall(5))
    try:
        assert _ide_style_session(port, raw, sign_off=True) == b"\x00\x10"
    finally:
        port.close()
    assert protocol_bs2sim.stamps.get("ide").packets_received == split_packets(raw)


def test_stampbc_style_host_without_sign_off() -> None:
    """No 0x00 at the end (SBL): the program still ends up in EEPROM and runs after idle."""
    from stampgen.bridge.virtual import SIGNOFF_IDLE_S

    register_url_handlers()
    raw = golden_raw("debug_20")
    port = serial.serial_for_url("bs2sim://sbl?instant", timeout=wall(5))
    try:
        _ide_style_session(port, raw, sign_off=False)
        stamp = protocol_bs2sim.stamps.get("sbl")
        assert stamp.state.name == "WAIT_PKT"
        # Wait for the event (the program runs), not for a guess at when it happens.
        deadline = time.monotonic() + wall(SIGNOFF_IDLE_S + 30)
        while stamp.state.name == "WAIT_PKT" and time.monotonic() < deadline:
            port.in_waiting  # noqa: B018 - polling lets the virtual Stamp's clock act
            time.sleep(0.05)
        assert stamp.state.name == "RUNNING"
    finally:
        port.close()


@needs_pty
def test_ide_style_host_against_our_pty_server() -> None:
    from stampgen.bridge import servers
    from stampgen.bridge.virtual import BOOT_WINDOW_PTY_S, VirtualStamp

    stamp = VirtualStamp(paced=True, boot_window_s=BOOT_WINDOW_PTY_S, runner_factory=lambda i: None)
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
        deadline = time.monotonic() + wall(30)
        while not paths and time.monotonic() < deadline:
            time.sleep(0.02)
        raw = golden_raw("boebot_maneuvers")
        port = serial.Serial(paths[0], 9600, timeout=wall(5))
        try:
            assert _ide_style_session(port, raw, sign_off=True) == b"\x00\x10"
        finally:
            port.close()
        assert stamp.packets_received == split_packets(raw)
    finally:
        done.set()
        server.join(wall(10))



def test_named_bs2sim_ports_share_one_stamp_through_the_registry() -> None:
    """`bs2sim://NAME` opens the registry's Stamp of that name; `forget` starts afresh and an
    unnamed port is never kept."""
    register_url_handlers()
    registry = protocol_bs2sim.stamps
    registry.forget("reg")
    first = serial.serial_for_url("bs2sim://reg?instant", timeout=0)
    second = serial.serial_for_url("bs2sim://reg?instant", timeout=0)
    try:
        assert first.stamp is second.stamp is registry.get("reg")
        registry.forget("reg")
        assert registry.get("reg") is None
        third = serial.serial_for_url("bs2sim://reg?instant", timeout=0)
        assert third.stamp is not first.stamp and registry.get("reg") is third.stamp
        third.close()
        unnamed = serial.serial_for_url("bs2sim://?instant", timeout=0)
        assert registry.get("") is None and unnamed.stamp is not first.stamp
        unnamed.close()
    finally:
        first.close()
        second.close()
        registry.forget("reg")

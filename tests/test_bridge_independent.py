"""Both halves against implementations written from ../shared/spec/protocol.md alone.

Nothing in the two classes below imports stampgen: they are what another team would write
from the document, each rule tagged with its section.

* `IndependentDownloader` (sections 2, 3, 4.2-4.4, 8) is pointed at our `stampgen virtual-stamp`
  in a separate process, over a pty (paced, the default) and over RFC 2217, for a BS2 and for a
  multi-slot BS2sx it has to find by probing.
* `StrictStamp` (section 8's state machine, to the letter) serves a pty in packet mode, so it
  sees resets as TIOCPKT_FLUSHREAD (and answers each with three reflected-break 0x00 bytes,
  *after* the host's flush), goes MUTE on any unexpected byte, replies a little late and
  records every protocol violation: a byte sent before its reply came (section 1: host strictly
  stop-and-wait), a flush outside a reset, a wrong line speed.  Our `stampgen flash` and
  `stampgen identify` run against it as subprocesses.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import serial
from conftest import wall
from test_bridge_e2e import virtual_stamp  # the e2e helper: starts it, always kills it

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CORPUS = SHARED / "corpus"
CLI = [sys.executable, "-c", "from stampgen.cli import main; main()"]
needs_pty = pytest.mark.skipif(os.name != "posix", reason="pseudo-terminals are POSIX only")


def golden(name: str) -> bytes:
    return bytes.fromhex(json.loads((CORPUS / f"{name}.json").read_text())["packet_bytes"])


# ---- an independent downloader ------------------------------------------------------------------
class DownloadFailed(Exception):
    pass


class IndependentDownloader:
    """A host written from protocol.md; `port` is any pyserial URL or device."""

    # Section 4.4 gives 200-250 ms per ID exchange and 4.2 1 s per packet, for a real Stamp.
    # This host talks to a virtual Stamp in another process on a possibly loaded machine, so it
    # waits longer: a timeout only decides when a failure is declared (it costs time only in
    # the BS2sx probing below, where the BS2 and BS2e queries get no reply).
    T_ID = wall(0.5)
    T_PKT = wall(2.0)
    # section 3.1/3.2: query -> accepted replies (reply = query + minor version; lower = 24-pin)
    MODELS = [
        ("BS2", b"BS2"),
        ("BS2e", b"e"),
        ("BS2sx", b"X"),
        ("BS2p", b"P"),
        ("BS2pe", b"I"),
        ("BS2px", b"T"),
    ]

    def __init__(self, port: str) -> None:
        self.ser = serial.serial_for_url(port, baudrate=9600, timeout=self.T_ID)  # section 1

    def close(self) -> None:
        self._dtr(False)  # section 4.4: DTR must end deasserted
        self.ser.close()

    def _dtr(self, level: bool) -> None:
        try:
            self.ser.dtr = level
        except OSError:  # section 8: a pty has no DTR (ENOTTY)
            pass

    def reset(self) -> None:
        """Section 2, steps 1-7, with the minimum times."""
        self._dtr(False)
        time.sleep(0.005)
        self._dtr(True)
        self.ser.break_condition = True
        time.sleep(0.002)
        self._dtr(False)
        time.sleep(0.036)
        self.ser.break_condition = False
        time.sleep(0.020)
        self.ser.reset_input_buffer()

    def _exchange(self, byte: int) -> int | None:
        """Write one byte, read echo + one reply (section 3); None when no valid echo+reply."""
        self.ser.write(bytes([byte]))
        got = self.ser.read(2)
        if len(got) != 2 or got[0] != byte:
            return None
        return got[1]

    def identify(self) -> tuple[str, str]:
        """Section 4.4: for each model a fresh reset, then its ID bytes; (model, version)."""
        for name, query in self.MODELS:
            self.reset()
            if name == "BS2":
                if all(self._exchange(b) == (256 - b) & 0xFF for b in query):
                    version = self._exchange(0x00)
                    if version is not None:
                        return name, f"{version >> 4}.{version & 0x0F}"  # BCD, section 3.1
                continue
            reply = self._exchange(query[0])
            minor = None if reply is None else (reply & ~0x20) - (query[0] & ~0x20)
            if minor is not None and 0 <= minor < 8:  # either case: 24- or 40-pin module
                return name, f"1.{minor}"
        raise DownloadFailed("no stamp or unable to identify")

    def download(self, packets: bytes, slot: int = 0) -> tuple[str, str]:
        model = self.identify()
        if model[0] != "BS2":  # section 3.3: slot byte, echo only
            self.ser.write(bytes([slot]))
            if self.ser.read(1) != bytes([slot]):
                raise DownloadFailed("slot byte not echoed")
        self.ser.timeout = self.T_PKT
        for i in range(0, len(packets), 18):  # section 4.2: stop-and-wait, 18 echo + 1 ACK
            packet = packets[i : i + 18]
            self.ser.write(packet)
            got = self.ser.read(19)
            if got[:18] != packet:
                raise DownloadFailed(f"line error in packet {i // 18 + 1}: {got.hex()}")
            if got[18:] != b"\x00":
                raise DownloadFailed(f"packet {i // 18 + 1} not acknowledged: {got[18:].hex()}")
        self.ser.write(b"\x00")  # section 4.3: sign-off; its echo is hardware, so insist on it
        if self.ser.read(1) != b"\x00":
            raise DownloadFailed("sign-off not echoed")
        return model

    def listen(self, expected: bytes, limit: float) -> bytes:
        """Section 4.3: be ready for the program's output right after the sign-off; read until
        `expected` has come, giving up after `limit` seconds."""
        end = time.monotonic() + limit
        out = bytearray()
        self.ser.timeout = 0.05
        while expected not in out and time.monotonic() < end:
            out += self.ser.read(256)
        return bytes(out)


@needs_pty
def test_independent_downloader_against_our_paced_pty_stamp() -> None:
    pytest.importorskip("stampgen.vm.machine")
    with virtual_stamp("--pty") as (port, _):
        host = IndependentDownloader(port)
        try:
            assert host.download(golden("debug_20")) == ("BS2", "1.0")
            expected = b"Value: 0\rbA = 0\r"  # DEBUG output after sign-off
            assert host.listen(expected, wall(30)) == expected
        finally:
            host.close()


def test_independent_downloader_against_our_rfc2217_stamp() -> None:
    pytest.importorskip("stampgen.vm.machine")
    with virtual_stamp("--rfc2217", "0") as (url, _):
        host = IndependentDownloader(url)
        try:
            assert host.download(golden("debug_20")) == ("BS2", "1.0")
            expected = b"Value: 0\rbA = 0\r"
            assert host.listen(expected, wall(30)) == expected
        finally:
            host.close()


@needs_pty
def test_independent_downloader_finds_a_bs2sx_by_probing_and_fills_its_slot(
    tmp_path: Path,
) -> None:
    """It probes BS2 ('B') and BS2e ('e') first, each after a reset; our BS2sx must stay quiet
    to those and answer 'X'.  The slot is checked in the EEPROM file the Stamp keeps."""
    raw = golden("boebot_maneuvers")
    ee = tmp_path / "sx.eeprom"
    with virtual_stamp("--pty", "--model", "BS2sx", "--eeprom", str(ee)) as (port, server):
        host = IndependentDownloader(port)
        try:
            assert host.download(raw, slot=3) == ("BS2sx", "1.0")
        finally:
            host.close()
        server.wait_for_log("packets written to EEPROM")
    eeprom = ee.read_bytes()
    for i in range(0, len(raw), 18):
        block = raw[i] - 0x80
        assert eeprom[3 * 2048 + block * 16 : 3 * 2048 + block * 16 + 16] == raw[i + 1 : i + 17]


# ---- an independent, strict virtual Stamp -------------------------------------------------------
class StrictStamp(threading.Thread):
    """Section 8's state machine on a pty master in packet mode; `violations` lists every
    protocol breach by the host.  `model` "BS2" or "BS2e" (one ID char, slot byte)."""

    REPLY_DELAY = 0.003  # firmware latency before a reply byte
    ACK_DELAY = 0.008  # EEPROM page write before the ACK (section 6: a few ms)
    REFLECTED = 3  # 0x00 bytes sent on each reset ("emit 0-3 bytes 0x00 (reflected break)")

    def __init__(self, model: str = "BS2") -> None:
        super().__init__(daemon=True)
        import pty
        import termios
        import tty

        self.termios = termios
        self.model = model
        self.master, self.slave = pty.openpty()
        tty.setraw(self.slave)
        import fcntl

        fcntl.ioctl(self.master, termios.TIOCPKT, b"\x01\x00\x00\x00")
        self.path = os.ttyname(self.slave)
        self.state = "RUNNING"
        self.violations: list[str] = []
        self.packets: list[bytes] = []
        self.resets = 0
        self.slot: int | None = None
        self.signed_off = 0
        self._id = 0
        self._packet = bytearray()
        self._reply: tuple[float, bytes] | None = None  # (due, bytes) not yet sent
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.is_set():
            timeout = 0.05
            if self._reply is not None:
                timeout = max(0.0, self._reply[0] - time.monotonic())
            ready, _, _ = select.select([self.master], [], [], timeout)
            if self._reply is not None and time.monotonic() >= self._reply[0] and not ready:
                os.write(self.master, self._reply[1])
                self._reply = None
            if not ready:
                continue
            try:
                chunk = os.read(self.master, 1024)
            except OSError:
                continue
            if chunk[0] != 0:  # a control byte: FLUSHREAD = the host's reset (section 8)
                if chunk[0] & self.termios.TIOCPKT_FLUSHREAD:
                    if self.state == "WAIT_PKT" and self.packets:
                        self.violations.append("RX flush in the middle of a download")
                    self.resets += 1
                    self.state, self._reply, self._packet = "WAIT_ID", None, bytearray()
                    self._id = 0
                    os.write(self.master, b"\x00" * self.REFLECTED)  # section 8's choice
                continue
            for byte in chunk[1:]:
                self._byte(byte)

    def _byte(self, byte: int) -> None:
        if self._reply is not None:
            self.violations.append(
                f"byte 0x{byte:02X} sent before the reply in state {self.state} (collision)"
            )
            self._reply = None
            self.state = "MUTE"
        os.write(self.master, bytes([byte]))  # the hardware echo, always
        speed = self.termios.tcgetattr(self.slave)[4]
        if self.state != "RUNNING" and speed != self.termios.B9600:
            self.violations.append(f"host line speed {speed} is not 9600")
        later = time.monotonic() + self.REPLY_DELAY
        if self.state == "WAIT_ID" and self.model == "BS2":
            if self._id < 3 and byte == b"BS2"[self._id]:
                self._reply = (later, bytes([(256 - byte) & 0xFF]))
                self._id += 1
            elif self._id == 3 and byte == 0x00:
                self._reply = (later, b"\x10")
                self.state = "WAIT_PKT"
            else:
                self.state = "MUTE"
        elif self.state == "WAIT_ID":  # BS2e
            if byte == ord("e"):
                self._reply = (later, b"e")
                self.state = "WAIT_SLOT"
            else:
                self.state = "MUTE"
        elif self.state == "WAIT_SLOT":
            self.slot, self.state = (byte, "WAIT_PKT") if byte < 8 else (None, "MUTE")
        elif self.state == "WAIT_PKT":
            if self._packet or byte >= 0x80:
                self._packet.append(byte)
                if len(self._packet) == 18:
                    ok = sum(self._packet) % 256 == 0
                    if ok:
                        self.packets.append(bytes(self._packet))
                    self._reply = (time.monotonic() + self.ACK_DELAY, b"\x00" if ok else b"\x01")
                    self._packet = bytearray()
            elif byte == 0x00:
                self.signed_off += 1
                self.state = "RUNNING"
            else:
                self.state = "MUTE"

    def close(self) -> None:
        self._halt.set()
        self.join(wall(10))
        os.close(self.master)
        os.close(self.slave)


def stampgen(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, timeout=wall(90))


@pytest.fixture
def strict_stamp(request: pytest.FixtureRequest):  # type: ignore[no-untyped-def]
    stamp = StrictStamp(getattr(request, "param", "BS2"))
    stamp.start()
    yield stamp
    stamp.close()


@needs_pty
@pytest.mark.parametrize("name", ["boebot_maneuvers", "debug_20"])
def test_our_flash_against_a_strict_independent_stamp(strict_stamp: StrictStamp, name: str) -> None:
    result = stampgen("flash", str(CORPUS / f"{name}.json"), "--port", strict_stamp.path)
    assert result.returncode == 0, result.stderr.decode()
    assert strict_stamp.violations == []
    assert b"".join(strict_stamp.packets) == golden(name)  # byte-identical to the corpus
    assert strict_stamp.signed_off == 1 and strict_stamp.state == "RUNNING"
    # Serial.open()'s flush, then our reset sequence's: two (one if the pty merged them).
    assert strict_stamp.resets in (1, 2)


@needs_pty
def test_our_identify_against_a_strict_independent_stamp(strict_stamp: StrictStamp) -> None:
    result = stampgen("identify", "--port", strict_stamp.path)
    assert result.returncode == 0, result.stderr.decode()
    assert result.stdout.decode().startswith("BS2 firmware 1.0")
    assert strict_stamp.violations == [] and strict_stamp.signed_off == 1


@needs_pty
@pytest.mark.parametrize("strict_stamp", ["BS2e"], indirect=True)
def test_our_flash_refuses_and_then_serves_a_strict_bs2e(strict_stamp: StrictStamp) -> None:
    image = str(CORPUS / "debug_20.json")
    refused = stampgen("flash", image, "--port", strict_stamp.path)
    assert refused.returncode == 23, refused.stderr.decode()
    assert b"is a BS2e firmware 1.0, but" in refused.stderr and strict_stamp.packets == []
    flashed = stampgen(
        "flash", image, "--port", strict_stamp.path, "--stamp", "BS2e", "--slot", "3"
    )
    assert flashed.returncode == 0, flashed.stderr.decode()
    assert strict_stamp.violations == [] and strict_stamp.slot == 3
    assert b"".join(strict_stamp.packets) == golden("debug_20")

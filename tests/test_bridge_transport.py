"""SerialLink on a recording port: the reset sequence of protocol.md 2, and what the host does
to the lines during a whole session (the virtual Stamp behind it is bs2sim, instant)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import serial

from stampgen.bridge import session
from stampgen.bridge.image import load
from stampgen.bridge.transport import SerialLink, register_url_handlers

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"


class Recorder:
    """Wraps a pyserial port; records (time, what, value) for line changes, flushes and writes."""

    def __init__(self, port: serial.SerialBase) -> None:
        object.__setattr__(self, "_port", port)
        object.__setattr__(self, "events", [])

    def _log(self, what: str, value: object = None) -> None:
        self.events.append((time.monotonic(), what, value))

    def __setattr__(self, name: str, value: Any) -> None:
        if name in ("dtr", "rts", "break_condition"):
            self._log(name, value)
        setattr(self._port, name, value)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._port, name)

    def open(self) -> None:
        self._log("open")
        self._port.open()

    def reset_input_buffer(self) -> None:
        self._log("flush")
        self._port.reset_input_buffer()

    def write(self, data: bytes) -> int:
        self._log("write", bytes(data))
        return self._port.write(data)

    def read(self, size: int = 1) -> bytes:
        self._log("read", size)
        return self._port.read(size)


def recording_link(url: str = "bs2sim://?instant") -> tuple[SerialLink, Recorder, dict]:
    register_url_handlers()
    made: dict[str, Any] = {}

    def opener(port: str, **kwargs: Any) -> Recorder:
        made.update(kwargs)
        made["recorder"] = Recorder(serial.serial_for_url(url, **kwargs))
        return made["recorder"]

    link = SerialLink("PORT", opener=opener)
    return link, made["recorder"], made


def test_open_is_exclusive_8n1_with_dtr_low_before_open() -> None:
    link, rec, kwargs = recording_link()
    link.close()
    assert kwargs["exclusive"] is True and kwargs["do_not_open"] is True
    assert (kwargs["baudrate"], kwargs["bytesize"], kwargs["parity"], kwargs["stopbits"]) == (
        9600,
        8,
        "N",
        1,
    )
    whats = [(w, v) for _, w, v in rec.events]
    assert whats.index(("dtr", False)) < whats.index(("open", None))  # so opening cannot reset
    assert whats[-1] == ("dtr", False)  # closed with DTR low (protocol.md 7)


def test_reset_sequence_order_and_minimum_times() -> None:
    """protocol.md 2: DTR low first; BREAK and DTR high; >= 2 ms; DTR low; BREAK kept >= 36 ms;
    BREAK cleared; ~20 ms; RX flush.  time.sleep never returns early, so these cannot flake."""
    link, rec, _ = recording_link()
    rec.events.clear()
    link.reset()
    link.close()
    seq = [(w, v) for _, w, v in rec.events]
    assert seq[:6] == [
        ("dtr", False),
        ("break_condition", True),
        ("dtr", True),
        ("dtr", False),
        ("break_condition", False),
        ("flush", None),
    ]
    t = [when for when, _, _ in rec.events]
    assert t[3] - t[2] >= 0.002  # ATN pulse inside the BREAK
    assert t[4] - t[3] >= 0.036  # BREAK held after ATN is released
    assert t[5] - t[4] >= 0.020  # relax before flushing the reflected break


def test_monitor_reset_flushes_before_the_pulse() -> None:
    """monitor --reset: the program restarts on the DTR pulse and may talk at once, so the RX
    flush comes first (issue 9: after the pulse, over RFC 2217 under load, it ate the output)."""
    link, rec, _ = recording_link()
    rec.events.clear()
    link.pulse_reset()
    link.close()
    seq = [(w, v) for _, w, v in rec.events]
    assert seq[:3] == [("flush", None), ("dtr", True), ("dtr", False)]
    assert ("flush", None) not in seq[1:]


def test_a_flash_flushes_only_inside_resets_and_ends_with_dtr_low() -> None:
    """On a pty a flush *is* the reset signal (protocol.md 8), so the host must never flush
    between packets; and every packet must be written whole, then read back as echo + ACK."""
    doc = json.loads((CORPUS / "boebot_maneuvers.json").read_text())
    raw = bytes.fromhex(doc["packet_bytes"])
    link, rec, _ = recording_link()
    rec.events.clear()
    with link:
        result = session.flash_on(link, load(CORPUS / "boebot_maneuvers.json"))
    assert result.signed_off
    seq = [(w, v) for _, w, v in rec.events]
    flushes = [i for i, (w, _) in enumerate(seq) if w == "flush"]
    assert len(flushes) == 1 and seq[flushes[0] - 1] == ("break_condition", False)
    writes = [v for w, v in seq if w == "write"]
    assert writes == [b"B", b"S", b"2", b"\x00"] + [
        raw[i : i + 18] for i in range(0, len(raw), 18)
    ] + [b"\x00"]
    assert seq[-1] == ("dtr", False)


def test_zero_timeout_read_never_waits_on_the_port() -> None:
    link, rec, _ = recording_link()
    rec.events.clear()
    assert link.read(4, 0.0) == b""  # nothing waiting: the port's blocking read is not called
    assert [w for _, w, _ in rec.events] == []
    link.close()

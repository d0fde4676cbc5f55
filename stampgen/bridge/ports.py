"""Finding the Stamp's port: listing, marking likely adapters, choosing when --port is omitted."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from stampgen.bridge.errors import BridgeValueError
from stampgen.errors import literal

ENV_PORT = "STAMPGEN_PORT"
#: USB serial chips a Boe-Bot is usually connected through.  FTDI (0403) is what Parallax's own
#: USB boards and the USB2SER adapter use; the others are common DB9 adapters.
LIKELY_VIDS = {0x0403: "FTDI"}
OTHER_USB_SERIAL = {0x067B: "Prolific", 0x1A86: "WCH CH340", 0x10C4: "Silicon Labs CP210x"}


@dataclass(frozen=True)
class PortInfo:
    device: str
    description: str
    vid: int | None
    pid: int | None
    manufacturer: str | None = None

    @property
    def vid_pid(self) -> str:
        return (
            f"{self.vid:04X}:{self.pid:04X}"
            if self.vid is not None and self.pid is not None
            else ""
        )

    @property
    def likely(self) -> bool:
        """A Parallax board or an FTDI adapter: the ones `--port` may be omitted for."""
        text = f"{self.manufacturer or ''} {self.description}".lower()
        return self.vid in LIKELY_VIDS or "parallax" in text


def list_ports(include_all: bool = False) -> list[PortInfo]:
    """Serial ports on this machine (macOS tty.* twins and Bluetooth ports skipped)."""
    from serial.tools import list_ports as lp

    ports = [
        PortInfo(p.device, p.description or "", p.vid, p.pid, p.manufacturer) for p in lp.comports()
    ]
    return sorted(filter_ports(ports, include_all), key=lambda p: p.device)


def filter_ports(
    ports: Sequence[PortInfo], include_all: bool = False, platform: str = sys.platform
) -> list[PortInfo]:
    """Drop ports no Stamp is on: macOS /dev/tty.* (use the /dev/cu.* twin, which does not wait
    for carrier), Bluetooth and debug pseudo-ports."""
    if include_all:
        return list(ports)
    kept = []
    for port in ports:
        name = port.device
        if platform == "darwin" and name.startswith("/dev/tty."):
            continue
        if "bluetooth" in name.lower() or "wlan-debug" in name.lower():
            continue
        kept.append(port)
    return kept


def describe(port: PortInfo) -> str:
    mark = "*" if port.likely else " "
    vendor = LIKELY_VIDS.get(port.vid or -1) or OTHER_USB_SERIAL.get(port.vid or -1) or ""
    extra = f"  [{port.vid_pid}{' ' + vendor if vendor else ''}]" if port.vid_pid else ""
    return f"{mark} {port.device:<24} {port.description}{extra}"


def choose_port(
    port: str | None,
    available: Sequence[PortInfo] | None = None,
    env: dict[str, str] | None = None,
    directive: str | None = None,
) -> str:
    """--port, else $STAMPGEN_PORT, else the program's {$PORT} directive, else the one likely
    adapter; otherwise a usage error. (The project file's port arrives as `port`.)"""
    if port:
        return port
    environ = os.environ if env is None else env
    if environ.get(ENV_PORT):
        return environ[ENV_PORT]
    if directive:
        return directive
    ports = list_ports() if available is None else list(available)
    likely = [p for p in ports if p.likely]
    if len(likely) == 1:
        return likely[0].device
    if not likely:
        seen = ", ".join(p.device for p in ports) or "none"
        raise BridgeValueError(
            f"no Parallax/FTDI adapter found (serial ports: {literal(seen)}); give {{port}} "
            f"PORT or set {ENV_PORT}", name="port", names=("port",)
        )
    names = ", ".join(p.device for p in likely)
    raise BridgeValueError(
        f"several likely Stamp ports ({literal(names)}); choose one with {{port}} PORT or set "
        f"{ENV_PORT}", name="port", names=("port",)
    )


def port_advice(port: str, platform: str = sys.platform) -> str | None:
    """A one-line hint for port names that are known to misbehave, or None."""
    if platform == "darwin" and port.startswith("/dev/tty."):
        return (
            f"{port} waits for carrier on macOS and may hang; use "
            f"/dev/cu.{port[len('/dev/tty.') :]} instead"
        )
    return None

"""Whole sessions, as the CLI runs them: identify, flash (and hand the open port to the monitor).

These are plain functions so scripts can call them; the click layer only parses options.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from stampgen.bridge import errors, protocol
from stampgen.bridge.image import FlashImage, load
from stampgen.bridge.transport import ResetTiming, SerialLink


@dataclass(frozen=True)
class Timeouts:
    """Per-exchange timeouts; the defaults follow the hosts in protocol.md 4.2 / 5."""

    id_s: float = 0.25  # per ID byte (BS2PROG 200 ms, SBL 250 ms)
    packet_s: float = 1.0  # silence allowed in a packet's echo + ACK (BS2PROG: 1 s a packet)
    attempts: int = 3  # identification rounds


class ProgressBar:
    """Packets and bytes; redrawn in place on a terminal, silent otherwise (the summary says it)."""

    def __init__(self, stream: TextIO | None = None, enabled: bool = True, width: int = 30) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled and getattr(self.stream, "isatty", lambda: False)()
        self.width = width
        self._drawn = False

    def __call__(self, packets: int, total_packets: int, sent: int, total_bytes: int) -> None:
        if not self.enabled:
            return
        filled = self.width * packets // max(1, total_packets)
        bar = "#" * filled + "." * (self.width - filled)
        self.stream.write(
            f"\r[{bar}] {packets}/{total_packets} packets  {sent}/{total_bytes} bytes"
        )
        self.stream.flush()
        self._drawn = True

    def done(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False


@dataclass(frozen=True)
class FlashResult:
    image: FlashImage
    identity: protocol.Identity
    seconds: float
    download_seconds: float
    signed_off: bool


def identify_on(
    link: SerialLink,
    *,
    target: protocol.Model | None,
    timeouts: Timeouts,
    note: Callable[[str], None] | None = None,
) -> protocol.Identity:
    """Identification with retries; `note` hears about each failed round before the retry."""

    def on_retry(attempt: int, failure: protocol.BridgeFailure) -> None:
        if note is not None:
            note(f"identification attempt {attempt} failed ({failure.error.message}); retrying")

    try:
        return protocol.identify(
            link,
            target=target,
            attempts=timeouts.attempts,
            timeout=timeouts.id_s,
            on_retry=on_retry,
        )
    except errors.NoEcho as exc:
        # protocol.md 5, last row: Parallax boards loop RTS back to DSR.  Unreliable on USB,
        # so it only sharpens the diagnosis of a port where nothing echoes.
        if link.loopback() is False:
            raise errors.NoEcho(
                f"{exc.message}; the DSR-RTS loopback of Parallax boards is missing too "
                "(not a Parallax board, or a bad or unplugged cable)"
            ) from None
        raise


def identify(
    port: str,
    *,
    timeouts: Timeouts = Timeouts(),
    timing: ResetTiming | None = None,
    trace: Callable[[str], None] | None = None,
    note: Callable[[str], None] | None = None,
) -> protocol.Identity:
    """Open, identify, sign off (so the Stamp goes back to running its program), close."""
    with SerialLink(port, timing=timing, trace=trace) as link:
        identity = identify_on(link, target=None, timeouts=timeouts, note=note)
        if identity.model.slots == 0:
            protocol.sign_off(link, timeouts.id_s)
        return identity


def flash_on(
    link: SerialLink,
    image: FlashImage,
    *,
    slot: int = 0,
    timeouts: Timeouts = Timeouts(),
    progress: protocol.ProgressFn | None = None,
    note: Callable[[str], None] | None = None,
) -> FlashResult:
    """Identify (refusing another model), download every packet, sign off."""
    start = time.monotonic()
    identity = identify_on(link, target=image.model, timeouts=timeouts, note=note)
    if identity.model != image.model:
        raise errors.WrongModel(
            f"wrong module: the Stamp on {link.port} is a {identity.describe()}, but "
            f"{image.origin} is for the {image.model.name}; not downloading"
        )
    begin = time.monotonic()
    protocol.download(
        link, identity, image.packets, slot=slot, timeout=timeouts.packet_s, progress=progress
    )
    download_seconds = time.monotonic() - begin
    # The sign-off's echo gets a packet's patience: it is not retried, and a virtual Stamp on a
    # loaded machine can be later than an ID byte's 250 ms (a real echo is instant either way).
    signed = protocol.sign_off(link, max(timeouts.id_s, timeouts.packet_s))
    return FlashResult(image, identity, time.monotonic() - start, download_seconds, signed)


def flash(
    path: str | Path,
    port: str,
    *,
    stamp: protocol.Model | None = None,
    slot: int = 0,
    timeouts: Timeouts = Timeouts(),
    timing: ResetTiming | None = None,
    progress: protocol.ProgressFn | None = None,
    trace: Callable[[str], None] | None = None,
    note: Callable[[str], None] | None = None,
) -> FlashResult:
    """Load `path` (before touching the port, so a bad file fails fast), then flash it."""
    image = load(path, stamp)
    with SerialLink(port, timing=timing, trace=trace) as link:
        return flash_on(link, image, slot=slot, timeouts=timeouts, progress=progress, note=note)

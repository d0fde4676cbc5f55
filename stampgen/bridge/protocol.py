"""The BS2-family download protocol, host side, with no I/O of its own.

Everything here talks to a `Link` (reset, write, read-with-timeout, set_baud).  The real link is
`stampgen.bridge.transport.SerialLink` on pyserial; the tests drive these functions with scripted
bytes or with the virtual Stamp's core in memory, so the protocol logic is tested without a port.

Wire facts (protocol.md sections 2-4): every byte the host sends comes straight back (hardware
echo) and is followed by at most one reply byte; the host is strictly stop-and-wait.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from stampgen.bridge import errors

PACKET_SIZE = 18
ACK_OK = 0x00
NAK_CHECKSUM = 0x01
NAK_EEPROM = 0x02
SIGN_OFF = 0x00
#: Bytes of line noise tolerated before the echo of the first ID byte (the reflected break).
MAX_JUNK_AFTER_RESET = 8


@dataclass(frozen=True)
class Model:
    """One BS2-family module as the downloader sees it."""

    name: str
    module: int  # the tokenizer's TTargetModule code (2 = BS2)
    id_bytes: bytes  # what the host sends to identify it
    baud: int
    slots: int  # 0: no slot byte (BS2); else program slots 0..slots-1
    #: non-BS2 models: reply byte -> (variant, version)
    replies: dict[int, tuple[str, str]] = field(default_factory=dict)

    @property
    def eeprom_size(self) -> int:
        """Bytes per program slot (each slot is one 2 KB image on every model)."""
        return 2048

    @property
    def max_packets(self) -> int:
        return self.eeprom_size // 16


def _replies(
    base: int, variants: Sequence[tuple[int, str]], count: int
) -> dict[int, tuple[str, str]]:
    """Reply = ID char + minor version (protocol.md 3.2 rule); one entry per (offset, variant)."""
    table: dict[int, tuple[str, str]] = {}
    for offset, variant in variants:
        for minor in range(count):
            table[base + offset + minor] = (variant, f"1.{minor}")
    return table


BS2 = Model("BS2", 2, b"BS2", 9600, 0)
BS2E = Model("BS2e", 3, b"e", 9600, 8, _replies(ord("e"), [(0, "BS2e")], 3))
BS2SX = Model("BS2sx", 4, b"X", 9600, 8, _replies(ord("X"), [(0, "BS2sx")], 4))
BS2P = Model("BS2p", 5, b"P", 9600, 8, _replies(ord("P"), [(0, "BS2p40"), (0x20, "BS2p24")], 8))
BS2PE = Model("BS2pe", 6, b"I", 9600, 8, _replies(ord("I"), [(0, "BS2pe40"), (0x20, "BS2pe24")], 5))
BS2PX = Model(
    "BS2px", 7, b"T", 19200, 8, _replies(ord("T"), [(0, "BS2px40"), (0x20, "BS2px24")], 1)
)

#: Probe order when the target is unknown (the Parallax editor's order, BS2px last).
MODELS: tuple[Model, ...] = (BS2, BS2E, BS2SX, BS2P, BS2PE, BS2PX)


def model_by_name(name: str) -> Model:
    """Look a model up by name, case-insensitively ('bs2', 'BS2sx')."""
    for model in MODELS:
        if model.name.lower() == name.strip().lower():
            return model
    allowed = ", ".join(m.name for m in MODELS)
    raise errors.BridgeValueError(f"unknown Stamp model {name!r} (allowed: {allowed})",
                                  value=name)


def model_by_module(module: int | str) -> Model:
    """Map the tokenizer's module code (2 = BS2) or a module name to a Model."""
    if isinstance(module, str):
        return model_by_name(module)
    for model in MODELS:
        if model.module == module:
            return model
    raise errors.BridgeValueError(f"unknown target module code {module}", value=module)


def bs2_challenge_reply(byte: int) -> int:
    """The BS2 answers 'B', 'S', '2' with their two's complement (0xBE, 0xAD, 0xCE)."""
    return (256 - byte) & 0xFF


def bcd_version(byte: int) -> str | None:
    """BS2 firmware version byte in BCD: 0x10 -> '1.0'; None if a nibble is not a digit."""
    hi, lo = byte >> 4, byte & 0x0F
    if hi > 9 or lo > 9:
        return None
    return f"{hi}.{lo}"


@dataclass(frozen=True)
class Identity:
    """What identification found: model, variant (e.g. BS2p24) and firmware version."""

    model: Model
    variant: str
    version: str
    reply: int

    def describe(self) -> str:
        return f"{self.variant} firmware {self.version}"


class Link(Protocol):
    """The I/O a protocol session needs; implemented by SerialLink and by test doubles."""

    def reset(self) -> None:
        """Attention sequence (DTR pulse inside a BREAK) and RX flush, protocol.md section 2."""

    def write(self, data: bytes) -> None:
        """Send bytes."""

    def read(self, n: int, timeout: float) -> bytes:
        """Up to `n` bytes; fewer only if `timeout` seconds pass first.  A `timeout` of 0 never
        waits: it returns what has already arrived."""
        ...

    def set_baud(self, baud: int) -> None:
        """Line speed for the next exchange (19200 for the BS2px, else 9600)."""


def hexb(data: Iterable[int]) -> str:
    return " ".join(f"{b:02X}" for b in data)


def printable(byte: int) -> str:
    """'B' (0x42) for messages; non-printables as hex only."""
    return f"{chr(byte)!r} (0x{byte:02X})" if 32 < byte < 127 else f"0x{byte:02X}"


class ProbeStatus(enum.Enum):
    MATCH = "match"
    NO_ECHO = "no echo"
    NO_REPLY = "no reply"
    MISMATCH = "wrong reply"
    NOISE = "line noise"
    SURPLUS = "more bytes than one reply"
    UNKNOWN_FIRMWARE = "unknown firmware"


@dataclass(frozen=True)
class Probe:
    """Outcome of trying one model once (after its own reset)."""

    model: Model
    status: ProbeStatus
    sent: int = 0  # the ID byte whose exchange decided the outcome
    reply: int | None = None
    junk: bytes = b""
    identity: Identity | None = None


def _read_echo(link: Link, byte: int, timeout: float, skip_junk: bool) -> tuple[bool, bytes]:
    """Read the echo of `byte`; right after a reset, skip a few stray bytes (reflected break)."""
    junk = bytearray()
    while True:
        got = link.read(1, timeout)
        if not got:
            return False, bytes(junk)
        if got[0] == byte:
            return True, bytes(junk)
        if not skip_junk or len(junk) >= MAX_JUNK_AFTER_RESET:
            junk += got
            return False, bytes(junk)
        junk += got


def read_while_talking(link: Link, n: int, idle: float) -> bytes:
    """Up to `n` bytes, giving up only after `idle` seconds in which nothing came.

    A real Stamp's echo is a resistor and its ACK follows a few ms of EEPROM write, so a line
    that goes quiet for `idle` is a fault wherever it happens; but one total limit per packet
    also fails a host or a virtual Stamp that is merely slow to be scheduled (seen: "echo
    stopped after 1 of 18 bytes within 1 s" on a loaded machine, the rest on its way)."""
    got = bytearray()
    while len(got) < n:
        more = link.read(n - len(got), idle)  # fewer than asked only after `idle` seconds
        if not more:
            break
        got += more
    return bytes(got)


def _surplus(link: Link) -> bytes:
    """Bytes already waiting beyond the one expected (a zero-timeout read never waits).

    protocol.md 5: more bytes than expected is an ordinary failure ("Board did not respond"),
    never a success: each byte the host sends gets its echo and at most one reply."""
    return link.read(MAX_JUNK_AFTER_RESET, 0.0)


def probe(link: Link, model: Model, timeout: float) -> Probe:
    """Reset, then send the model's ID bytes one at a time, each time reading echo then reply."""
    link.set_baud(model.baud)
    link.reset()
    for index, byte in enumerate(model.id_bytes):
        link.write(bytes([byte]))
        echoed, junk = _read_echo(link, byte, timeout, skip_junk=index == 0)
        if not echoed:
            noisy = len(junk) > MAX_JUNK_AFTER_RESET or (index > 0 and junk)
            status = ProbeStatus.NOISE if noisy else ProbeStatus.NO_ECHO
            return Probe(model, status, byte, junk=junk)
        reply = link.read(1, timeout)
        if not reply:
            return Probe(model, ProbeStatus.NO_REPLY, byte)
        extra = _surplus(link)
        if extra:
            return Probe(model, ProbeStatus.SURPLUS, byte, reply[0], junk=extra)
        if model.slots == 0:  # BS2 challenge/response
            if reply[0] != bs2_challenge_reply(byte):
                return Probe(model, ProbeStatus.MISMATCH, byte, reply[0])
        else:
            decoded = model.replies.get(reply[0])
            if decoded is None:
                status = ProbeStatus.MISMATCH
                if _same_family(byte, reply[0]):
                    status = ProbeStatus.UNKNOWN_FIRMWARE  # e.g. a BS2sx v1.5 would answer ']'
                return Probe(model, status, byte, reply[0])
            variant, version = decoded
            return Probe(
                model,
                ProbeStatus.MATCH,
                byte,
                reply[0],
                identity=Identity(model, variant, version, reply[0]),
            )
    # BS2: the version request 0x00 follows the challenge.
    link.write(bytes([0x00]))
    echoed, junk = _read_echo(link, 0x00, timeout, skip_junk=False)
    if not echoed:
        return Probe(model, ProbeStatus.NOISE if junk else ProbeStatus.NO_ECHO, 0x00, junk=junk)
    reply = link.read(1, timeout)
    if not reply:
        return Probe(model, ProbeStatus.NO_REPLY, 0x00)
    extra = _surplus(link)
    if extra:
        return Probe(model, ProbeStatus.SURPLUS, 0x00, reply[0], junk=extra)
    version = bcd_version(reply[0])
    if version is None:
        return Probe(model, ProbeStatus.UNKNOWN_FIRMWARE, 0x00, reply[0])
    return Probe(
        model,
        ProbeStatus.MATCH,
        0x00,
        reply[0],
        identity=Identity(model, model.name, version, reply[0]),
    )


def probe_order(target: Model | None, models: Sequence[Model] = MODELS) -> list[Model]:
    """The target first (one reset when all is well), then the others to name a wrong module."""
    order = list(models)
    if target is not None:
        order = [target] + [m for m in order if m != target]
    return order


def identify(
    link: Link,
    *,
    target: Model | None = None,
    attempts: int = 3,
    timeout: float = 0.25,
    models: Sequence[Model] = MODELS,
    on_retry: Callable[[int, BridgeFailure], None] | None = None,
) -> Identity:
    """Probe every model (each after its own reset), `attempts` rounds (at least one); raise
    the last round's diagnosis."""
    outcome = _probe_round(link, target, models, timeout)
    for attempt in range(1, attempts):
        if isinstance(outcome, Identity):
            return outcome
        if on_retry is not None:
            on_retry(attempt, outcome)
        outcome = _probe_round(link, target, models, timeout)
    if isinstance(outcome, Identity):
        return outcome
    raise outcome.error


def _probe_round(link: Link, target: Model | None, models: Sequence[Model],
                 timeout: float) -> Identity | BridgeFailure:
    """One round: each model in turn until one answers (its identity), else the diagnosis."""
    probes: list[Probe] = []
    for model in probe_order(target, models):
        result = probe(link, model, timeout)
        if result.identity is not None:
            return result.identity
        probes.append(result)
        if result.status is ProbeStatus.NO_ECHO and not result.junk:
            break  # the echo is a resistor: no echo for one model means none for any
    return diagnose(probes)


@dataclass(frozen=True)
class BridgeFailure:
    """A diagnosis kept as data so retries can report it before raising."""

    error: errors.BridgeError


def _same_family(query: int, reply: int) -> bool:
    """Reply = ID char + minor version, upper or lower case (protocol.md 3.2): a reply a little
    above the query char (or its lowercase twin) is this model with a version we do not know."""
    return 0 <= reply - query < 16 or 0 <= reply - (query | 0x20) < 16


def diagnose(probes: Sequence[Probe]) -> BridgeFailure:
    """Turn one round of failed probes into the single most specific error (protocol.md 5)."""
    for p in probes:
        if p.status is ProbeStatus.UNKNOWN_FIRMWARE and p.model.slots == 0:
            return BridgeFailure(
                errors.UnknownFirmware(
                    f"a BS2 answered the challenge but its version byte 0x{p.reply:02X} is not a "
                    "version number (unknown firmware)"
                )
            )
        if p.status is ProbeStatus.UNKNOWN_FIRMWARE:
            return BridgeFailure(
                errors.UnknownFirmware(
                    f"the Stamp answered {printable(p.sent)} with {printable(p.reply or 0)}: "
                    f"a {p.model.name} whose reply code is not in the table (unknown firmware)"
                )
            )
    odd = [
        p
        for p in probes
        if p.status in (ProbeStatus.MISMATCH, ProbeStatus.NOISE, ProbeStatus.SURPLUS)
    ]
    if odd:
        parts = []
        for p in odd:
            if p.status is ProbeStatus.MISMATCH:
                parts.append(f"{p.model.name}: {printable(p.sent)} got reply 0x{p.reply:02X}")
            elif p.status is ProbeStatus.SURPLUS:
                parts.append(
                    f"{p.model.name}: {printable(p.sent)} got more than one reply byte "
                    f"({p.reply:02X} then {hexb(p.junk)})"
                )
            else:
                parts.append(
                    f"{p.model.name}: unexpected bytes {hexb(p.junk[:8])} instead of "
                    f"the echo of {printable(p.sent)}"
                )
        return BridgeFailure(
            errors.Unidentified(
                "no Stamp identified (every model probed, none matched): " + "; ".join(parts)
            )
        )
    if all(p.status is ProbeStatus.NO_ECHO for p in probes):
        return BridgeFailure(
            errors.NoEcho(
                "nothing echoed: no BASIC Stamp 2 module or cable on this port "
                "(check the cable and that this is the Stamp's port)"
            )
        )
    return BridgeFailure(
        errors.NoReply(
            "a Stamp echoes but does not answer: check its power supply (battery/adapter, power "
            "switch in position 1 or 2) and that the reset line is not held"
        )
    )


ProgressFn = Callable[[int, int, int, int], None]


def download(
    link: Link,
    identity: Identity,
    packets: Sequence[bytes],
    *,
    slot: int = 0,
    timeout: float = 1.0,
    progress: ProgressFn | None = None,
) -> None:
    """Send the slot byte (multi-slot models) and every packet, stop-and-wait on its ACK.

    Raises on the first packet that is not echoed exactly and acknowledged with 0x00, so a
    return means every packet was acknowledged.  `timeout` is the silence that counts as a
    fault while a packet's echo and ACK come back (see `read_while_talking`).
    """
    total_bytes = len(packets) * PACKET_SIZE
    if identity.model.slots:
        if not 0 <= slot < identity.model.slots:
            raise errors.BridgeValueError(
                f"slot {slot} out of range for the {identity.model.name} "
                f"(0..{identity.model.slots - 1})",
                name="slot", value=slot,
            )
        link.write(bytes([slot]))
        echo = link.read(1, timeout)
        if not echo:
            raise errors.PacketNoEcho(f"the slot byte {slot} was not echoed")
        if echo[0] != slot:
            raise errors.LineError(f"line error: slot byte {slot} echoed as 0x{echo[0]:02X}")
    for index, packet in enumerate(packets):
        if len(packet) != PACKET_SIZE:
            raise errors.BadImage(f"packet {index + 1} has {len(packet)} bytes, not {PACKET_SIZE}")
        where = _packet_name(index, len(packets), packet)
        link.write(bytes(packet))
        got = read_while_talking(link, PACKET_SIZE + 1, timeout)
        if len(got) < PACKET_SIZE:
            if not got:
                raise errors.PacketNoEcho(
                    f"{where}: no echo within {timeout:g} s (the Stamp stopped listening)"
                )
            raise errors.PacketNoEcho(
                f"{where}: echo stopped after {len(got)} of "
                f"{PACKET_SIZE} bytes (then nothing for {timeout:g} s)"
            )
        if got[:PACKET_SIZE] != bytes(packet):
            at = next(i for i in range(PACKET_SIZE) if got[i] != packet[i])
            raise errors.LineError(
                f"{where}: line error, byte {at} sent 0x{packet[at]:02X} but echoed 0x{got[at]:02X}"
            )
        if len(got) == PACKET_SIZE:
            raise errors.MissingAck(
                f"{where}: echoed but not acknowledged (nothing for {timeout:g} s after the echo)"
            )
        ack = got[PACKET_SIZE]
        if ack == NAK_CHECKSUM:
            raise errors.NakChecksum(
                f"{where}: the Stamp reported a communication error (NAK 0x01, checksum mismatch)"
            )
        if ack == NAK_EEPROM:
            raise errors.NakEeprom(f"{where}: the Stamp reported an EEPROM write error (NAK 0x02)")
        if ack != ACK_OK:
            raise errors.NakUnknown(f"{where}: unknown reply 0x{ack:02X} instead of the ACK 0x00")
        extra = _surplus(link)
        if extra:
            raise errors.LineError(
                f"{where}: line error, {len(extra)} unexpected byte(s) {hexb(extra)} after the "
                "ACK (a Stamp sends one reply per packet: noise or a second talker on the line)"
            )
        if progress is not None:
            progress(index + 1, len(packets), (index + 1) * PACKET_SIZE, total_bytes)


def _packet_name(index: int, count: int, packet: bytes) -> str:
    block = packet[0] - 0x80 if packet and packet[0] >= 0x80 else None
    if block is None:
        return f"packet {index + 1}/{count}"
    return f"packet {index + 1}/{count} (EEPROM ${block * 16:03X}-${block * 16 + 15:03X})"


def sign_off(link: Link, timeout: float = 0.25) -> bool:
    """Send the 0x00 that ends the session and starts the program; True if it was echoed."""
    link.write(bytes([SIGN_OFF]))
    echo = link.read(1, timeout)
    return echo == bytes([SIGN_OFF])

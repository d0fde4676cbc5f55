"""What `flash` can download, and how each input becomes the list of 18-byte packets.

Accepted inputs (decided by content, the extension only picks the PBASIC path):

* PBASIC source (`.bs2`, `.bse`, `.bsx`, `.bsp`, `.bpe`): tokenized; the `$STAMP` directive
  names the target model.
* A packets file (what `stampgen tokenize --packets FILE` writes, and the `.tok`/`.o` object
  files of stampbc/bstamp): the download packets joined end to end, 18 bytes each, every one
  with a valid checksum, addresses ascending.  Target: BS2 unless `--stamp` says otherwise.
* A 2048-byte EEPROM image (`.bin`/`.eeprom`): all 128 blocks are sent, so the Stamp ends up
  holding exactly that image (a bare image has no flags saying which blocks are in use).
* A golden-corpus JSON (`packet_bytes`, `module`), as in ../shared/corpus.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from stampgen.bridge import errors
from stampgen.bridge.protocol import BS2, PACKET_SIZE, Model, model_by_module

SOURCE_SUFFIXES = {".bs2", ".bse", ".bsx", ".bsp", ".bpe", ".bs2.txt"}
EEPROM_SIZE = 2048


def checksum(address_byte: int, data: bytes) -> int:
    """Packet checksum: all 18 bytes sum to 0 mod 256 (protocol.md 4.1)."""
    return (-(address_byte + sum(data))) & 0xFF


def make_packet(block: int, data: bytes) -> bytes:
    """One packet for EEPROM block `block` (0..127) holding 16 bytes `data`."""
    if not 0 <= block < 128 or len(data) != 16:
        raise ValueError("block must be 0..127 and data 16 bytes")
    address = 0x80 + block
    return bytes([address]) + bytes(data) + bytes([checksum(address, data)])


def packets_from_eeprom(eeprom: bytes, flags: bytes | None = None) -> list[bytes]:
    """Packets for an image: with flags, the blocks holding defined data or program (bit 1);
    without flags, every block (the whole image)."""
    if len(eeprom) != EEPROM_SIZE:
        raise errors.BadImage(f"an EEPROM image has {EEPROM_SIZE} bytes, this one {len(eeprom)}")
    packets = []
    for block in range(EEPROM_SIZE // 16):
        chunk = eeprom[block * 16 : block * 16 + 16]
        if flags is None or any(f & 0x02 for f in flags[block * 16 : block * 16 + 16]):
            packets.append(make_packet(block, chunk))
    return packets


def check_packets(packets: Sequence[bytes], model: Model, origin: str) -> None:
    """Refuse a packet list the Stamp would not take: wrong size, bad checksum, too many."""
    if not packets:
        raise errors.BadImage(f"{origin}: no packets to download (empty program)")
    if len(packets) > model.max_packets:
        raise errors.ProgramTooLarge(
            f"{origin}: program too large: {len(packets)} packets "
            f"({len(packets) * PACKET_SIZE} bytes), the {model.name} holds at most "
            f"{model.max_packets} ({model.eeprom_size}-byte EEPROM)"
        )
    previous = -1
    for index, packet in enumerate(packets):
        where = f"{origin}: packet {index + 1} (offset {index * PACKET_SIZE})"
        if len(packet) != PACKET_SIZE:
            raise errors.BadImage(f"{where}: {len(packet)} bytes instead of {PACKET_SIZE}")
        if packet[0] < 0x80:
            raise errors.BadImage(f"{where}: address byte 0x{packet[0]:02X} is below 0x80")
        if sum(packet) & 0xFF:
            raise errors.BadImage(
                f"{where}: checksum 0x{packet[-1]:02X} is wrong "
                f"(expected 0x{checksum(packet[0], packet[1:17]):02X})"
            )
        if packet[0] <= previous:
            raise errors.BadImage(
                f"{where}: address 0x{packet[0]:02X} is not after 0x{previous:02X}"
                " (blocks must be ascending and unique)"
            )
        previous = packet[0]


def split_packets(data: bytes) -> list[bytes]:
    return [data[i : i + PACKET_SIZE] for i in range(0, len(data), PACKET_SIZE)]


@dataclass(frozen=True)
class FlashImage:
    """The packets to download and the model they were built for."""

    packets: list[bytes]
    model: Model
    origin: str
    kind: str  # "source", "packets", "eeprom", "json"
    debug: bool = False

    @property
    def size(self) -> int:
        return len(self.packets) * PACKET_SIZE


def load(path: str | Path, stamp: Model | None = None) -> FlashImage:
    """Read `path` as source, packets file, EEPROM image or corpus JSON (see module doc)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise errors.BridgeValueError(f"{p}: no such file", value=str(p)) from None
    except OSError as exc:
        raise errors.BridgeValueError(f"{p}: cannot read ({exc.strerror or exc})",
                                      value=str(p)) from None
    name = p.name.lower()
    if any(name.endswith(s) for s in SOURCE_SUFFIXES):
        image = _from_source(p, data)
    elif name.endswith(".json"):
        image = _from_json(p, data)
    elif len(data) == EEPROM_SIZE:  # 2048 is not a multiple of 18, so never a packets file
        image = FlashImage(packets_from_eeprom(data), BS2, str(p), "eeprom")
    elif len(data) % PACKET_SIZE == 0 and data:
        image = FlashImage(split_packets(data), BS2, str(p), "packets")
    elif len(data) > 128 * PACKET_SIZE:
        raise errors.ProgramTooLarge(
            f"{p}: program too large: {len(data)} bytes, more than the 128 packets "
            f"({128 * PACKET_SIZE} bytes) a BS2 holds"
        )
    else:
        raise errors.BadImage(
            f"{p}: not a program image: {len(data)} bytes is neither a multiple of "
            f"{PACKET_SIZE} (packets file) nor {EEPROM_SIZE} (EEPROM image); "
            "PBASIC sources need a .bs2 extension"
        )
    if stamp is not None and image.kind != "source":
        image = FlashImage(image.packets, stamp, image.origin, image.kind, image.debug)
    check_packets(image.packets, image.model, image.origin)
    return image


def source_text(data: bytes) -> str:
    """A source file's text as `load` tokenizes it (the offsets of a PBasicError refer to it)."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def undecodable(image: FlashImage) -> str | None:
    """Why the virtual BS2 cannot decode a BS2 image that was not tokenized here, or None.

    Sources (our tokenizer's output) and other models (other token sets) are not checked.
    The EEPROM is what a blank Stamp holds after the packets (see `eeprom_from_packets`).
    """
    if image.kind == "source" or image.model is not BS2:
        return None
    from stampgen.bridge.virtual import eeprom_from_packets
    from stampgen.vm.decode import DecodeError, reachable

    try:
        reachable(eeprom_from_packets(image.packets, EEPROM_SIZE))
    except DecodeError as exc:
        return exc.message
    return None


def _from_source(p: Path, data: bytes) -> FlashImage:
    text = source_text(data)
    from stampgen.pbasic import tokenize  # lazily: the tokenizer is its own sub-package

    program = tokenize(text)
    model = model_by_module(program.module)
    return FlashImage(
        [bytes(pk) for pk in program.packets],
        model,
        str(p),
        "source",
        bool(getattr(program, "debug", False)),
    )


def _from_json(p: Path, data: bytes) -> FlashImage:
    try:
        doc = json.loads(data)
        if not doc.get("ok", True):
            raise errors.BadImage(f"{p}: this program does not compile ({doc.get('message')})")
        raw = bytes.fromhex(doc["packet_bytes"])
        model = model_by_module(int(doc.get("module", 2)))
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise errors.BadImage(f"{p}: not a corpus JSON with packet_bytes ({exc})") from None
    if len(raw) % PACKET_SIZE:
        raise errors.BadImage(f"{p}: packet_bytes is {len(raw)} bytes, not a multiple of 18")
    return FlashImage(split_packets(raw), model, str(p), "json", bool(doc.get("debug", False)))

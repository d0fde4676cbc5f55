"""The result of tokenizing: the EEPROM image, its per-byte flags and the download packets."""

from __future__ import annotations

from dataclasses import dataclass, field

from stampgen.pbasic.bitstream import EEPROM_SIZE

# per-byte flags of the image (0: empty, never written)
FLAG_UNDEFINED_DATA = 1
FLAG_DATA = 2
FLAG_PROGRAM = 3
FLAG_DOWNLOADED = 0x80

MODULE_NAMES = {2: "BS2", 3: "BS2e", 4: "BS2sx", 5: "BS2p", 6: "BS2pe"}


@dataclass(frozen=True)
class Program:
    """A tokenized BS2 program, as Parallax's tokenizer returns it (tokens.md §1.1, §1.5).

    ``var_counts`` is ``[bits, nibs, bytes, words]`` of user variables; ``debug`` says whether
    the program uses DEBUG or DEBUGIN; ``language`` is 200 or 250; ``module`` 2 is the BS2.
    """

    eeprom: bytes
    flags: bytes
    var_counts: list[int]
    debug: bool
    module: int = 2
    language: int = 250
    program_bytes: int = 0
    packets: list[bytes] = field(default_factory=list)

    @property
    def packet_bytes(self) -> bytes:
        """All packets joined, as the download protocol sends them (a .tok/.obj payload)."""
        return b"".join(self.packets)

    @property
    def data_bytes(self) -> int:
        """EEPROM bytes that hold defined or reserved DATA."""
        return sum(1 for f in self.flags if f & 3 in (FLAG_UNDEFINED_DATA, FLAG_DATA))


def make_packets(image: bytes, flags: bytearray) -> list[bytes]:
    """One 18-byte packet per 16-byte block holding program or defined data (protocol.md §4.1).

    Also sets bit 7 of the flags of every byte in a downloaded block, as the tokenizer does.
    """
    packets: list[bytes] = []
    for block in range(EEPROM_SIZE // 16):
        lo = block * 16
        if not any(f & 2 for f in flags[lo : lo + 16]):
            continue
        for k in range(lo, lo + 16):
            flags[k] |= FLAG_DOWNLOADED
        body = bytes([0x80 + block]) + image[lo : lo + 16]
        packets.append(body + bytes([(-sum(body)) & 0xFF]))
    return packets

"""The program bit stream (tokens.md §1.1, §1.3): fields written MSB first, addresses patched later.

The stream is kept as one Python int (bit 0 of the stream is its most significant bit), which
makes appends cheap; forward addresses are reserved as zero bits and OR-ed in at the end.
"""

from __future__ import annotations

from stampgen.pbasic.opcodes import ADDRESS_FIELD_BITS

EEPROM_SIZE = 2048
MAX_PROGRAM_BITS = EEPROM_SIZE * 8


def address_field(addr: int) -> int:
    """A 14-bit code-address field: the 3 low bits first, then the byte offset (addr >> 3)."""
    return ((addr & 7) << 11) | (addr >> 3)


class BitStream:
    """An append-only bit stream with late-patched 14-bit address fields."""

    __slots__ = ("value", "length", "_patches")

    def __init__(self) -> None:
        self.value = 0
        self.length = 0
        self._patches: list[tuple[int, int]] = []  # (bit position, address)

    def write(self, bits: int, width: int) -> None:
        """Append *width* bits of *bits*, most significant first."""
        self.value = (self.value << width) | bits
        self.length += width

    def address(self, addr: int) -> None:
        """Append a known code address."""
        self.write(address_field(addr), ADDRESS_FIELD_BITS)

    def reserve_address(self) -> int:
        """Append a zero address field to be patched later; return its position."""
        pos = self.length
        self.write(0, ADDRESS_FIELD_BITS)
        return pos

    def patch(self, pos: int, addr: int) -> None:
        """Fill the reserved field at *pos* with *addr* (applied in :meth:`to_eeprom`)."""
        self._patches.append((pos, addr))

    def to_eeprom(self, image: bytearray) -> int:
        """Write the stream into the top of *image* (bit 0 -> bit 7 of 0x7FF); return bytes used."""
        value = self.value
        for pos, addr in self._patches:
            value |= address_field(addr) << (self.length - pos - ADDRESS_FIELD_BITS)
        nbytes = (self.length + 7) // 8
        if nbytes == 0:
            return 0
        value <<= nbytes * 8 - self.length
        image[EEPROM_SIZE - nbytes :] = value.to_bytes(nbytes, "big")[::-1]
        return nbytes

"""The BS2 token bit stream's reader and its items (tokens.md §1-§2): the layer below the
instruction table (stampgen.vm.instructions), which reads instructions' inline fields with it.

`Stream` gives random access to an image's program bits; `Item` is one expression item; the
stack-discipline checks here refuse items that do not fit what the tokenizer writes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from stampgen.errors import StampgenError
from stampgen.pbasic.bitstream import EEPROM_SIZE, MAX_PROGRAM_BITS
from stampgen.pbasic.opcodes import (
    ADDRESS_BITS,
    FMT_BASE,
    OP_SERIN_FLOW,
    OP_SEROUT_FLOW,
    OPERATOR_NAMES,
    SIZE_NAMES,
)

if TYPE_CHECKING:
    from stampgen.vm.decode import Instr

#: the tokenizer's own limit on a program, the only bound on an instruction's items and lists:
#: it has no limit on list lengths, and its one on expressions (MAX_EXPRESSION_BITS per
#: expression, tokens.md §2.6) cannot be applied to the pushes, where expressions run together.
#: Every item or list element takes at least one bit, so the stream's end stops every loop.
STREAM_BITS = MAX_PROGRAM_BITS


class DecodeError(StampgenError):
    """The bit stream cannot be decoded at `address` (a corrupt or truncated image)."""

    def __init__(self, address: int, what: str) -> None:
        super().__init__(f"cannot decode the program at bit address {address}: {what}")
        self.address = address


# ---- items ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Item:
    """One expression item (tokens.md §2.1).

    kind: 'const' (value), 'unary' / 'binary' (value = operator code), 'read' / 'write'
    (size 0..3 = bit/nib/byte/word, addr in units of that size, indexed: the index was pushed
    first).
    """

    kind: str
    value: int = 0
    size: int = 0
    addr: int = 0
    indexed: bool = False

    def text(self) -> str:
        """Postfix spelling for the disassembler."""
        if self.kind == "const":
            return f"#{self.value}"
        if self.kind in ("unary", "binary"):
            name = OPERATOR_NAMES[self.value]
            return "NEG" if (self.kind == "unary" and self.value == 3) else name
        tag = "Wr" if self.kind == "write" else "Rd"
        index = "()" if self.indexed else ""
        return f"{tag}.{SIZE_NAMES[self.size][0]}{self.addr}{index}"


def serial_labels(ins: Instr) -> tuple[int | None, int | None]:
    """(parity label, timeout label) code addresses of a SERIN / SEROUT-with-flow, or None each.

    The arguments are positional (tokens.md §4.1): after the baud mode come the pin and, for the
    flow-control forms, the flow pin; before it, for SERIN, `1` (no timeout), `tlabel, timeout`,
    `plabel, 0, 1` or `plabel, tlabel, timeout`; for SEROUT with flow control, `tlabel, timeout`.
    """
    vals = static_values(ins.pushes)
    pins = 3 if ins.op in (OP_SERIN_FLOW, OP_SEROUT_FLOW) else 2
    extra = vals[:-pins]
    plabel = tlabel = None
    if len(extra) == 2:
        tlabel = extra[0]
    elif len(extra) == 3:
        plabel = extra[0]
        if extra[1:] != [0, 1]:
            tlabel = extra[1]
    return (
        None if plabel is None else label_address(plabel),
        None if tlabel is None else label_address(tlabel),
    )


def label_address(value: int) -> int:
    """Code address held by a label constant pushed for SERIN/SEROUT (tokens.md §4.1 `Lbl`)."""
    return ((value >> 11) & 7) | ((value & 0x7FF) << 3)


# ---- the bit reader ---------------------------------------------------------------------------


class Stream:
    """Random access to an image's program bit stream (bit i: MSB-first in byte 0x7FF - i//8)."""

    def __init__(self, eeprom: bytes | bytearray) -> None:
        if len(eeprom) != EEPROM_SIZE:
            raise StampgenError(
                f"a BS2 EEPROM image is {EEPROM_SIZE} bytes, this one has {len(eeprom)}"
            )
        self.bits = format(int.from_bytes(bytes(eeprom), "little"), f"0{STREAM_BITS}b")

    def read(self, pos: int, n: int, start: int) -> int:
        """n bits at pos, MSB first; `start` names the instruction in errors."""
        if pos + n > STREAM_BITS:
            raise DecodeError(start, f"the stream runs past the end of the EEPROM (bit {pos + n})")
        return int(self.bits[pos:pos + n], 2) if n else 0

    def address(self, pos: int, start: int) -> int:
        """A 14-bit address field: 3 low bits, then 11 bits of addr >> 3 (tokens.md §1.3)."""
        v = self.read(pos, 14, start)
        return ((v & 0x7FF) << 3) | (v >> 11)

    def addresses(self, pos: int, n: int) -> list[int]:
        """n consecutive address fields from pos (the GOSUB return table)."""
        if pos + 14 * n > STREAM_BITS:
            raise DecodeError(pos, "the stream runs past the end of the EEPROM "
                                   f"(bit {pos + 14 * n})")
        bits = self.bits
        return [((v & 0x7FF) << 3) | (v >> 11)
                for v in (int(bits[p:p + 14], 2) for p in range(pos, pos + 14 * n, 14))]

    def item(self, pos: int, start: int) -> tuple[Item, int]:
        """Decode one item at pos; returns it and the position after it."""
        code = self.read(pos, 6, start)
        pos += 6
        if code < 8:
            return Item("unary", code), pos
        if code < 32:
            return Item("binary", code), pos
        if code < 0x30:
            n = code & 15
            b = self.read(pos, 1, start)
            pos += 1
            if b == 0:
                return Item("const", 1 << n), pos
            if n == 0:
                return Item("const", 0), pos
            rest = self.read(pos, n, start)
            return Item("const", (1 << n) | rest), pos + n
        size = code & 3
        width = ADDRESS_BITS[size]
        addr = self.read(pos, width, start)
        kind = "write" if code & 8 else "read"
        return Item(kind, 0, size, addr, bool(code & 4)), pos + width

    def expr(self, pos: int, start: int) -> tuple[tuple[Item, ...], int]:
        """An inline expression `item {1 item} 0` (tokens.md §4, E0)."""
        return self.sequence(pos, start, lambda p: self.item(p, start))

    def sequence(self, pos: int, start: int,
                 element: Callable[[int], tuple[Any, int]]) -> tuple[tuple, int]:
        """Elements each followed by a bit: 1 if another follows, 0 after the last (the shape
        of inline expressions and of the lists `L{...}`)."""
        out = []
        while True:
            value, pos = element(pos)
            out.append(value)
            more = self.read(pos, 1, start)
            pos += 1
            if not more:
                return tuple(out), pos

    def write_ref(self, pos: int, start: int) -> tuple[tuple[Item, ...], int]:
        """A `Wr(v)` field: an inline expression whose last item writes a variable."""
        items, pos = self.expr(pos, start)
        if items[-1].kind != "write":
            raise DecodeError(start, "expected a variable to store into")
        return items, pos


def static_values(items: tuple[Item, ...]) -> list[int | None]:
    """Values an inline expression leaves, as constants where they are constant (else None)."""
    stack: list[int | None] = []
    for it in items:
        if it.kind == "const":
            stack.append(it.value)
        elif it.kind == "read":
            if it.indexed and stack:
                stack.pop()
            stack.append(None)
        elif it.kind == "unary":
            if stack:
                stack[-1] = None
        elif it.kind == "binary":
            if len(stack) >= 2:
                stack.pop()
                stack[-1] = None
        else:  # write
            if it.indexed and stack:
                stack.pop()
            if stack:
                stack.pop()
    return stack


def is_number_input(items: tuple[Item, ...]) -> bool:
    """A SERIN number item: the second value from the top has bit 0x100 (tokens.md §4.3)."""
    vals = static_values(items)
    return len(vals) >= 2 and vals[-2] is not None and bool(vals[-2] & FMT_BASE)


# ---- stack discipline: what the tokenizer always produces (tokens.md §2.1, §4) ---------------


def stack_depth(addr: int, items: tuple[Item, ...], depth: int = 0) -> int:
    """Stack depth after running items from `depth`; DecodeError if one finds too few values."""
    for it in items:
        need = {"const": 0, "unary": 1, "binary": 2}.get(it.kind)
        if need is None:  # variable items
            need = (1 if it.indexed else 0) + (1 if it.kind == "write" else 0)
        if depth < need:
            raise DecodeError(addr, f"item {it.text()} finds {depth} values on the stack")
        depth -= need
        depth += 0 if it.kind == "write" else 1
    return depth


def check_values(addr: int, items: tuple[Item, ...], allowed: tuple[int, ...], what: str) -> None:
    """Refuse an expression that leaves a number of values other than `allowed`."""
    n = stack_depth(addr, items)
    if n not in allowed:
        raise DecodeError(addr, f"{what} leaves {n} values, not {' or '.join(map(str, allowed))}")


def check_store(addr: int, wr: tuple[Item, ...]) -> None:
    """Refuse a `Wr` field whose items do not end by consuming exactly the stored value."""
    if stack_depth(addr, wr, 1) != 0:
        raise DecodeError(addr, "a variable to store into has extra items")


def check_base(addr: int, fmt: int) -> None:
    """Refuse a number formatter whose low nibble is 15: base 16 - 15 = 1, which no formatter
    the tokenizer writes has and whose firmware behaviour is unknown (stampgen.vm, choice 17);
    in base 1 the digit loop would never end."""
    if fmt & 15 == 15:
        raise DecodeError(addr, f"number formatter ${fmt:04X} selects base 1 (no BS2 formatter "
                                "does: DEC is base 10, HEX 16, BIN 2)")

"""Decoder of the BS2 token bit stream (tokens.md §1-§4): EEPROM image -> instructions.

The program is one bit stream read from the MSB of byte 0x7FF downwards. At the top level it is
`{ '1' item | '0' opcode inline-fields }`: expression items push values, and the next opcode takes
everything pushed since the previous one as its arguments. This module turns the stream starting at
any bit address into `Instr` records (pushed items + opcode + decoded inline fields), and finds
every instruction reachable from the start address. Both the executor and the disassembler use it,
so the VM never looks at raw bits while running.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from stampgen.errors import StampgenError
from stampgen.pbasic.bitstream import EEPROM_SIZE, MAX_PROGRAM_BITS
from stampgen.pbasic.opcodes import (
    ADDRESS_BITS,
    FMT_BASE,
    OP_BRANCH,
    OP_BUTTON,
    OP_COUNT,
    OP_DONE,
    OP_DTMFOUT,
    OP_END,
    OP_FREQOUT1,
    OP_FREQOUT2,
    OP_GOSUB,
    OP_GOTO,
    OP_HIGH,
    OP_IF,
    OP_INPUT,
    OP_LOOKDOWN,
    OP_LOOKUP,
    OP_LOW,
    OP_NAP,
    OP_NEXT,
    OP_OUTPUT,
    OP_PAUSE,
    OP_PULSIN,
    OP_PULSOUT,
    OP_PWM,
    OP_RANDOM,
    OP_RCTIME,
    OP_READ,
    OP_RETURN,
    OP_REVERSE,
    OP_SERIN_FLOW,
    OP_SERIN_NOFLOW,
    OP_SEROUT_FLOW,
    OP_SEROUT_NOFLOW,
    OP_SHIFTIN,
    OP_SHIFTOUT,
    OP_SLEEP,
    OP_STOP,
    OP_TOGGLE,
    OP_WRITE,
    OP_XOUT,
    OPCODE_NAMES,
    OPERATOR_NAMES,
    SIZE_NAMES,
    WAIT_MARK,
)

#: the tokenizer's own limit on a program, the only bound on an instruction's items and lists:
#: it has no limit on list lengths, and its one on expressions (MAX_EXPRESSION_BITS per
#: expression, tokens.md §2.6) cannot be applied to the pushes, where expressions run together.
#: Every item or list element takes at least one bit, so the stream's end stops every loop.
STREAM_BITS = MAX_PROGRAM_BITS

#: opcodes this VM executes (tokens.md §3, BS2 column)
KNOWN_OPCODES = frozenset(
    {
        OP_END, OP_SLEEP, OP_NAP, OP_STOP, OP_OUTPUT, OP_HIGH, OP_TOGGLE, OP_LOW, OP_REVERSE,
        OP_GOTO, OP_GOSUB, OP_RETURN, OP_INPUT, OP_IF, OP_NEXT, OP_BRANCH, OP_LOOKUP,
        OP_LOOKDOWN, OP_RANDOM, OP_READ, OP_WRITE, OP_PAUSE, OP_FREQOUT1, OP_FREQOUT2,
        OP_DTMFOUT, OP_XOUT, OP_DONE, OP_SEROUT_NOFLOW, OP_SEROUT_FLOW, OP_SERIN_NOFLOW,
        OP_SERIN_FLOW, OP_PULSOUT, OP_PULSIN, OP_COUNT, OP_SHIFTIN, OP_SHIFTOUT, OP_RCTIME,
        OP_BUTTON, OP_PWM,
    }
)

#: instructions after which execution never falls through to the next address
NO_FALLTHROUGH = frozenset({OP_END, OP_STOP, OP_GOTO, OP_GOSUB, OP_RETURN})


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


@dataclass(frozen=True)
class Instr:
    """One decoded instruction: the items pushed before it, its opcode and its inline fields.

    `fields` depends on the opcode (see `_decode_fields`); expressions in it are tuples of Items
    ("E0" expressions: what the instruction reads inline), write references are such tuples that end
    in a 'write' item. `nitems` counts every item (pushed and inline) for the timing model.
    """

    addr: int
    pushes: tuple[Item, ...]
    op: int
    fields: tuple
    end: int
    nitems: int
    bits: int = field(default=0)

    @property
    def name(self) -> str:
        return OPCODE_NAMES.get(self.op, f"OP{self.op:#04x}")

    def targets(self) -> list[int]:
        """Code addresses this instruction may jump to (not counting the fall-through)."""
        op, f = self.op, self.fields
        if op in (OP_GOTO, OP_IF):
            return [f[0]]
        if op == OP_GOSUB:
            return [f[1]]
        if op == OP_NEXT:
            return [f[2]]
        if op == OP_BRANCH:
            return list(f[0])
        if op == OP_BUTTON:
            return [f[1]]
        if op in (OP_SERIN_NOFLOW, OP_SERIN_FLOW, OP_SEROUT_FLOW):
            labels = serial_labels(self)
            return [a for a in labels if a is not None]
        return []


def serial_labels(ins: Instr) -> tuple[int | None, int | None]:
    """(parity label, timeout label) code addresses of a SERIN / SEROUT-with-flow, or None each.

    The arguments are positional (tokens.md §4.1): after the baud mode come the pin and, for the
    flow-control forms, the flow pin; before it, for SERIN, `1` (no timeout), `tlabel, timeout`,
    `plabel, 0, 1` or `plabel, tlabel, timeout`; for SEROUT with flow control, `tlabel, timeout`.
    """
    vals = _static_values(ins.pushes)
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


def _static_values(items: tuple[Item, ...]) -> list[int | None]:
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
    vals = _static_values(items)
    return len(vals) >= 2 and vals[-2] is not None and bool(vals[-2] & FMT_BASE)


def _decode_fields(stream: Stream, op: int, pos: int, start: int) -> tuple[tuple, int]:
    """Read an instruction's inline fields (tokens.md §4.1-§4.4)."""
    if op in (OP_GOTO, OP_IF):
        return (stream.address(pos, start),), pos + 14
    if op == OP_GOSUB:
        gid = stream.read(pos, 8, start)
        return (gid, stream.address(pos + 8, start)), pos + 22
    if op in (OP_SLEEP, OP_NAP, OP_WRITE):
        return (stream.address(pos, start),), pos + 14
    if op == OP_READ:
        nx = stream.address(pos, start)
        wr, pos = stream.write_ref(pos + 14, start)
        return (nx, wr), pos
    if op == OP_NEXT:
        cs, pos = stream.expr(pos, start)
        wr, pos = stream.write_ref(pos, start)
        return (cs, wr, stream.address(pos, start)), pos + 14
    if op == OP_BRANCH:
        def addr(p: int) -> tuple[int, int]:
            return stream.address(p, start), p + 14
        targets, pos = stream.sequence(pos, start, addr)
        return (targets,), pos
    if op == OP_LOOKUP:
        values, pos = stream.sequence(pos, start, lambda p: stream.expr(p, start))
        wr, pos = stream.write_ref(pos, start)
        return (values, wr), pos
    if op == OP_LOOKDOWN:
        cmp = stream.read(pos, 3, start) + 24
        values, pos = stream.sequence(pos + 3, start, lambda p: stream.expr(p, start))
        wr, pos = stream.write_ref(pos, start)
        return (cmp, values, wr), pos
    if op in (OP_RANDOM, OP_PULSIN, OP_COUNT, OP_RCTIME):
        wr, pos = stream.write_ref(pos, start)
        return (wr,), pos
    if op in (OP_DTMFOUT, OP_XOUT, OP_SEROUT_NOFLOW, OP_SEROUT_FLOW, OP_SHIFTOUT):
        values, pos = stream.sequence(pos, start, lambda p: stream.expr(p, start))
        return (values,), pos
    if op == OP_SHIFTIN:
        def shin(p: int) -> tuple[tuple, int]:
            e, p = stream.expr(p, start)
            wr, p = stream.write_ref(p, start)
            return (e, wr), p
        values, pos = stream.sequence(pos, start, shin)
        return (values,), pos
    if op in (OP_SERIN_NOFLOW, OP_SERIN_FLOW):
        def inp(p: int) -> tuple[tuple, int]:
            kind = stream.read(p, 1, start)
            p += 1
            if kind == 0:
                wr, p = stream.write_ref(p, start)
                return (None, wr), p
            e, p = stream.expr(p, start)
            if is_number_input(e):
                wr, p = stream.write_ref(p, start)
                return (e, wr), p
            return (e, None), p
        values, pos = stream.sequence(pos, start, inp)
        return (values,), pos
    if op == OP_BUTTON:
        wr, pos = stream.write_ref(pos, start)
        return (wr, stream.address(pos, start)), pos + 14
    return (), pos


def _count_items(fields: object) -> int:
    """Items inside the inline fields (nested tuples of Items)."""
    if isinstance(fields, Item):
        return 1
    if isinstance(fields, tuple):
        return sum(_count_items(f) for f in fields)
    return 0


def decode_at(stream: Stream, addr: int) -> Instr:
    """Decode the instruction whose first bit (first push, or the opcode's 0) is at `addr`."""
    if not 0 <= addr < STREAM_BITS:
        raise DecodeError(addr, "address outside the EEPROM")
    pos = addr
    pushes: list[Item] = []
    while True:
        tag = stream.read(pos, 1, addr)
        pos += 1
        if tag == 0:
            break
        it, pos = stream.item(pos, addr)
        pushes.append(it)
    op = stream.read(pos, 6, addr)
    pos += 6
    if op not in KNOWN_OPCODES:
        raise DecodeError(addr, f"opcode {op:#04x} is not a BS2 instruction")
    fields, end = _decode_fields(stream, op, pos, addr)
    _check_stack(addr, tuple(pushes), op, fields)
    nitems = len(pushes) + _count_items(fields)
    return Instr(addr, tuple(pushes), op, fields, end, nitems, end - addr)


# ---- stack discipline: what the tokenizer always produces (tokens.md §2.1, §4) ---------------

#: values on the stack when each opcode runs, as the tokenizer lays them out (tokens.md §4.1)
_ARITY: dict[int, tuple[int, ...]] = {
    OP_END: (0,), OP_STOP: (0,), OP_RETURN: (0,), OP_GOTO: (0,), OP_GOSUB: (0,), OP_DONE: (0,),
    OP_IF: (1,), OP_NEXT: (2,), OP_BRANCH: (1,), OP_LOOKUP: (1,), OP_LOOKDOWN: (1,),
    OP_RANDOM: (1,), OP_READ: (1,), OP_WRITE: (2,), OP_PAUSE: (1,), OP_NAP: (1,),
    OP_SLEEP: (1,), OP_HIGH: (1,), OP_LOW: (1,), OP_TOGGLE: (1,), OP_INPUT: (1,),
    OP_OUTPUT: (1,), OP_REVERSE: (1,), OP_PULSOUT: (2,), OP_PULSIN: (2,), OP_RCTIME: (2,),
    OP_COUNT: (2,), OP_FREQOUT1: (3,), OP_FREQOUT2: (4,), OP_DTMFOUT: (3,), OP_XOUT: (2,),
    OP_PWM: (3,), OP_SHIFTOUT: (3,), OP_SHIFTIN: (3,), OP_BUTTON: (6,),
    OP_SEROUT_NOFLOW: (2, 3), OP_SEROUT_FLOW: (3, 5),
    OP_SERIN_NOFLOW: (3, 4, 5), OP_SERIN_FLOW: (4, 5, 6),
}


def _depth(addr: int, items: tuple[Item, ...], depth: int = 0) -> int:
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


def _values(addr: int, items: tuple[Item, ...], allowed: tuple[int, ...], what: str) -> None:
    n = _depth(addr, items)
    if n not in allowed:
        raise DecodeError(addr, f"{what} leaves {n} values, not {' or '.join(map(str, allowed))}")


def _store_ref(addr: int, wr: tuple[Item, ...]) -> None:
    if _depth(addr, wr, 1) != 0:
        raise DecodeError(addr, "a variable to store into has extra items")


def _check_base(addr: int, fmt: int) -> None:
    """Refuse a number formatter whose low nibble is 15: base 16 - 15 = 1, which no formatter
    the tokenizer writes has and whose firmware behaviour is unknown (stampgen.vm, choice 17);
    in base 1 the digit loop would never end."""
    if fmt & 15 == 15:
        raise DecodeError(addr, f"number formatter ${fmt:04X} selects base 1 (no BS2 formatter "
                                "does: DEC is base 10, HEX 16, BIN 2)")


def _check_stack(addr: int, pushes: tuple[Item, ...], op: int, fields: tuple) -> None:
    """Refuse an instruction whose items do not fit its stack layout (a corrupt stream).

    The real interpreter would run such bits and misbehave; the tokenizer never writes them.
    """
    n = _depth(addr, pushes)
    if n not in _ARITY[op]:
        raise DecodeError(addr, f"{OPCODE_NAMES[op]} finds {n} values on the stack")
    if op == OP_NEXT:
        _values(addr, fields[0], (2,), "the counter and step of NEXT")
        _store_ref(addr, fields[1])
    elif op in (OP_LOOKUP, OP_LOOKDOWN, OP_DTMFOUT):
        lst = fields[0] if op == OP_LOOKUP else fields[1] if op == OP_LOOKDOWN else fields[0]
        for e in lst:
            _values(addr, e, (1,), "a list item")
        if op != OP_DTMFOUT:
            _store_ref(addr, fields[-1])
    elif op in (OP_READ, OP_RANDOM, OP_PULSIN, OP_RCTIME, OP_COUNT, OP_BUTTON):
        _store_ref(addr, fields[1] if op == OP_READ else fields[0])
    elif op in (OP_XOUT, OP_SHIFTOUT):
        for e in fields[0]:
            _values(addr, e, (2,), "a list item")
    elif op == OP_SHIFTIN:
        for e, wr in fields[0]:
            _values(addr, e, (2,), "a SHIFTIN item")
            _store_ref(addr, wr)
    elif op in (OP_SEROUT_NOFLOW, OP_SEROUT_FLOW):
        for e in fields[0]:
            _values(addr, e, (1, 2, 3), "an output item")
            vals = _static_values(e)
            if len(vals) == 2 and vals[0] is not None and vals[0] & FMT_BASE:
                _check_base(addr, vals[0])
    elif op in (OP_SERIN_NOFLOW, OP_SERIN_FLOW):
        for e, wr in fields[0]:
            if e is not None:
                vals = _static_values(e)
                if is_number_input(e):
                    _check_base(addr, vals[-2])
                if len(vals) < 2 or (vals[-2] == WAIT_MARK and len(vals) != (vals[-1] or 0) + 2):
                    raise DecodeError(addr, "an input item has the wrong number of values")
                if vals[-2] is None:
                    raise DecodeError(addr, "an input item's kind is not a constant")
            if wr is not None:
                _store_ref(addr, wr)


def header(stream: Stream) -> tuple[int, list[int]]:
    """The start address and the GOSUB return table (slot k at bit 14k, tokens.md §1.2)."""
    start = stream.address(0, 0)
    if start % 14 or start == 0:
        raise DecodeError(0, f"start address {start} is not 14*(G+1) for a GOSUB count G")
    slots = [stream.address(14 * k, 14 * k) for k in range(start // 14)]
    return start, slots


def reachable(eeprom: bytes | bytearray) -> dict[int, Instr]:
    """Every instruction reachable from the start address and the GOSUB return slots, by address.

    Raises DecodeError (naming the bit address) if any reachable instruction does not parse.
    """
    stream = Stream(eeprom)
    start, slots = header(stream)
    todo = [start, *slots[1:]]
    seen: dict[int, Instr] = {}
    while todo:
        a = todo.pop()
        if a in seen:
            continue
        ins = decode_at(stream, a)
        seen[a] = ins
        todo.extend(t for t in ins.targets() if t not in seen)
        if ins.op not in NO_FALLTHROUGH or ins.op == OP_GOSUB:
            # GOSUB returns to the slot address, which is the next instruction (already queued)
            if ins.op != OP_GOSUB:
                todo.append(ins.end)
    return seen

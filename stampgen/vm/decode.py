"""Decoder of the BS2 token bit stream (tokens.md §1-§4): EEPROM image -> instructions.

The program is one bit stream read from the MSB of byte 0x7FF downwards. At the top level it is
`{ '1' item | '0' opcode inline-fields }`: expression items push values, and the next opcode takes
everything pushed since the previous one as its arguments. This module turns the stream starting at
any bit address into `Instr` records (pushed items + opcode + decoded inline fields), and finds
every instruction reachable from the start address. Both the executor and the disassembler use it,
so the VM never looks at raw bits while running. What each opcode's fields and stack layout are
is the instruction table's (stampgen.vm.instructions); the bit reader is stampgen.vm.stream.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from stampgen.pbasic.bitstream import EEPROM_SIZE
from stampgen.pbasic.opcodes import OP_GOSUB, OPCODE_NAMES
from stampgen.vm.instructions import BS2, Instruction, InstructionSet
from stampgen.vm.stream import (
    STREAM_BITS,
    DecodeError,
    Item,
    Stream,
    is_number_input,
    label_address,
    serial_labels,
    stack_depth,
    static_values,
)

#: opcodes this VM executes (tokens.md §3, BS2 column): the instruction table's
KNOWN_OPCODES = frozenset(BS2)

#: instructions after which execution never falls through to the next address
NO_FALLTHROUGH = frozenset(op for op, spec in BS2.items() if not spec.falls_through)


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
        targets = BS2[self.op].targets
        return [] if targets is None else targets(self)


def _count_items(fields: object) -> int:
    """Items inside the inline fields (nested tuples of Items)."""
    if isinstance(fields, Item):
        return 1
    if isinstance(fields, tuple):
        return sum(_count_items(f) for f in fields)
    return 0


def decode_at(stream: Stream, addr: int, table: InstructionSet = BS2) -> Instr:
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
    spec = table.get(op)
    if spec is None:
        raise DecodeError(addr, f"opcode {op:#04x} is not a {table.name} instruction")
    fields, end = spec.fields(stream, pos, addr)
    _check_stack(addr, tuple(pushes), spec, fields)
    nitems = len(pushes) + _count_items(fields)
    return Instr(addr, tuple(pushes), op, fields, end, nitems, end - addr)


def _check_stack(addr: int, pushes: tuple[Item, ...], spec: Instruction, fields: tuple) -> None:
    """Refuse an instruction whose items do not fit its stack layout (a corrupt stream).

    The real interpreter would run such bits and misbehave; the tokenizer never writes them.
    """
    n = stack_depth(addr, pushes)
    if n not in spec.arity:
        raise DecodeError(addr, f"{spec.name} finds {n} values on the stack")
    if spec.check is not None:
        spec.check(addr, fields)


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
        if BS2[ins.op].falls_through or ins.op == OP_GOSUB:
            # GOSUB returns to the slot address, which is the next instruction (already queued)
            if ins.op != OP_GOSUB:
                todo.append(ins.end)
    return seen


__all__ = ["EEPROM_SIZE", "KNOWN_OPCODES", "NO_FALLTHROUGH", "STREAM_BITS", "DecodeError", "Instr",
           "Item", "Stream", "decode_at", "header", "is_number_input", "label_address",
           "reachable", "serial_labels", "static_values"]

"""Disassembler: an image's decoded program, one instruction per line with its bit address.

It shows what the VM will execute, so it is the tool to debug both the tokenizer and the VM:

    0014  LET      W0 = (W0 + 1)
    0045  IF       (W0 < 10) -> 14
    0079  DEBUG    "x=", DEC W0, 13
"""

from __future__ import annotations

from stampgen.vm.decode import Instr, Item, Stream, header, label_address, reachable
from stampgen.vm.instructions import BS2, InstructionSet
from stampgen.vm.text import infix, var_name


def describe(ins: Instr, table: InstructionSet = BS2) -> str:
    """One instruction as readable text (without its address), arguments in source order.

    The format is the instruction table's entry's (`Instruction.text`), given the pushed values
    as infix text in source order and the stores the pushes made.
    """
    spec = table[ins.op]
    args, stores = infix(ins.pushes)
    order = spec.source_order
    if order and len(args) == len(order):
        args = [args[i] for i in order]
    return spec.text(ins, args, stores, spec.name)


def postfix(ins: Instr) -> str:
    """The instruction's items as the stream holds them: pushes, opcode, inline fields."""

    def flat(x: object) -> list[str]:
        if isinstance(x, Item):
            return [x.text()]
        if isinstance(x, tuple):
            return [t for part in x for t in flat(part)]
        return [] if x is None else [str(x)]

    pushes = " ".join(it.text() for it in ins.pushes)
    return f"{pushes} | {ins.name} | {' '.join(flat(ins.fields))}".strip()


def disassemble(eeprom: bytes | bytearray, items: bool = False) -> list[str]:
    """The listing of every reachable instruction, in address order, with the header first.

    With `items`, each line also shows the raw postfix items (to compare with tokens.md §4).
    """
    stream = Stream(eeprom)
    start, slots = header(stream)
    lines = [f"start {start}; GOSUB return slots: "
             + (", ".join(f"#{k} -> {a}" for k, a in enumerate(slots) if k) or "none")]
    code = reachable(eeprom)
    for addr in sorted(code):
        lines.append(f"{addr:05d}  {describe(code[addr])}")
        if items:
            lines.append(f"       ; {postfix(code[addr])}  ({code[addr].bits} bits)")
    return lines


__all__ = ["describe", "disassemble", "infix", "label_address", "postfix", "var_name"]

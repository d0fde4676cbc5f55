"""Readable text of expression items and instruction arguments, for the disassembler.

The pieces the instruction table's disassembly formats (stampgen.vm.instructions) are made of:
infix expressions over the built-in variable names, DEBUG/SEROUT output items, SERIN input items.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from stampgen.pbasic import opcodes as oc
from stampgen.vm.stream import Item, is_number_input, serial_labels, static_values

if TYPE_CHECKING:
    from stampgen.vm.decode import Instr

_NIB_NAMES = ["INA", "INB", "INC", "IND", "OUTA", "OUTB", "OUTC", "OUTD",
              "DIRA", "DIRB", "DIRC", "DIRD"]
_BYTE_NAMES = ["INL", "INH", "OUTL", "OUTH", "DIRL", "DIRH"]
_WORD_NAMES = ["INS", "OUTS", "DIRS"]


def var_name(size: int, addr: int) -> str:
    """The built-in name of a variable address (W0.., B0.., IN3, W2.NIB1, ...)."""
    if size == oc.SIZE_WORD:
        return _WORD_NAMES[addr] if addr < 3 else f"W{addr - 3}"
    if size == oc.SIZE_BYTE:
        return _BYTE_NAMES[addr] if addr < 6 else f"B{addr - 6}"
    if size == oc.SIZE_NIB:
        return _NIB_NAMES[addr] if addr < 12 else f"W{(addr >> 2) - 3}.NIB{addr & 3}"
    if addr < 48:
        return ("IN", "OUT", "DIR")[addr >> 4] + str(addr & 15)
    return f"W{(addr >> 4) - 3}.BIT{addr & 15}"


def infix(items: tuple[Item, ...], stack: list[str] | None = None,
          value: str = "<value>") -> tuple[list[str], list[str]]:
    """Render items as infix: (values left on the stack, stores performed as 'var = value')."""
    st: list[str] = [] if stack is None else stack
    stores: list[str] = []
    for it in items:
        if it.kind == "const":
            st.append(str(it.value))
        elif it.kind == "read":
            name = var_name(it.size, it.addr)
            if it.indexed:
                name += f"({st.pop() if st else '?'})"
            st.append(name)
        elif it.kind == "unary":
            a = st.pop() if st else "?"
            st.append(f"-{a}" if it.value == oc.NEG else f"{oc.OPERATOR_NAMES[it.value]} {a}")
        elif it.kind == "binary":
            b = st.pop() if st else "?"
            a = st.pop() if st else "?"
            st.append(f"({a} {oc.OPERATOR_NAMES[it.value]} {b})")
        else:
            name = var_name(it.size, it.addr)
            if it.indexed:
                name += f"({st.pop() if st else '?'})"
            stores.append(f"{name} = {st.pop() if st else value}")
    return st, stores


def fmt_name(f: int) -> str:
    base = {10: "DEC", 16: "HEX", 2: "BIN"}.get(16 - (f & 15) or 16, "?")
    digits = 16 - ((f >> 4) & 15)
    name = ("I" if f & oc.FMT_INDICATED else "") + ("S" if f & oc.FMT_SIGNED else "") + base
    if f & oc.FMT_ANY_BASE:
        name = "SNUM" if f & oc.FMT_SIGNED else "NUM"
    return name + (str(digits) if f & oc.FMT_FIXED else "")


def out_item(e: tuple[Item, ...]) -> str:
    vals = static_values(e)
    st, _ = infix(e)
    if len(st) == 1:
        v = vals[0]
        return repr(chr(v)) if v is not None and 32 <= v < 127 else st[0]
    if len(st) == 2 and vals[-2] is not None and vals[-2] & oc.FMT_BASE:
        return f"{fmt_name(vals[-2])} {st[1]}"
    if len(st) == 2:
        a = vals[0] if vals[0] is not None else 0
        return f"STR B{(a & 0xFF) - 6}\\{st[1]}" + ("(to 0)" if a & oc.STR_NO_LENGTH else "")
    return f"REP {st[0]}\\{st[-1]}"


def in_item(expr: tuple[Item, ...] | None, wr: tuple[Item, ...] | None) -> str:
    if expr is None:
        return infix(wr, value="byte")[1][0].split(" =")[0]
    vals = static_values(expr)
    st, _ = infix(expr)
    if is_number_input(expr):
        target = infix(wr, value="n")[1][0].split(" =")[0]
        return f"{fmt_name(vals[-2])} {target}"
    mark = vals[-2] if vals[-2] is not None else 0
    if mark == oc.WAIT_MARK:
        return f"WAIT({', '.join(reversed(st[:-2]))})"
    if mark & 0xF00 in (oc.WAITSTR_MARK, oc.WAITSTR_LEN_MARK):
        return f"WAITSTR B{(mark & 0xFF) - 6}\\{st[-1]}"
    if mark == oc.SKIP_MARK:
        return f"SKIP {st[-1]}"
    end = f"\\{st[0]}" if len(st) == 3 else ""
    return f"STR B{(mark & 0xFF) - 6}\\{st[-1]}{end}"


def merge_text(items: list[str]) -> list[str]:
    """Join runs of quoted single characters ('H', 'i') into one string ("Hi")."""
    out: list[str] = []
    run = ""
    for it in items:
        if len(it) == 3 and it[0] == it[2] == "'" and it[1] != '"':
            run += it[1]
            continue
        if run:
            out.append(f'"{run}"')
            run = ""
        out.append(it)
    if run:
        out.append(f'"{run}"')
    return out


SHIFTOUT_MODES = ("LSBFIRST", "MSBFIRST")
SHIFTIN_MODES = ("MSBPRE", "LSBPRE", "MSBPOST", "LSBPOST")


def serial_head(ins: Instr, args: list[str]) -> str:
    """SERIN/SEROUT arguments in source order: `pin{\\fpin}, baud{, pace N}`.

    The stack holds them as (tokens.md §4.1) `{timeout things} baud pin {fpin}`; the labels
    and the timeout come after the item list (`serial_tail`).
    """
    flow = ins.op in (oc.OP_SEROUT_FLOW, oc.OP_SERIN_FLOW)
    n = 3 if flow else 2
    if len(args) < n:
        return ", ".join(args)
    pins = args[-n + 1] + (f"\\{args[-1]}" if flow else "")
    head = [pins, args[-n]]
    extra = args[:-n]
    _plabel, tlabel = serial_labels(ins)
    if ins.op == oc.OP_SEROUT_NOFLOW and len(extra) == 1:
        head.append(f"pace {extra[0]}")
    return ", ".join(head)


def serial_tail(ins: Instr, args: list[str]) -> str:
    """The labels of a SERIN/SEROUT: ` timeout MS -> A`, ` parity -> A`."""
    plabel, tlabel = serial_labels(ins)
    text = ""
    if tlabel is not None:
        text += f" timeout {args[-4 if ins.op in (oc.OP_SEROUT_FLOW, oc.OP_SERIN_FLOW) else -3]}"
        text += f" -> {tlabel}"
    if plabel is not None:
        text += f" parity -> {plabel}"
    return text


XOUT_CODE = re.compile(r"\(\((.+) // 16\) \+ \((.+) \* 16\)\)")


def xout_item(e: tuple[Item, ...]) -> str:
    """An XOUT item as `house\\key\\cycles`: the tokenizer stores it as the two values
    `house // 16 + key * 16` and `~cycles` (tokens.md §4.1); other shapes are shown raw."""
    st, _ = infix(e)
    code = XOUT_CODE.fullmatch(st[0]) if len(st) == 2 else None
    if code is None or not st[1].startswith("~ "):
        return " ".join(st)
    return f"{code.group(1)}\\{code.group(2)}\\{st[1][2:]}"


def target(wr: tuple[Item, ...], value: str = "v") -> str:
    """The variable a `Wr` field stores into (`W0`, `B2(W1)`)."""
    return infix(wr, value=value)[1][0].split(" =")[0]

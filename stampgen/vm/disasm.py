"""Disassembler: an image's decoded program, one instruction per line with its bit address.

It shows what the VM will execute, so it is the tool to debug both the tokenizer and the VM:

    0014  LET      W0 = (W0 + 1)
    0045  IF       (W0 < 10) -> 14
    0079  DEBUG    "x=", DEC W0, 13
"""

from __future__ import annotations

import re

from stampgen.pbasic import opcodes as oc
from stampgen.vm.decode import (
    Instr,
    Item,
    Stream,
    _static_values,
    header,
    is_number_input,
    label_address,
    reachable,
    serial_labels,
)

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


def _fmt_name(f: int) -> str:
    base = {10: "DEC", 16: "HEX", 2: "BIN"}.get(16 - (f & 15) or 16, "?")
    digits = 16 - ((f >> 4) & 15)
    name = ("I" if f & oc.FMT_INDICATED else "") + ("S" if f & oc.FMT_SIGNED else "") + base
    if f & oc.FMT_ANY_BASE:
        name = "SNUM" if f & oc.FMT_SIGNED else "NUM"
    return name + (str(digits) if f & oc.FMT_FIXED else "")


def _out_item(e: tuple[Item, ...]) -> str:
    vals = _static_values(e)
    st, _ = infix(e)
    if len(st) == 1:
        v = vals[0]
        return repr(chr(v)) if v is not None and 32 <= v < 127 else st[0]
    if len(st) == 2 and vals[-2] is not None and vals[-2] & oc.FMT_BASE:
        return f"{_fmt_name(vals[-2])} {st[1]}"
    if len(st) == 2:
        a = vals[0] if vals[0] is not None else 0
        return f"STR B{(a & 0xFF) - 6}\\{st[1]}" + ("(to 0)" if a & oc.STR_NO_LENGTH else "")
    return f"REP {st[0]}\\{st[-1]}"


def _in_item(expr: tuple[Item, ...] | None, wr: tuple[Item, ...] | None) -> str:
    if expr is None:
        return infix(wr, value="byte")[1][0].split(" =")[0]
    vals = _static_values(expr)
    st, _ = infix(expr)
    if is_number_input(expr):
        target = infix(wr, value="n")[1][0].split(" =")[0]
        return f"{_fmt_name(vals[-2])} {target}"
    mark = vals[-2] if vals[-2] is not None else 0
    if mark == oc.WAIT_MARK:
        return f"WAIT({', '.join(reversed(st[:-2]))})"
    if mark & 0xF00 in (oc.WAITSTR_MARK, oc.WAITSTR_LEN_MARK):
        return f"WAITSTR B{(mark & 0xFF) - 6}\\{st[-1]}"
    if mark == oc.SKIP_MARK:
        return f"SKIP {st[-1]}"
    end = f"\\{st[0]}" if len(st) == 3 else ""
    return f"STR B{(mark & 0xFF) - 6}\\{st[-1]}{end}"


#: stack order (bottom -> top) to source order of the arguments, where they differ
_SOURCE_ORDER = {
    oc.OP_PULSOUT: (1, 0), oc.OP_PULSIN: (1, 0), oc.OP_RCTIME: (1, 0), oc.OP_COUNT: (1, 0),
    oc.OP_WRITE: (1, 0), oc.OP_PWM: (2, 0, 1), oc.OP_BUTTON: (5, 0, 1, 2, 4, 3),
    oc.OP_DTMFOUT: (0, 2, 1), oc.OP_SHIFTOUT: (1, 2, 0), oc.OP_SHIFTIN: (1, 2, 0),
}


def _merge_text(items: list[str]) -> list[str]:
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


_SHIFTOUT_MODES = ("LSBFIRST", "MSBFIRST")
_SHIFTIN_MODES = ("MSBPRE", "LSBPRE", "MSBPOST", "LSBPOST")


def _serial_head(ins: Instr, args: list[str]) -> str:
    """SERIN/SEROUT arguments in source order: `pin{\\fpin}, baud{, pace N}`.

    The stack holds them as (tokens.md §4.1) `{timeout things} baud pin {fpin}`; the labels
    and the timeout come after the item list (`_serial_tail`).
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


def _serial_tail(ins: Instr, args: list[str]) -> str:
    """The labels of a SERIN/SEROUT: ` timeout MS -> A`, ` parity -> A`."""
    plabel, tlabel = serial_labels(ins)
    text = ""
    if tlabel is not None:
        text += f" timeout {args[-4 if ins.op in (oc.OP_SEROUT_FLOW, oc.OP_SERIN_FLOW) else -3]}"
        text += f" -> {tlabel}"
    if plabel is not None:
        text += f" parity -> {plabel}"
    return text


_XOUT_CODE = re.compile(r"\(\((.+) // 16\) \+ \((.+) \* 16\)\)")


def _xout_item(e: tuple[Item, ...]) -> str:
    """An XOUT item as `house\\key\\cycles`: the tokenizer stores it as the two values
    `house // 16 + key * 16` and `~cycles` (tokens.md §4.1); other shapes are shown raw."""
    st, _ = infix(e)
    code = _XOUT_CODE.fullmatch(st[0]) if len(st) == 2 else None
    if code is None or not st[1].startswith("~ "):
        return " ".join(st)
    return f"{code.group(1)}\\{code.group(2)}\\{st[1][2:]}"


def describe(ins: Instr) -> str:
    """One instruction as readable text (without its address), arguments in source order."""
    args, stores = infix(ins.pushes)
    op, f = ins.op, ins.fields
    name = ins.name
    order = _SOURCE_ORDER.get(op)
    if order and len(args) == len(order):
        args = [args[i] for i in order]
    if op == oc.OP_DONE:
        return "LET      " + "; ".join(stores)
    pre = ("; ".join(stores) + "; ") if stores else ""
    a = ", ".join(args)
    if op in (oc.OP_GOTO,):
        text = f"-> {f[0]}"
    elif op == oc.OP_IF:
        text = f"{a} -> {f[0]}"
    elif op == oc.OP_GOSUB:
        text = f"#{f[0]} -> {f[1]}"
    elif op == oc.OP_NEXT:
        cs, _ = infix(f[0])
        target = infix(f[1], value="v")[1][0].split(" =")[0]
        text = f"{target} = {cs[0]} +/- {cs[1]} in [{args[-1]}..{args[-2]}] -> {f[2]}"
    elif op == oc.OP_BRANCH:
        text = f"{a}, [{', '.join(map(str, f[0]))}]"
    elif op in (oc.OP_LOOKUP, oc.OP_LOOKDOWN):
        lst = f[0] if op == oc.OP_LOOKUP else f[1]
        wr = f[1] if op == oc.OP_LOOKUP else f[2]
        items = ", ".join(infix(e)[0][-1] for e in lst)
        cmp = "" if op == oc.OP_LOOKUP else oc.OPERATOR_NAMES[f[0]] + " "
        target = infix(wr, value="i")[1][0].split(" =")[0]
        text = f"{a}, {cmp}[{items}], {target}"
    elif op in (oc.OP_SEROUT_NOFLOW, oc.OP_SEROUT_FLOW):
        if args[-2:] == ["84", "16"] and op == oc.OP_SEROUT_NOFLOW:
            name, a = "DEBUG", ""
        else:
            name, a = "SEROUT", _serial_head(ins, args)
        text = (a + ", " if a else "") + "[" + ", ".join(_merge_text([_out_item(e) for e in f[0]]))
        text += "]" + _serial_tail(ins, args)
    elif op in (oc.OP_SERIN_NOFLOW, oc.OP_SERIN_FLOW):
        if args == ["1", "84", "16"]:
            name, a = "DEBUGIN", ""
        else:
            name, a = "SERIN", _serial_head(ins, args)
        text = (a + ", " if a else "") + "[" + ", ".join(_in_item(e, w) for e, w in f[0]) + "]"
        text += _serial_tail(ins, args)
    elif op == oc.OP_BUTTON:
        text = f"{a} -> {f[1]}"
    elif f and isinstance(f[-1], tuple) and f[-1] and isinstance(f[-1][-1], Item):
        target = infix(f[-1], value="v")[1][0].split(" =")[0]
        text = f"{a} -> {target}"
    elif op in (oc.OP_SHIFTOUT, oc.OP_SHIFTIN):
        modes = _SHIFTOUT_MODES if op == oc.OP_SHIFTOUT else _SHIFTIN_MODES
        if len(args) == 3 and args[2].isdigit() and int(args[2]) < len(modes):
            args[2] = modes[int(args[2])]
        if op == oc.OP_SHIFTOUT:
            shifted = [infix(e)[0] for e in f[0]]
            items = [f"{st[-1]}\\{st[-2]}" for st in shifted]
        else:
            items = [infix(w, value="v")[1][0].split(" =")[0] + f"\\{infix(e)[0][-2]}"
                     for e, w in f[0]]
        text = f"{', '.join(args)}, [{', '.join(items)}]"
    elif op == oc.OP_XOUT:
        text = f"{a}, [" + ", ".join(_xout_item(e) for e in f[0]) + "]"
    elif op == oc.OP_DTMFOUT:
        text = f"{a}, [" + ", ".join(" ".join(infix(e)[0]) for e in f[0]) + "]"
    else:
        text = a
    return f"{pre}{name:<8} {text}".rstrip()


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

"""The BS2 instruction table: every fact about one VM instruction, in one entry.

Each instruction is registered once (`@BS2.define(...)` on its block-compiler emitter) with its
token (opcode), its inline operand fields (a reader of the bit stream), the values it finds on
the stack, its base cost in µs, the code addresses it may jump to, whether execution falls
through it, and its disassembly format. The decoder (decode.py), the timing model (timing.py),
the block compiler (codegen.py), the disassembler (disasm.py) and the step-by-step reference
interpreter (reference.py) all read this table, so adding or fixing an instruction is one entry.

A variant interpreter (BS2e, BS2sx, ...) is the BS2's table copied and overridden:

    BS2E = BS2.copy("BS2e")
    BS2E.override(oc.OP_PAUSE, base_us=250)
    @BS2E.define(OP_STORE, arity=(1,), fields=no_fields)
    def _emit_store(c, ins, args, lines): ...

Emitters get the BlockCompiler `c`, the decoded instruction, the argument expressions `args`
(Python source of the pushed values, padded at the bottom with eight "0": a stack damaged by a
WRITE reads zeros, so arguments are taken from the top with negative indexes; `args.real` are
the values really pushed) and the list of lines to append to; they return how control leaves
the instruction (see `BlockCompiler.instruction`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from stampgen.pbasic import opcodes as oc
from stampgen.vm.stream import (
    DecodeError,
    Stream,
    check_base,
    check_store,
    check_values,
    is_number_input,
    serial_labels,
    static_values,
)
from stampgen.vm.text import (
    SHIFTIN_MODES,
    SHIFTOUT_MODES,
    in_item,
    infix,
    merge_text,
    out_item,
    serial_head,
    serial_tail,
    target,
    xout_item,
)

if TYPE_CHECKING:
    from stampgen.vm.codegen import BlockCompiler
    from stampgen.vm.decode import Instr

END_PC = 16384  # END reached
STOP_PC = 16385  # STOP reached
WAIT_PC = 16386  # waiting for serial input
CRASH_PC = 16387  # reached code that a WRITE made undecodable

#: comparison operators as Python operators (the block compiler's IF conditions and LOOKDOWN)
PYCMP = {oc.GE: ">=", oc.LE: "<=", oc.EQ: "==", oc.NE: "!=", oc.GT: ">", oc.LT: "<"}
#: value masks of the four variable sizes (bit, nib, byte, word)
MASKS = (1, 15, 255, 0xFFFF)
#: LOOKDOWN lists longer than this compile to flat `if`s instead of one if/elif chain, which
#: Python's compiler nests once per `elif` (a 2 KB image can hold about 1,800 items)
MAX_ELIF = 256
#: base cost of an instruction that does not give its own
DEFAULT_US = 300

#: (stream, position after the opcode, instruction address) -> (fields, position after them)
FieldReader = Callable[[Stream, int, int], tuple[tuple, int]]
#: (instruction address, fields) -> None, DecodeError when the fields break the stack layout
FieldCheck = Callable[[int, tuple], None]
#: the way control leaves an instruction (None: it falls through), see BlockCompiler.instruction
Exit = tuple | None


class Args(list):
    """Argument expressions of an instruction, bottom-padded with "0" (see the module doc);
    `nodes` are the pushed values as expression nodes (an IF compiles its condition from them)."""

    PAD = 8

    def __init__(self, nodes: list, real: list[str]) -> None:
        super().__init__(["0"] * self.PAD + real)
        self.nodes = nodes

    @property
    def real(self) -> list[str]:
        """The values the instruction really found on the stack."""
        return self[self.PAD:]


Emitter = Callable[["BlockCompiler", "Instr", Args, list], Exit]
#: (instruction, arguments in source order, stores the pushes made, the table's mnemonic) ->
#: the disassembly line
Formatter = Callable[["Instr", list[str], list[str], str], str]


@dataclass(frozen=True)
class Instruction:
    """Everything the VM knows about one instruction (tokens.md §3-§4, semantics.md §6)."""

    op: int  #: the 6-bit token after the 0 bit
    name: str  #: mnemonic (errors, listings)
    arity: tuple[int, ...]  #: allowed numbers of values on the stack when it runs
    fields: FieldReader  #: reads its inline fields
    emit: Emitter  #: writes its Python for the block compiler
    text: Formatter  #: its disassembly line
    base_us: int = DEFAULT_US  #: fixed fetch-and-dispatch µs (timing.py adds per-item µs)
    check: FieldCheck | None = None  #: stack discipline of its inline expressions
    targets: Callable[[Instr], list[int]] | None = None  #: jump addresses (not fall-through)
    falls_through: bool = True  #: False: END, STOP, GOTO, GOSUB, RETURN
    source_order: tuple[int, ...] | None = None  #: stack order -> source order of arguments


class InstructionSet(Mapping[int, Instruction]):
    """A table of instructions by opcode: the BS2's, or a variant's copied from it."""

    def __init__(self, name: str, entries: Mapping[int, Instruction] | None = None) -> None:
        self.name = name
        self._entries: dict[int, Instruction] = dict(entries or {})

    def __getitem__(self, op: int) -> Instruction:
        return self._entries[op]

    def __iter__(self) -> Iterator[int]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def define(self, op: int, *, arity: tuple[int, ...], text: Formatter | None = None,
               fields: FieldReader | None = None, **facts: Any) -> Callable[[Emitter], Emitter]:
        """Register `op` with the decorated function as its emitter (and the given facts)."""

        def register(emit: Emitter) -> Emitter:
            if op in self._entries:
                raise ValueError(f"{self.name}: opcode {op:#04x} is defined twice")
            self._entries[op] = Instruction(
                op=op, name=facts.pop("name", oc.OPCODE_NAMES.get(op, f"OP{op:#04x}")),
                arity=arity, fields=fields or no_fields, emit=emit, text=text or plain_text,
                **facts,
            )
            return emit

        return register

    def override(self, op: int, **changes: Any) -> Instruction:
        """Replace some facts of an instruction (in a copied table)."""
        self._entries[op] = replace(self._entries[op], **changes)
        return self._entries[op]

    def remove(self, op: int) -> None:
        """Drop an instruction the variant does not have."""
        del self._entries[op]

    def copy(self, name: str) -> InstructionSet:
        """A new table with the same entries, to override for a variant interpreter."""
        return InstructionSet(name, self._entries)


# ---- operand field readers (tokens.md §4.1-§4.4) ----------------------------------------------


def no_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    """No inline fields: everything the instruction takes was pushed."""
    return (), pos


def address_field(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    """One 14-bit code (GOTO, IF) or EEPROM (SLEEP, NAP, WRITE: the next address) address."""
    return (stream.address(pos, start),), pos + 14


def _gosub_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    gid = stream.read(pos, 8, start)
    return (gid, stream.address(pos + 8, start)), pos + 22


def _read_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    nx = stream.address(pos, start)
    wr, pos = stream.write_ref(pos + 14, start)
    return (nx, wr), pos


def _next_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    cs, pos = stream.expr(pos, start)
    wr, pos = stream.write_ref(pos, start)
    return (cs, wr, stream.address(pos, start)), pos + 14


def _branch_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    def addr(p: int) -> tuple[int, int]:
        return stream.address(p, start), p + 14
    targets, pos = stream.sequence(pos, start, addr)
    return (targets,), pos


def _lookup_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    values, pos = stream.sequence(pos, start, lambda p: stream.expr(p, start))
    wr, pos = stream.write_ref(pos, start)
    return (values, wr), pos


def _lookdown_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    cmp = stream.read(pos, 3, start) + 24
    values, pos = stream.sequence(pos + 3, start, lambda p: stream.expr(p, start))
    wr, pos = stream.write_ref(pos, start)
    return (cmp, values, wr), pos


def store_field(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    """One `Wr` field: where the result is stored (RANDOM, PULSIN, COUNT, RCTIME)."""
    wr, pos = stream.write_ref(pos, start)
    return (wr,), pos


def list_field(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    """A list of inline expressions (DTMFOUT, XOUT, SEROUT, SHIFTOUT)."""
    values, pos = stream.sequence(pos, start, lambda p: stream.expr(p, start))
    return (values,), pos


def _shiftin_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    def shin(p: int) -> tuple[tuple, int]:
        e, p = stream.expr(p, start)
        wr, p = stream.write_ref(p, start)
        return (e, wr), p
    values, pos = stream.sequence(pos, start, shin)
    return (values,), pos


def _serin_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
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


def _button_fields(stream: Stream, pos: int, start: int) -> tuple[tuple, int]:
    wr, pos = stream.write_ref(pos, start)
    return (wr, stream.address(pos, start)), pos + 14


# ---- stack checks of the inline fields ---------------------------------------------------------


def _check_next(addr: int, f: tuple) -> None:
    check_values(addr, f[0], (2,), "the counter and step of NEXT")
    check_store(addr, f[1])


def _check_list(lst: int, store: bool) -> FieldCheck:
    """Each expression of list field `lst` leaves one value; then the `Wr` field if `store`."""

    def check(addr: int, f: tuple) -> None:
        for e in f[lst]:
            check_values(addr, e, (1,), "a list item")
        if store:
            check_store(addr, f[-1])

    return check


def _check_store(index: int) -> FieldCheck:
    def check(addr: int, f: tuple) -> None:
        check_store(addr, f[index])
    return check


def _check_pairs(addr: int, f: tuple) -> None:
    for e in f[0]:
        check_values(addr, e, (2,), "a list item")


def _check_shiftin(addr: int, f: tuple) -> None:
    for e, wr in f[0]:
        check_values(addr, e, (2,), "a SHIFTIN item")
        check_store(addr, wr)


def _check_serout(addr: int, f: tuple) -> None:
    for e in f[0]:
        check_values(addr, e, (1, 2, 3), "an output item")
        vals = static_values(e)
        if len(vals) == 2 and vals[0] is not None and vals[0] & oc.FMT_BASE:
            check_base(addr, vals[0])


def _check_serin(addr: int, f: tuple) -> None:
    for e, wr in f[0]:
        if e is not None:
            vals = static_values(e)
            if is_number_input(e):
                check_base(addr, vals[-2])  # type: ignore[arg-type]
            if len(vals) < 2 or (vals[-2] == oc.WAIT_MARK and len(vals) != (vals[-1] or 0) + 2):
                raise DecodeError(addr, "an input item has the wrong number of values")
            if vals[-2] is None:
                raise DecodeError(addr, "an input item's kind is not a constant")
        if wr is not None:
            check_store(addr, wr)


# ---- jump targets ---------------------------------------------------------------------------


def _field_target(index: int) -> Callable[[Instr], list[int]]:
    def targets(ins: Instr) -> list[int]:
        return [ins.fields[index]]
    return targets


def _serial_targets(ins: Instr) -> list[int]:
    return [a for a in serial_labels(ins) if a is not None]


# ---- disassembly formats --------------------------------------------------------------------


def line(name: str, text: str, stores: list[str]) -> str:
    """A disassembly line: the pushes' stores, the mnemonic in 8 columns, the arguments."""
    pre = ("; ".join(stores) + "; ") if stores else ""
    return f"{pre}{name:<8} {text}".rstrip()


def plain_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    """The arguments in source order."""
    return line(name, ", ".join(args), stores)


def store_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    """The arguments, then the variable the result goes to (READ, RANDOM, PULSIN, ...)."""
    return line(name, f"{', '.join(args)} -> {target(ins.fields[-1])}", stores)


def _jump_text(index: int) -> Formatter:
    """The arguments, then the jump address in field `index` (IF, BUTTON)."""

    def text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
        return line(name, f"{', '.join(args)} -> {ins.fields[index]}", stores)

    return text


def _let_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    return "LET      " + "; ".join(stores)


def _goto_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    return line(name, f"-> {ins.fields[0]}", stores)


def _gosub_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    return line(name, f"#{ins.fields[0]} -> {ins.fields[1]}", stores)


def _next_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    f = ins.fields
    cs, _ = infix(f[0])
    text = f"{target(f[1])} = {cs[0]} +/- {cs[1]} in [{args[-1]}..{args[-2]}] -> {f[2]}"
    return line(name, text, stores)


def _branch_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    return line(name, f"{', '.join(args)}, [{', '.join(map(str, ins.fields[0]))}]", stores)


def _lookup_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    f = ins.fields
    lookup = ins.op == oc.OP_LOOKUP
    lst, wr = (f[0], f[1]) if lookup else (f[1], f[2])
    items = ", ".join(infix(e)[0][-1] for e in lst)
    cmp = "" if lookup else oc.OPERATOR_NAMES[f[0]] + " "
    return line(name, f"{', '.join(args)}, {cmp}[{items}], {target(wr, 'i')}", stores)


def _serout_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    if args[-2:] == ["84", "16"] and ins.op == oc.OP_SEROUT_NOFLOW:
        name, a = "DEBUG", ""
    else:  # both SEROUT opcodes (the listing's name is the statement's)
        name, a = "SEROUT", serial_head(ins, args)
    text = (a + ", " if a else "") + "["
    text += ", ".join(merge_text([out_item(e) for e in ins.fields[0]]))
    text += "]" + serial_tail(ins, args)
    return line(name, text, stores)


def _serin_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    if args == ["1", "84", "16"]:
        name, a = "DEBUGIN", ""
    else:
        name, a = "SERIN", serial_head(ins, args)
    text = (a + ", " if a else "") + "["
    text += ", ".join(in_item(e, w) for e, w in ins.fields[0]) + "]"
    text += serial_tail(ins, args)
    return line(name, text, stores)


def _shift_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    f = ins.fields
    out = ins.op == oc.OP_SHIFTOUT
    modes = SHIFTOUT_MODES if out else SHIFTIN_MODES
    if len(args) == 3 and args[2].isdigit() and int(args[2]) < len(modes):
        args[2] = modes[int(args[2])]
    if out:
        shifted = [infix(e)[0] for e in f[0]]
        items = [f"{st[-1]}\\{st[-2]}" for st in shifted]
    else:
        items = [target(w) + f"\\{infix(e)[0][-2]}" for e, w in f[0]]
    return line(name, f"{', '.join(args)}, [{', '.join(items)}]", stores)


def _xout_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    text = f"{', '.join(args)}, [" + ", ".join(xout_item(e) for e in ins.fields[0]) + "]"
    return line(name, text, stores)


def _dtmf_text(ins: Instr, args: list[str], stores: list[str], name: str) -> str:
    keys = ", ".join(" ".join(infix(e)[0]) for e in ins.fields[0])
    return line(name, f"{', '.join(args)}, [{keys}]", stores)


# ---- the BS2 table: one entry per instruction ------------------------------------------------

BS2 = InstructionSet("BS2")


@BS2.define(oc.OP_DONE, arity=(0,), base_us=100, text=_let_text)
def _emit_let(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    return None  # LET: its stores ran with the pushed items


@BS2.define(oc.OP_END, arity=(0,), base_us=100, falls_through=False)
def _emit_end(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    return ("halt", END_PC)


@BS2.define(oc.OP_STOP, arity=(0,), base_us=100, falls_through=False)
def _emit_stop(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    return ("halt", STOP_PC)


@BS2.define(oc.OP_GOTO, arity=(0,), base_us=320, fields=address_field,
            targets=_field_target(0), falls_through=False, text=_goto_text)
def _emit_goto(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    return ("goto", ins.fields[0])


@BS2.define(oc.OP_GOSUB, arity=(0,), base_us=360, fields=_gosub_fields,
            targets=_field_target(1), falls_through=False, text=_gosub_text)
def _emit_gosub(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    lines.append(f"S[SP[0] & 3] = {ins.fields[0]}; SP[0] += 1")
    return ("gosub", ins.fields[0], ins.fields[1])


@BS2.define(oc.OP_RETURN, arity=(0,), base_us=300, falls_through=False)
def _emit_return(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    return ("return",)


@BS2.define(oc.OP_IF, arity=(1,), base_us=250, fields=address_field,
            targets=_field_target(0), text=_jump_text(0))
def _emit_if(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    cond = c.cond(args.nodes[-1]) if args.nodes else "0"
    return ("cond", cond, ins.fields[0])


@BS2.define(oc.OP_NEXT, arity=(2,), base_us=380, fields=_next_fields, check=_check_next,
            targets=_field_target(2), text=_next_text)
def _emit_next(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    f = ins.fields
    end, start = args[-2], args[-1]
    cs = c.inline(f[0], lines)
    cnt, step = c.val(cs[-2]), c.val(cs[-1])
    m = MASKS[f[1][-1].size]
    vm = "_v" if m == 0xFFFF else f"(_v & {m})"
    if end.isdigit() and start.isdigit():  # constant bounds: direction known now
        e, s = int(end), int(start)
        sign = "+" if s <= e else "-"
        lines.append(f"_v = ({cnt} {sign} {step}) & 65535")
        c.store(f[1], "_v", lines)
        return ("cond", f"{min(s, e)} <= {vm} <= {max(s, e)}", f[2])
    lines.append(f"_e = {end}; _s = {start}; _c = {cnt}; _st = {step}")
    lines.append("_v = ((_c + _st) if _s <= _e else (_c - _st)) & 65535")
    c.store(f[1], "_v", lines)
    inside = f"(_s <= {vm} <= _e if _s <= _e else _e <= {vm} <= _s)"
    return ("cond", inside, f[2])


@BS2.define(oc.OP_BRANCH, arity=(1,), base_us=300, fields=_branch_fields,
            targets=lambda ins: list(ins.fields[0]), text=_branch_text)
def _emit_branch(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    targets = ins.fields[0]
    lines.append(f"_i = {args[-1]}")
    return ("dyn", f"({targets!r}[_i] if _i < {len(targets)} else {ins.end})")


@BS2.define(oc.OP_LOOKUP, arity=(1,), base_us=250, fields=_lookup_fields,
            check=_check_list(0, True), text=_lookup_text)
def _emit_lookup(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    vals = [c.val(c.inline(e, lines)[-1]) for e in ins.fields[0]]
    lines.append(f"_i = {args[-1]}")
    lines.append(f"if _i < {len(vals)}:")
    body: list[str] = []
    c.store(ins.fields[1], f"({', '.join(vals)},)[_i]", body)
    lines.extend("    " + b for b in body)
    return None


@BS2.define(oc.OP_LOOKDOWN, arity=(1,), base_us=250, fields=_lookdown_fields,
            check=_check_list(1, True), text=_lookup_text)
def _emit_lookdown(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    cmp, exprs, wr = ins.fields
    vals = [c.val(c.inline(e, lines)[-1]) for e in exprs]
    # an if/elif chain: items compared in order, the first match stored, and nothing
    # allocated (no tuple, no iterator) when it runs
    lines.append(f"_x = {args[-1]}")
    pycmp = PYCMP.get(cmp, "==")
    body: list[str]
    if len(vals) > MAX_ELIF:  # flat: the first match is kept, later items not compared
        lines.append("_k = -1")
        lines.append(f"if _x {pycmp} {vals[0]}: _k = 0")
        lines.extend(f"if _k < 0 and _x {pycmp} {v}: _k = {k}"
                     for k, v in enumerate(vals) if k)
        lines.append("if _k >= 0:")
        body = []
        c.store(wr, "_k", body)
        lines.extend("    " + b for b in body)
        return None
    for k, v in enumerate(vals):
        lines.append(f"{'elif' if k else 'if'} _x {pycmp} {v}:")
        body = []
        c.store(wr, str(k), body)
        lines.extend("    " + b for b in body)
    return None


@BS2.define(oc.OP_RANDOM, arity=(1,), base_us=200, fields=store_field, check=_check_store(0),
            text=store_text)
def _emit_random(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    c.store(ins.fields[0], f"RND({args[-1]})", lines)
    return None


@BS2.define(oc.OP_READ, arity=(1,), base_us=470, fields=_read_fields, check=_check_store(1),
            text=store_text)
def _emit_read(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    c.store(ins.fields[1], f"ee[{args[-1]} & 2047]", lines)
    return None


@BS2.define(oc.OP_WRITE, arity=(2,), base_us=5920, fields=address_field, source_order=(1, 0))
def _emit_write(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    # the byte and the write count inline; the helper only when the byte changes, and
    # the block is left at once if that changed compiled code
    lines.append(f"_l = {args[-1]} & 2047; _w = {args[-2]} & 255; EW[_l] += 1")
    lines.append(("exit_if", "ee[_l] != _w and WRITE(_l, _w)", ins.end))
    return None


@BS2.define(oc.OP_PAUSE, arity=(1,), base_us=380)
def _emit_pause(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    lines.append(f"t += {args[-1]} * 1000")
    return None


def _pin_op(what: str) -> Emitter:
    """HIGH, LOW, TOGGLE, INPUT, OUTPUT, REVERSE: one helper call naming the operation."""

    def emit(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
        lines.append(f"PINOP(t, {args[-1]}, {what!r})")
        return None

    emit.__name__ = f"_emit_{what.lower()}"
    return emit


for _op in (oc.OP_HIGH, oc.OP_LOW, oc.OP_TOGGLE, oc.OP_INPUT, oc.OP_OUTPUT, oc.OP_REVERSE):
    BS2.define(_op, arity=(1,), base_us=100)(_pin_op(oc.OPCODE_NAMES[_op]))


@BS2.define(oc.OP_PULSOUT, arity=(2,), base_us=220, source_order=(1, 0))
def _emit_pulsout(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    lines.append(f"t = PULSOUT(t, {args[-1]}, {args[-2]})")
    return None


def _measure(helper: str) -> Emitter:
    """PULSIN, RCTIME, COUNT: the helper returns the time and the value stored."""

    def emit(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
        lines.append(f"t, _v = {helper}(t, {args[-1]}, {args[-2]})")
        c.store(ins.fields[0], "_v", lines)
        return None

    emit.__name__ = f"_emit_{helper.lower()}"
    return emit


for _op in (oc.OP_PULSIN, oc.OP_RCTIME, oc.OP_COUNT):
    BS2.define(_op, arity=(2,), base_us=250, fields=store_field, check=_check_store(0),
               text=store_text, source_order=(1, 0))(_measure(oc.OPCODE_NAMES[_op]))


@BS2.define(oc.OP_FREQOUT1, arity=(3,), base_us=260)
def _emit_freqout1(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    pin, dur, f1 = args[-3:]
    lines.append(f"t = FREQOUT(t, {pin}, {dur}, {f1}, 0)")
    return None


@BS2.define(oc.OP_FREQOUT2, arity=(4,), base_us=260)
def _emit_freqout2(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    pin, dur, f1 = args[-4:-1]
    lines.append(f"t = FREQOUT(t, {pin}, {dur}, {f1}, {args[-1]})")
    return None


@BS2.define(oc.OP_DTMFOUT, arity=(3,), fields=list_field, check=_check_list(0, False),
            text=_dtmf_text, source_order=(0, 2, 1))
def _emit_dtmfout(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    keys = [c.val(c.inline(e, lines)[-1]) for e in ins.fields[0]]
    lines.append(f"t = DTMF(t, {args[-3]}, {args[-1]}, {args[-2]}, ({', '.join(keys)},))")
    return None


def _pairs(c: BlockCompiler, ins: Instr, lines: list) -> str:
    """Python tuple of the (first, second) values of each item of a list field."""
    pairs = []
    for e in ins.fields[0]:
        vs = c.inline(e, lines)
        pairs.append(f"({c.val(vs[-2])}, {c.val(vs[-1])})")
    return f"({', '.join(pairs)},)"


@BS2.define(oc.OP_XOUT, arity=(2,), fields=list_field, check=_check_pairs, text=_xout_text)
def _emit_xout(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    pairs = _pairs(c, ins, lines)
    lines.append(f"t = XOUT(t, {args[-2]}, {args[-1]}, {pairs})")
    return None


@BS2.define(oc.OP_PWM, arity=(3,), source_order=(2, 0, 1))
def _emit_pwm(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    lines.append(f"t = PWM(t, {args[-1]}, {args[-3]}, {args[-2]})")
    return None


@BS2.define(oc.OP_NAP, arity=(1,), base_us=200, fields=address_field)
def _emit_nap(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    lines.append(f"t = NAP(t, {args[-1]})")
    return None


@BS2.define(oc.OP_SLEEP, arity=(1,), base_us=200, fields=address_field)
def _emit_sleep(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    lines.append(f"t = SLEEP(t, {args[-1]})")
    return None


@BS2.define(oc.OP_SEROUT_NOFLOW, arity=(2, 3), base_us=200, fields=list_field,
            check=_check_serout, text=_serout_text)
def _emit_serout(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    data = c.serout_data(ins, lines)
    pace = args[-3] if len(args.real) >= 3 else "0"
    lines.append(f"t = SEROUT(t, {args[-1]}, {args[-2]}, {pace}, {data})")
    return None


@BS2.define(oc.OP_SEROUT_FLOW, arity=(3, 5), base_us=200, fields=list_field,
            check=_check_serout, targets=_serial_targets, text=_serout_text)
def _emit_serout_flow(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    data = c.serout_data(ins, lines)
    return ("serin", f"SEROUTF(t, {ins.addr}, ({', '.join(args.real)},), {data})")


@BS2.define(oc.OP_SHIFTOUT, arity=(3,), fields=list_field, check=_check_pairs,
            text=_shift_text, source_order=(1, 2, 0))
def _emit_shiftout(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    pairs = _pairs(c, ins, lines)
    lines.append(f"t = SHIFTOUT(t, {args[-2]}, {args[-1]}, {args[-3]}, {pairs})")
    return None


@BS2.define(oc.OP_SHIFTIN, arity=(3,), fields=_shiftin_fields, check=_check_shiftin,
            text=_shift_text, source_order=(1, 2, 0))
def _emit_shiftin(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    counts = [c.val(c.inline(e, lines)[-2]) for e, _ in ins.fields[0]]
    lines.append(
        f"t, _vs = SHIFTIN(t, {args[-2]}, {args[-1]}, {args[-3]}, ({', '.join(counts)},))"
    )
    for k, (_, wr) in enumerate(ins.fields[0]):
        c.store(wr, f"_vs[{k}]", lines)
    return None


@BS2.define(oc.OP_BUTTON, arity=(6,), fields=_button_fields, check=_check_store(0),
            targets=_field_target(1), text=_jump_text(1), source_order=(5, 0, 1, 2, 4, 3))
def _emit_button(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    down, delay, rate, dest, ws, pin = args[-6:]
    lines.append(f"t, _w, _b = BUTTON(t, {pin}, {down}, {delay}, {rate}, {ws}, {dest})")
    c.store(ins.fields[0], "_w", lines)
    return ("cond", "_b", ins.fields[1])


def _emit_serin(c: BlockCompiler, ins: Instr, args: Args, lines: list) -> Exit:
    return ("serin", f"SERIN(t, {ins.addr}, ({', '.join(args.real)},))")


BS2.define(oc.OP_SERIN_NOFLOW, arity=(3, 4, 5), base_us=300, fields=_serin_fields,
           check=_check_serin, targets=_serial_targets, text=_serin_text)(_emit_serin)
BS2.define(oc.OP_SERIN_FLOW, arity=(4, 5, 6), base_us=300, fields=_serin_fields,
           check=_check_serin, targets=_serial_targets, text=_serin_text)(_emit_serin)

__all__ = ["BS2", "Args", "Instruction", "InstructionSet", "address_field", "line", "list_field",
           "no_fields", "plain_text", "store_field", "store_text"]

"""A slow, direct interpreter of the BS2's tokens: one decoded instruction at a time.

The VM (stampgen.vm.machine) compiles traces of instructions into Python: GOTO and GOSUB are
followed inline, RETURNs matched at compile time, loops become `while`, fetch costs are summed
and added only where time is observed. This interpreter runs the same decoded instructions a
second way with nothing folded, following tokens.md §4/§8 and semantics.md §2-§5 directly, so
that a surprising result of the VM can be checked (`stampgen emulate --reference`) and the
differential test (tests/test_vm_reference.py) can compare everything observable.

It shares with the VM only the instruction table (stampgen.vm.instructions: decoding, names
and base costs), the number formatter and the operator helpers of stampgen.vm.ops (tested
against the manuals). It runs the instructions of SUPPORTED, DEBUG only on pin 16, and no
devices (an input pin reads 0).
"""

from __future__ import annotations

import math

from stampgen.errors import StampgenError
from stampgen.pbasic import opcodes as oc
from stampgen.vm import ops
from stampgen.vm.decode import Instr, Item, Stream, decode_at, header
from stampgen.vm.instructions import BS2, InstructionSet
from stampgen.vm.ops import format_number, random_next
from stampgen.vm.timing import table_cost

#: what the reference interpreter runs (DEBUG only on pin 16)
SUPPORTED = frozenset({
    oc.OP_END, oc.OP_DONE, oc.OP_GOTO, oc.OP_IF, oc.OP_GOSUB, oc.OP_RETURN, oc.OP_NEXT,
    oc.OP_LOOKUP, oc.OP_LOOKDOWN, oc.OP_BRANCH, oc.OP_RANDOM, oc.OP_READ, oc.OP_WRITE,
    oc.OP_PAUSE, oc.OP_PULSOUT, oc.OP_HIGH, oc.OP_LOW, oc.OP_TOGGLE, oc.OP_INPUT, oc.OP_OUTPUT,
    oc.OP_REVERSE, oc.OP_SEROUT_NOFLOW,
})


class Unsupported(StampgenError):
    """The program uses something the reference interpreter does not run."""

    def __init__(self, ins: Instr, what: str) -> None:
        names = ", ".join(sorted(oc.OPCODE_NAMES[op] for op in SUPPORTED))
        thing = f"{ins.name} (at bit address {ins.addr})" if what == "instruction" else \
            f"{what} (at bit address {ins.addr})"
        super().__init__(f"the reference interpreter does not run {thing}; it runs {names}")
        self.address = ins.addr


def supported(ins: Instr) -> bool:
    """True when the reference interpreter runs this instruction."""
    if ins.op not in SUPPORTED:
        return False
    return ins.op != oc.OP_SEROUT_NOFLOW or ins.pushes[-1:] == (Item("const", 16),)


# ---- the expression stack interpreter (tokens.md §2, semantics.md §3) --------------------------

BITS = (1, 4, 8, 16)  # bit, nib, byte, word
UNITS = (256, 64, 32, 16)  # how many of each fit in the 32-byte RAM


UNARY = {
    oc.SQR: math.isqrt,
    oc.ABS: lambda a: (65536 - a) & 0xFFFF if a & 0x8000 else a,
    oc.NOT: lambda a: a ^ 0xFFFF,
    oc.NEG: lambda a: (65536 - a) & 0xFFFF,
    oc.DCD: lambda a: 1 << (a & 15),
    oc.NCD: lambda a: a.bit_length(),
    oc.SIN: lambda a: ops.SIN_TABLE[a & 255],
    oc.COS: lambda a: ops.SIN_TABLE[(a + 64) & 255],
}
BINARY = {
    oc.AND: lambda a, b: a & b,
    oc.OR: lambda a, b: a | b,
    oc.XOR: lambda a, b: a ^ b,
    oc.MIN: lambda a, b: b if a < b else a,
    oc.MAX: lambda a, b: b if a > b else a,
    oc.ADD: lambda a, b: (a + b) & 0xFFFF,
    oc.SUB: lambda a, b: (a - b) & 0xFFFF,
    oc.MULMID: lambda a, b: (a * b >> 8) & 0xFFFF,
    oc.MUL: lambda a, b: (a * b) & 0xFFFF,
    oc.MULHIGH: lambda a, b: (a * b) >> 16,
    oc.MOD: ops.op_mod,
    oc.DIV: ops.op_div,
    oc.DIG: ops.op_dig,
    oc.SHL: ops.op_shl,
    oc.SHR: ops.op_shr,
    oc.REV: ops.op_rev,
    oc.HYP: ops.op_hyp,
    oc.ATN: ops.op_atn,
    oc.GE: lambda a, b: 0xFFFF if a >= b else 0,
    oc.LE: lambda a, b: 0xFFFF if a <= b else 0,
    oc.EQ: lambda a, b: 0xFFFF if a == b else 0,
    oc.NE: lambda a, b: 0xFFFF if a != b else 0,
    oc.GT: lambda a, b: 0xFFFF if a > b else 0,
    oc.LT: lambda a, b: 0xFFFF if a < b else 0,
}


def _locate(size: int, unit: int) -> tuple[int, int, int]:
    """(word, shift, mask) of variable number `unit` of a size, wrapping inside the RAM."""
    bitpos = (unit % UNITS[size]) * BITS[size]
    return bitpos >> 4, bitpos & 15, (1 << BITS[size]) - 1


def interpret(items: tuple[Item, ...], words: list[int]) -> list[int]:
    """Run items on a value stack over 16 RAM words (no devices: INS = OUTS & DIRS)."""
    stack: list[int] = []
    for it in items:
        if it.kind == "const":
            stack.append(it.value)
        elif it.kind == "unary":
            stack.append(UNARY[it.value](stack.pop()))
        elif it.kind == "binary":
            b, a = stack.pop(), stack.pop()
            stack.append(BINARY[it.value](a, b))
        else:
            unit = it.addr + (stack.pop() if it.indexed else 0)
            w, s, m = _locate(it.size, unit)
            if it.kind == "read":
                word = words[1] & words[2] if w == 0 else words[w]
                stack.append(word >> s & m)
            else:
                value = stack.pop()
                if w:  # INS is read-only
                    words[w] = words[w] & ~(m << s) & 0xFFFF | (value & m) << s
    return stack




class Reference:
    """One instruction at a time over 16 RAM words, a 2 KB EEPROM and the pins.

    `step()` runs one instruction (False after END); `run(until_us)` steps to END or the time
    limit. Unsupported raises for an instruction it does not run (see SUPPORTED).
    """

    def __init__(self, image: bytes, table: InstructionSet = BS2) -> None:
        self.table = table
        self.ee = bytearray(image)
        self.words = [0] * 16
        self.t = 0
        self.count = 0
        self.debug = bytearray()
        #: every output event: ("level", t, pin, value, output), ("pulse", t, pin, width_us),
        #: ("serial", t, pin, byte, baud), as a Device would see them
        self.events: list[tuple] = []
        self.stack = [0] * 4
        self.sp = 0
        self.reported = (0, 0)  # (dirs, outs) last told to the devices
        self._decoded: dict[int, Instr] = {}
        self._stream = Stream(self.ee)
        self.pc, _ = header(self._stream)

    def instr(self, pc: int) -> Instr:
        """The decoded instruction at `pc` (decoded again after a WRITE changes a byte)."""
        if pc not in self._decoded:
            self._decoded[pc] = decode_at(self._stream, pc, self.table)
        return self._decoded[pc]

    def sync(self) -> None:
        """Level events for every pin whose direction or driven level changed."""
        dirs, outs = self.words[2], self.words[1]
        ld, lo = self.reported
        for p in range(16):
            bit = 1 << p
            if (dirs ^ ld) & bit or ((outs ^ lo) & dirs) & bit:
                self.events.append(("level", self.t, p, int(bool(outs & bit)), bool(dirs & bit)))
        self.reported = (dirs, outs)

    def store(self, wr: tuple, value: int) -> None:
        """Store through a `Wr` field: the value is what the write item pops."""
        stack = interpret(wr[:-1], self.words) + [value]
        self._run(stack, wr[-1:])

    def _run(self, stack: list[int], items: tuple) -> None:
        before = (self.words[1], self.words[2])
        words = self.words
        # interpret() starts from an empty stack: feed it the pending values as constants
        interpret(tuple(Item("const", v) for v in stack) + items, words)
        if (words[1], words[2]) != before:
            self.sync()

    def ram_byte(self, a: int) -> int:
        w = self.words[(a & 31) >> 1]
        if (a & 31) >> 1 == 0:
            w = self.words[1] & self.words[2]
        return w >> 8 if a & 1 else w & 255

    def step(self) -> bool:
        """Run one instruction; False after END."""
        ins = self.instr(self.pc)
        if ins.op not in SUPPORTED:
            raise Unsupported(ins, "instruction")
        self.count += 1
        self.t += table_cost(self.table, ins.op, ins.nitems)
        before = (self.words[1], self.words[2])
        args = interpret(ins.pushes, self.words)
        if (self.words[1], self.words[2]) != before:
            self.sync()
        op, f, nxt = ins.op, ins.fields, ins.end
        self.pc = nxt
        if op == oc.OP_END:
            return False
        if op == oc.OP_DONE:  # LET: its store ran with the pushed items
            pass
        elif op == oc.OP_GOTO:
            self.pc = f[0]
        elif op == oc.OP_IF:
            if args[-1]:
                self.pc = f[0]
        elif op == oc.OP_GOSUB:
            self.stack[self.sp & 3] = f[0]
            self.sp += 1
            self.pc = f[1]
        elif op == oc.OP_RETURN:
            self.sp -= 1
            slot = 14 * self.stack[self.sp & 3]
            self.pc = self._stream.address(slot, slot)
        elif op == oc.OP_NEXT:
            end, start = args[-2], args[-1]
            count, stepv = interpret(f[0], self.words)[-2:]
            v = (count + stepv if start <= end else count - stepv) & 0xFFFF
            self.store(f[1], v)
            v &= (1, 15, 255, 0xFFFF)[f[1][-1].size]
            if min(start, end) <= v <= max(start, end):
                self.pc = f[2]
        elif op == oc.OP_LOOKUP:
            if args[-1] < len(f[0]):
                self.store(f[1], interpret(f[0][args[-1]], self.words)[-1])
        elif op == oc.OP_LOOKDOWN:
            cmp, items, wr = f
            for k, e in enumerate(items):
                if BINARY[cmp](args[-1], interpret(e, self.words)[-1]):
                    self.store(wr, k)
                    break
        elif op == oc.OP_READ:
            self.store(f[1], self.ee[args[-1] & 2047])
        elif op == oc.OP_WRITE:
            loc, value = args[-1] & 2047, args[-2] & 255
            if self.ee[loc] != value:
                self.ee[loc] = value
                self._stream = Stream(self.ee)
                self._decoded.clear()
        elif op == oc.OP_PAUSE:
            self.t += args[-1] * 1000
        elif op == oc.OP_PULSOUT:
            pin, width = args[-1] & 15, 2 * args[-2]
            self.words[2] |= 1 << pin
            self.sync()
            if width:
                self.events.append(("pulse", self.t, pin, width))
            self.t += width
        elif op in (oc.OP_HIGH, oc.OP_LOW, oc.OP_TOGGLE, oc.OP_INPUT, oc.OP_OUTPUT):
            bit = 1 << (args[-1] & 15)
            if op == oc.OP_INPUT:
                self.words[2] &= ~bit & 0xFFFF
            else:
                self.words[2] |= bit
            if op == oc.OP_HIGH or (op == oc.OP_TOGGLE and not self.words[1] & bit):
                self.words[1] |= bit
            elif op == oc.OP_LOW or op == oc.OP_TOGGLE:
                self.words[1] &= ~bit & 0xFFFF
            self.sync()
        elif op == oc.OP_REVERSE:
            self.words[2] ^= 1 << (args[-1] & 15)
            self.sync()
        elif op == oc.OP_BRANCH:
            if args[-1] < len(f[0]):
                self.pc = f[0][args[-1]]
        elif op == oc.OP_RANDOM:
            self.store(f[0], random_next(args[-1]))
        elif op == oc.OP_SEROUT_NOFLOW:
            self.serout(ins, args, f[0])
        else:
            raise Unsupported(ins, "instruction")
        return True

    def serout(self, ins: Instr, args: list[int], items: tuple) -> None:
        """DEBUG: the output items' bytes to the programming port at 9600 baud."""
        pin, mode = args[-1], args[-2]
        if pin < 16 or mode & 0x3FFF != 84:  # not 7E1 either: its bytes carry parity
            raise Unsupported(ins, "SEROUT to a pin or at a baud "
                              "mode other than DEBUG's (pin 16, 9600 8N1)")
        pace = args[-3] if len(args) == 3 else 0
        data = bytearray()
        for e in items:
            vals = interpret(e, self.words)
            if len(vals) == 1:
                data.append(vals[0] & 255)
            elif len(vals) == 2 and vals[0] & oc.FMT_BASE:
                data += format_number(vals[0], vals[1])
            elif len(vals) == 2:  # STR addr{|$200}, n
                for i in range(vals[1]):
                    b = self.ram_byte((vals[0] & 255) + i)
                    if vals[0] & oc.STR_NO_LENGTH and b == 0:
                        break
                    data.append(b)
            else:  # REP char, $400, n
                data += bytes([vals[0] & 255]) * vals[2]
        for b in data:
            self.debug.append(b)
            self.events.append(("serial", self.t, 16, b, 9600))
            self.t += 10 * (84 + 20) + pace * 1000

    def run(self, until_us: float = math.inf) -> str:
        """Step until END ('end') or virtual time `until_us` ('time')."""
        while self.t < until_us:
            if not self.step():
                return "end"
        return "time"


__all__ = ["BINARY", "SUPPORTED", "UNARY", "Reference", "Unsupported", "interpret", "supported"]

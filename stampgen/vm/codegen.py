"""Compile decoded instructions into Python: one function per basic block.

A block starts at a bit address and runs straight-line instructions up to the first control
transfer (GOTO, IF, NEXT, GOSUB, RETURN, BRANCH, BUTTON, END, STOP), a WRITE (which may change the
program), or a SERIN or flow-controlled SEROUT (which may have to wait and is then retried from
its start). The generated
function takes the virtual time `t` (µs) and returns `(next_address, t)`.

Expressions become Python expressions over `r`, the 16-word RAM list (word 0 = INS, 1 = OUTS,
2 = DIRS), with every operator masked to 16 bits. Reads of INS ask the pins at the current virtual
time; writes to OUTS/DIRS tell the devices. The fixed part of each instruction's time is folded into
constants and added to `t` only where the time is observed (I/O, exits), so pure arithmetic costs
no clock updates.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from types import CodeType

from stampgen.pbasic import opcodes as oc
from stampgen.vm.decode import (
    DecodeError,
    Instr,
    Item,
    Stream,
    decode_at,
    static_values,
)
from stampgen.vm.instructions import (
    BS2,
    CRASH_PC,
    END_PC,
    MAX_ELIF,
    PYCMP,
    STOP_PC,
    WAIT_PC,
    Args,
    InstructionSet,
)
from stampgen.vm.timing import table_cost

N_PCS = 16388
N_ADDRESSES = 16384  # real code addresses: 0 .. N_ADDRESSES - 1

MAX_BLOCK = 48  # instructions per block, so that the time limit is checked often enough

SERIN_OPS = (oc.OP_SERIN_NOFLOW, oc.OP_SERIN_FLOW)
#: instructions that may have to wait (for input, or for a flow-control "go") and are then
#: retried from their own address: each starts a block and leaves it through its helper
WAITING_OPS = (*SERIN_OPS, oc.OP_SEROUT_FLOW)

_T_WORD = re.compile(r"\bt\b")
_TIMED = re.compile(r"t(, _\w+)* \+?= ")  # a line that advances the clock by a run-time duration

#: deepest expression tree written as one Python expression. A deeper one (a valid PBASIC
#: expression has up to 70 items, a damaged or hand-made stream any number) has its subtrees
#: computed into temporaries first: Python refuses 200 nested parentheses ("too many nested
#: parentheses") and a node adds up to 3; `val` also recurses once per level.
MAX_DEPTH = 32

# Expression nodes are tuples: ('c', value) constant, ('r', size, addr) variable read,
# ('ri', size, base, index, depth) indexed read, ('u', op, a, depth), ('b', op, a, b, depth),
# ('v', python_name) a value already computed; depth is the node's height in the tree.


def _is_const(n: tuple) -> bool:
    return n[0] == "c"


def _height(n: tuple) -> int:
    """Levels of operators and indexed reads in the node's tree (0 for a leaf)."""
    return n[-1] if n[0] in ("u", "b", "ri") else 0


def _below_16(n: tuple) -> bool:
    """True when the node's value is surely 0..15: a shift by it needs no check for >= 16.

    A constant under 16, a NIB or BIT variable, or anything ANDed with a constant under 16.
    """
    if n[0] == "c":
        return n[1] < 16
    if n[0] == "r":
        return n[1] in (oc.SIZE_NIB, oc.SIZE_BIT)
    if n[0] == "b" and n[1] == oc.AND:
        return any(m[0] == "c" and m[1] < 16 for m in (n[2], n[3]))
    return False


def _boolish(n: tuple) -> bool:
    """True when the node can only be 0 or $FFFF (a comparison and logic over comparisons)."""
    if n[0] == "b":
        if n[1] in PYCMP:
            return True
        if n[1] in (oc.AND, oc.OR, oc.XOR):
            return _boolish(n[2]) and _boolish(n[3])
    if n[0] == "u" and n[1] == oc.NOT:
        return _boolish(n[2])
    return False


def read_code(size: int, addr: int) -> str:
    """Python for reading a variable at a constant address."""
    if size == oc.SIZE_WORD:
        return "INS(t)" if addr == 0 else f"r[{addr}]"
    if size == oc.SIZE_BYTE:
        w, hi = addr >> 1, addr & 1
        src = "INS(t)" if w == 0 else f"r[{w}]"
        return f"({src} >> 8)" if hi else f"({src} & 255)"
    if size == oc.SIZE_NIB:
        w, s = addr >> 2, (addr & 3) * 4
        src = "INS(t)" if w == 0 else f"r[{w}]"
        return f"({src} >> 12)" if s == 12 else f"(({src} >> {s}) & 15)"
    w, s = addr >> 4, addr & 15
    if w == 0:
        return f"INB(t, {s})"
    return f"((r[{w}] >> {s}) & 1)"


def write_code(size: int, addr: int, v: str) -> list[str]:
    """Python statements storing the 16-bit value expression `v` into a variable (truncated)."""
    if size == oc.SIZE_WORD:
        w = addr
        if w == 0:
            return [f"_ = {v}"]  # INS is read-only: the store is lost
        lines = [f"r[{w}] = {v}"]
    else:
        if size == oc.SIZE_BYTE:
            w, s, m = addr >> 1, (addr & 1) * 8, 255
        elif size == oc.SIZE_NIB:
            w, s, m = addr >> 2, (addr & 3) * 4, 15
        else:
            w, s, m = addr >> 4, addr & 15, 1
        if w == 0:
            return [f"_ = {v}"]
        keep = 0xFFFF ^ (m << s)
        shifted = f"(({v}) & {m})" if s == 0 else f"((({v}) & {m}) << {s})"
        lines = [f"r[{w}] = (r[{w}] & {keep}) | {shifted}"]
    if w in (1, 2):
        lines.append("SYNC(t)")
    return lines


@dataclass
class Block:
    """A compiled block: its function, instruction count and lowest EEPROM byte read."""

    fn: Callable[[int], tuple[int, int]]
    count: int
    low_byte: int
    source: str
    code: CodeType | None = None  # module code, reusable by machines with the same image


class BlockCompiler:
    """Generates and compiles the Python source of blocks for one Machine."""

    def __init__(self, env: dict, table: InstructionSet = BS2) -> None:
        self.env = env  # globals of the generated code (RAM, EEPROM, helpers)
        self.table = table  # the emitters and costs of the instructions
        self.tmp = 0

    # ---- expressions ----------------------------------------------------------------------

    def _fresh(self) -> str:
        self.tmp += 1
        return f"_{self.tmp}"

    def run_items(self, items: Iterable[Item], stack: list, lines: list,
                  value: str | None = None) -> None:
        """Symbolically run items on `stack`, appending Python for their stores to `lines`.

        `value` names the Python value a write item consumes when the stack holds nothing for it
        (the result an instruction stores through its `Wr` field).
        """
        for it in items:
            k = it.kind
            if k == "const":
                stack.append(("c", it.value))
            elif k == "read":
                if it.indexed:
                    idx = stack.pop() if stack else ("c", 0)
                    self._push(stack, ("ri", it.size, it.addr, idx, _height(idx) + 1), lines)
                else:
                    stack.append(("r", it.size, it.addr))
            elif k == "unary":
                a = stack.pop() if stack else ("c", 0)
                self._push(stack, ("u", it.value, a, _height(a) + 1), lines)
            elif k == "binary":
                b = stack.pop() if stack else ("c", 0)
                a = stack.pop() if stack else ("c", 0)
                self._push(stack, ("b", it.value, a, b, max(_height(a), _height(b)) + 1), lines)
            else:  # write
                idx = (stack.pop() if stack else ("c", 0)) if it.indexed else None
                if stack:
                    val = self.val(stack.pop())
                elif value is not None:
                    val = value
                else:
                    val = "0"
                # later items must see the values pushed before this store
                self._spill(stack, lines)
                if idx is None:
                    lines.extend(write_code(it.size, it.addr, val))
                else:
                    lines.append(f"WR(t, {it.size}, {it.addr} + {self.val(idx)}, {val})")

    def _spill(self, stack: list, lines: list) -> None:
        """Compute every non-constant value on the stack into a temporary, bottom first (the
        order the BS2 evaluates them in), so that what runs next cannot change them."""
        for i, node in enumerate(stack):
            if not _is_const(node) and node[0] != "v":
                name = self._fresh()
                lines.append(f"{name} = {self.val(node)}")
                stack[i] = ("v", name)

    def _push(self, stack: list, node: tuple, lines: list) -> None:
        """Push an operator node; one deeper than MAX_DEPTH is computed into a temporary first
        (after the values below it, to keep the evaluation order)."""
        if node[-1] > MAX_DEPTH:
            self._spill(stack, lines)
            name = self._fresh()
            lines.append(f"{name} = {self.val(node)}")
            node = ("v", name)
        stack.append(node)

    def val(self, n: tuple) -> str:
        """Python expression for a node's 16-bit value."""
        kind = n[0]
        if kind == "c":
            return str(n[1])
        if kind == "v":
            return n[1]
        if kind == "r":
            return read_code(n[1], n[2])
        if kind == "ri":
            return f"RD(t, {n[1]}, {n[2]} + {self.val(n[3])})"
        if kind == "u":
            op, a = n[1], self.val(n[2])
            if op == oc.SQR:
                return f"isqrt({a})"
            if op == oc.ABS:
                if n[2][0] == "r" and n[2][1] == oc.SIZE_WORD and n[2][2] != 0:
                    # a word variable (reading it twice is free): op_abs inlined
                    return f"((-{a} & 65535) if {a} & 32768 else {a})"
                return f"ABS({a})"
            if op == oc.NOT:
                return f"({a} ^ 65535)"
            if op == oc.NEG:
                return f"(-{a} & 65535)"
            if op == oc.DCD:
                return f"(1 << ({a} & 15))"
            if op == oc.NCD:
                return f"({a}).bit_length()"
            if op == oc.COS:
                return f"COS[{a} & 255]"
            return f"SIN[{a} & 255]"
        op, an, bn = n[1], n[2], n[3]
        a, b = self.val(an), self.val(bn)
        bc = bn[1] if bn[0] == "c" else None
        if op in PYCMP:
            return f"(65535 if {a} {PYCMP[op]} {b} else 0)"
        simple = {oc.AND: "&", oc.OR: "|", oc.XOR: "^"}
        if op in simple:
            return f"({a} {simple[op]} {b})"
        if op == oc.ADD:
            return f"(({a} + {b}) & 65535)"
        if op == oc.SUB:
            return f"(({a} - {b}) & 65535)"
        if op == oc.MUL:
            return f"(({a} * {b}) & 65535)"
        if op == oc.MULHIGH:
            return f"(({a} * {b}) >> 16)"
        if op == oc.MULMID:
            return f"((({a} * {b}) >> 8) & 65535)"
        if op == oc.MIN:
            return f"max({a}, {b})"
        if op == oc.MAX:
            return f"min({a}, {b})"
        if op == oc.DIV:
            return f"({a} // {bc})" if bc else f"DIV({a}, {b})"
        if op == oc.MOD:
            return f"({a} % {bc})" if bc else f"MOD({a}, {b})"
        if op == oc.SHL:
            if _below_16(bn):
                return f"(({a} << {b}) & 65535)"
            return f"SHL({a}, {b})"
        if op == oc.SHR:
            if _below_16(bn):
                return f"({a} >> {b})"
            return f"SHR({a}, {b})"
        if op == oc.DIG:
            if bc is not None and bc < 6:
                return f"(({a} // {10 ** bc}) % 10)"
            return f"DIG({a}, {b})"
        if op == oc.REV:
            return f"REV({a}, {b})"
        if op == oc.HYP:
            return f"HYP({a}, {b})"
        if op == oc.ATN:
            return f"ATN({a}, {b})"
        raise AssertionError(op)

    def cond(self, n: tuple) -> str:
        """Python truth expression for an IF condition (non-zero = true)."""
        if n[0] == "b" and n[1] in PYCMP:
            return f"({self.val(n[2])} {PYCMP[n[1]]} {self.val(n[3])})"
        if n[0] == "b" and n[1] in (oc.AND, oc.OR, oc.XOR) and _boolish(n):
            a, b = self.cond(n[2]), self.cond(n[3])
            word = {oc.AND: "and", oc.OR: "or", oc.XOR: "!="}[n[1]]
            return f"({a} {word} {b})"
        if n[0] == "u" and n[1] == oc.NOT and _boolish(n):
            return f"(not {self.cond(n[2])})"
        return self.val(n)

    def inline(self, items: Iterable[Item], lines: list) -> list[tuple]:
        """Values an inline (E0) expression leaves, as nodes."""
        stack: list = []
        self.run_items(items, stack, lines)
        return stack

    def store(self, wr: Iterable[Item], value: str, lines: list) -> None:
        """Store the Python value `value` through a `Wr` field."""
        self.run_items(wr, [], lines, value)

    # ---- instructions ---------------------------------------------------------------------

    def instruction(self, ins: Instr, lines: list) -> tuple | None:
        """Append Python for one instruction to `lines`; returns how control leaves it.

        None: it falls through to the next instruction. Otherwise one of ('goto', addr),
        ('gosub', id, addr), ('return',), ('cond', python_condition, addr) (a jump taken when
        the condition holds, else fall through), ('dyn', python_address), ('halt', pc) or
        ('serin', python_call) (SERIN / flow-controlled SEROUT: the helper returns the next
        address and time). `lines` may hold ('exit_if', condition, addr) markers: leave the
        block for addr when the condition holds. The Python itself is the instruction table's
        emitter's (stampgen.vm.instructions).
        """
        stack: list = []
        self.run_items(ins.pushes, stack, lines)
        return self.table[ins.op].emit(self, ins, Args(stack, [self.val(n) for n in stack]), lines)

    def serout_data(self, ins: Instr, lines: list[str]) -> str:
        """Python expression of the bytes a SEROUT / DEBUG output sequence sends."""
        parts: list[str] = []  # Python expressions of bytes-like pieces
        lit = bytearray()
        for e in ins.fields[0]:
            vals = static_values(e)
            nodes = self.inline(e, lines)
            if len(nodes) == 1:
                if nodes[0][0] == "c":
                    lit.append(nodes[0][1] & 255)
                    continue
                piece = f"BYTE1({self.val(nodes[0])})"
            elif len(nodes) == 2 and vals[-2] is not None and vals[-2] & oc.FMT_BASE:
                piece = f"FMT({vals[-2]}, {self.val(nodes[1])})"
            elif len(nodes) == 2:
                piece = f"STRB({self.val(nodes[0])}, {self.val(nodes[1])})"
            else:
                piece = f"BYTE1({self.val(nodes[-3])}) * {self.val(nodes[-1])}"
            if lit:
                parts.append(repr(bytes(lit)))
                lit = bytearray()
            parts.append(piece)
        if lit:
            parts.append(repr(bytes(lit)))
        if len(parts) <= 1:  # adjacent literal bytes were merged into one part above
            return parts[0] if parts else "b''"
        return f"b''.join(({', '.join(parts)},))"

    # ---- blocks ---------------------------------------------------------------------------

    def compile_block(self, stream: Stream, addr: int, slots: list[int]) -> Block:
        """Decode and compile the block at `addr` (DecodeError if its first instruction fails).

        Should Python refuse the generated code (it never did for any image tried, but a limit of
        its compiler must not become a traceback), the block is made again of one instruction,
        and if even that fails the instruction is refused as a DecodeError naming its address.
        """
        try:
            return self._compile_block(stream, addr, slots, MAX_BLOCK)
        except (SyntaxError, RecursionError, MemoryError):
            pass
        try:
            return self._compile_block(stream, addr, slots, 1)
        except (SyntaxError, RecursionError, MemoryError) as exc:
            raise DecodeError(addr, "the instruction is too large for the VM's compiler "
                                    f"({type(exc).__name__}: {exc})") from None

    def _compile_block(self, stream: Stream, addr: int, slots: list[int],
                       limit: int) -> Block:
        """`compile_block` with at most `limit` instructions in the block.

        The block is a trace: it follows GOTO and GOSUB targets, and a RETURN whose GOSUB is in
        the same trace, into one function; conditional jumps (IF, NEXT, BUTTON) become side
        exits and the trace goes on with the fall-through. A jump back to the block's own start
        becomes a `while` loop (checking the time limit on each pass), so a tight loop runs
        without returning to the dispatcher. `slots` is the GOSUB return table.
        """
        self.tmp = 0
        body: list[str] = []  # lines relative to the function body (loop indent added at the end)
        state = {"pend": 0, "loop": False}
        done = 0  # instructions executed along the current path
        pos = addr
        low_bit = addr
        visited: set[int] = set()
        gosubs: list[int] = []  # GOSUB IDs pushed by this trace, innermost last
        predictable = True  # False once a 5th nested GOSUB may have overwritten an entry

        def exit_to(target: int | str, indent: str = "") -> None:
            """Lines that leave the block for `target` (or loop, for the block's own start)."""
            pend = state["pend"]
            if target == addr:
                state["loop"] = True
                if pend:
                    body.append(f"{indent}t += {pend}")
                body.append(f"{indent}N[0] += {done}")
                body.append(f"{indent}if t >= LIM[0]:")
                body.append(f"{indent}    return {addr}, t")
                body.append(f"{indent}continue")
                return
            tpart = f"t + {pend}" if pend else "t"
            body.append(f"{indent}N[0] += {done}")
            body.append(f"{indent}return {target}, {tpart}")

        while True:
            if pos in visited or done >= limit:
                exit_to(pos)
                break
            try:
                ins = decode_at(stream, pos, self.table)
            except DecodeError:
                if done == 0:
                    raise
                exit_to(pos)  # the error is raised if execution gets there
                break
            if ins.op in WAITING_OPS and done > 0:
                exit_to(pos)  # a SERIN starts its own block so that it can be retried
                break
            visited.add(pos)
            lines: list = []
            how = self.instruction(ins, lines)
            done += 1
            low_bit = max(low_bit, ins.end)
            cost = table_cost(self.table, ins.op, ins.nitems)
            texts = [x if isinstance(x, str) else x[1] for x in lines]
            if how is not None and how[0] in ("cond", "dyn", "serin"):
                texts.append(how[1])
            if any(_T_WORD.search(x) for x in texts):
                if state["pend"] + cost:
                    body.append(f"t += {state['pend'] + cost}")
                state["pend"] = 0
            else:
                state["pend"] += cost
            timed = False
            for x in lines:
                if isinstance(x, str):
                    body.append(x)
                    timed = timed or bool(_TIMED.match(x))
                else:
                    body.append(f"if {x[1]}:")
                    exit_to(x[2], "    ")
            nxt = ins.end
            if how is None:
                if timed:  # a long instruction: stop here if it ran past the caller's limit
                    body.append("if t >= LIM[0]:")
                    exit_to(nxt, "    ")
                pos = nxt
                continue
            kind = how[0]
            if kind == "halt":
                exit_to(how[1])
                break
            if kind == "serin":
                body.append(f"N[0] += {done}")
                body.append(f"return {how[1]}")
                break
            if kind == "dyn":
                exit_to(f"{how[1]}")
                break
            if kind == "cond":
                body.append(f"if {how[1]}:")
                exit_to(how[2], "    ")
                pos = nxt
                continue
            if kind == "gosub":
                if len(gosubs) >= 4:
                    predictable = False
                gosubs.append(how[1])
                pos = how[2]
                continue
            if kind == "goto":
                pos = how[1]
                continue
            # return
            if gosubs and predictable and gosubs[-1] < len(slots):
                gid = gosubs.pop()
                body.append("SP[0] -= 1")
                pos = slots[gid]
                continue
            exit_to("RET()")
            break
        indent = "        " if state["loop"] else "    "
        src = "def _block(t):\n"
        if state["loop"]:
            src += "    while True:\n"
        src += "".join(f"{indent}{x}\n" for x in body)
        code = compile(src, f"<bs2 block at bit {addr}>", "exec")
        low_byte = 2047 - (low_bit - 1) // 8
        return Block(self.bind(code), done, low_byte, src, code)

    def bind(self, code: CodeType) -> Callable[[int], tuple[int, int]]:
        """The block function of compiled block code, bound to this machine's state."""
        ns: dict = {}
        exec(code, self.env, ns)
        return ns["_block"]


__all__ = ["CRASH_PC", "END_PC", "MAX_BLOCK", "MAX_DEPTH", "MAX_ELIF", "N_ADDRESSES", "N_PCS",
           "STOP_PC", "WAIT_PC", "WAITING_OPS", "Block", "BlockCompiler", "read_code",
           "write_code"]

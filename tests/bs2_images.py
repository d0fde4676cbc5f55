"""Random well-formed BS2 EEPROM images, built from the token format the decoder knows.

The structure-aware fuzzer of tests/test_vm_image_fuzz.py: every instruction is a known opcode
with the stack layout and inline fields of tokens.md §4 (pushes that leave exactly the values it
takes, `E0` expressions, `Wr` fields, `L{...}` lists, address fields), its expressions are random
trees (sometimes chains a hundred items deep, far past what the tokenizer writes), and its jumps
go to random instruction starts, GOSUB return slots are right, and a few targets are random bit
addresses anywhere in the EEPROM. `assemble` lays an image out and is also used on its own to
write the raw token streams of the regression tests.
"""

from __future__ import annotations

import functools
import random
from dataclasses import dataclass, field

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic.expr import const_item

EEPROM_SIZE = 2048
STREAM_BITS = EEPROM_SIZE * 8

# ---- items (tokens.md §2.1): bit strings without the leading '1' of a push ------------------


@functools.cache
def const(value: int) -> str:
    """A constant item in its shortest form, as the tokenizer writes it."""
    code, payload, width = const_item(value)
    return f"{code:06b}" + format(payload, f"0{width}b")


@functools.cache
def var(size: int, addr: int, write: bool = False, indexed: bool = False) -> str:
    """A variable read or write item (size 0..3 = bit/nib/byte/word, addr in units of it)."""
    code = (oc.ITEM_WRITE if write else oc.ITEM_READ) | size | (oc.ITEM_INDEXED if indexed else 0)
    return f"{code:06b}" + format(addr, f"0{oc.ADDRESS_BITS[size]}b")


def unary(op: int) -> str:
    return f"{op:06b}"


def binary(op: int) -> str:
    return f"{op:06b}"


def push(items: list[str]) -> str:
    """`P(e)`: each item pushed in the main stream."""
    return "".join("1" + it for it in items)


def e0(items: list[str]) -> str:
    """`E0(e)`: an inline expression, closed by 0."""
    return "1".join(items) + "0"


def lst(elements: list[str]) -> str:
    """`L{...}`: each element, then 1 if another follows or 0 after the last."""
    return "".join(el + ("1" if k < len(elements) - 1 else "0") for k, el in enumerate(elements))


def opcode(op: int) -> str:
    return "0" + f"{op:06b}"


def address(addr: int) -> str:
    """A 14-bit code address field: 3 low bits, then 11 bits of addr >> 3 (tokens.md §1.3)."""
    return format(addr & 7, "03b") + format((addr >> 3) & 0x7FF, "011b")


def label_value(addr: int) -> int:
    """The constant a SERIN/SEROUT label pushes for a code address (tokens.md §4.1 `Lbl`)."""
    return ((addr & 7) << 11) | (addr >> 3)


# ---- layout -------------------------------------------------------------------------------


@dataclass
class Ref:
    """An address field to fill in once every instruction's position is known: `target` is an
    instruction index, ('bit', address) a fixed address, ('end', index) the bit after
    instruction `index` (a GOSUB's return slot) or ('next',) the bit after the field (NX)."""

    target: object


@dataclass
class Instruction:
    """Pieces of one instruction: bit strings, Refs (14-bit fields) and callables that get the
    instruction starts laid out so far and return bits (a SERIN label constant must know its
    target's address now, because a constant's width depends on its value)."""

    pieces: list = field(default_factory=list)


def assemble(instructions: list[Instruction], gosubs: int = 0,
             slot_of: dict[int, int] | None = None) -> bytes:
    """Lay out a header with `gosubs` return slots (slot_of: GOSUB ID -> instruction index whose
    end is the return address) and the instructions, into a 2048-byte image.

    Raises ValueError if the program does not fit in the EEPROM.
    """
    start = 14 * (gosubs + 1)
    starts: list[int] = []
    ends: list[int] = []
    parts: list[object] = []  # bit strings and (position, Ref)
    pos = start
    for ins in instructions:
        starts.append(pos)
        for p in ins.pieces:
            if callable(p):
                p = p(starts)
            if isinstance(p, Ref):
                parts.append((pos, p))
                pos += 14
            else:
                parts.append(p)
                pos += len(p)
        ends.append(pos)
    if pos > STREAM_BITS:
        raise ValueError(f"the program has {pos} bits, more than the EEPROM's {STREAM_BITS}")

    def resolve(pos: int, ref: Ref) -> int:
        t = ref.target
        if not isinstance(t, tuple):
            return starts[t]
        if t[0] == "next":
            return pos + 14
        return t[1] if t[0] == "bit" else ends[t[1]]

    bits = [address(start)]
    for gid in range(1, gosubs + 1):
        k = (slot_of or {}).get(gid)
        bits.append(address(ends[k] if k is not None else start))
    for p in parts:
        bits.append(address(resolve(*p)) if isinstance(p, tuple) else p)
    text = "".join(bits)
    text += "0" * (-len(text) % 8)
    image = bytearray(EEPROM_SIZE)
    for i in range(len(text) // 8):
        image[2047 - i] = int(text[8 * i:8 * i + 8], 2)
    return bytes(image)


# ---- random programs ------------------------------------------------------------------------


class Generator:
    """Random instructions of every opcode the decoder knows, with well-formed fields."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        #: set once the image holds something the tokenizer never writes that may stop the VM
        #: with a VMError: a jump to a random bit address, a base-1 formatter, a GOSUB ID
        #: without a return slot
        self.wild = False

    # values
    def const_value(self) -> int:
        r = self.rng.random()
        if r < 0.4:
            return self.rng.randrange(16)
        if r < 0.6:
            return 1 << self.rng.randrange(16)
        if r < 0.8:
            return self.rng.randrange(256)
        return self.rng.randrange(65536)

    def leaf(self) -> list[str]:
        rng = self.rng
        if rng.random() < 0.55:
            return [const(self.const_value())]
        size = rng.randrange(4)
        return [var(size, rng.randrange(1 << oc.ADDRESS_BITS[size]))]

    def value(self, budget: int = 2) -> list[str]:
        """Items that leave exactly one value."""
        rng = self.rng
        r = rng.random()
        if r < 0.006:  # a deep chain: nested far past the tokenizer's 70 items
            items = self.leaf()
            for _ in range(rng.randrange(20, 160)):
                if rng.random() < 0.5:
                    items.append(unary(rng.randrange(8)))
                else:
                    items += self.leaf() + [binary(rng.randrange(8, 32))]
            return items
        if budget <= 0 or r < 0.4:
            return self.leaf()
        if r < 0.55:
            return self.value(budget - 1) + [unary(rng.randrange(8))]
        if r < 0.9:
            return (self.value(budget - 1) + self.value(budget - 1)
                    + [binary(rng.randrange(8, 32))])
        size = rng.randrange(4)
        addr = rng.randrange(1 << oc.ADDRESS_BITS[size])
        return self.value(budget - 1) + [var(size, addr, indexed=True)]

    def store(self) -> list[str]:
        """A write item with its index, if any: takes one value (the one stored)."""
        rng = self.rng
        size = rng.randrange(4)
        addr = rng.randrange(1 << oc.ADDRESS_BITS[size])
        if rng.random() < 0.25:
            return self.value(1) + [var(size, addr, write=True, indexed=True)]
        return [var(size, addr, write=True)]

    def lets(self) -> list[str]:
        """Zero or more `value store` pairs (what LET pushes), leaving nothing."""
        items: list[str] = []
        while self.rng.random() < 0.2:
            items += self.value() + self.store()
        return items

    def pushes(self, n: int) -> str:
        items = self.lets()
        for _ in range(n):
            items += self.value()
            if self.rng.random() < 0.05:
                items += self.value() + self.store()  # a store between the arguments
        return push(items) if items else ""

    def wr(self) -> str:
        return e0(self.store())

    def e0_values(self, n: int) -> str:
        items: list[str] = []
        for _ in range(n):
            items += self.value(2)
        return e0(items)

    def count(self, lo: int = 1, hi: int = 4) -> int:
        """A list length: mostly short, sometimes past the 257 the decoder used to allow."""
        if self.rng.random() < 0.01:
            return self.rng.randrange(258, 400)
        return self.rng.randint(lo, hi)

    # serial items
    def formatter(self) -> int:
        rng = self.rng
        fmt = (oc.FMT_BASE | rng.choice((0, oc.FMT_FIXED)) | rng.choice((0, oc.FMT_SIGNED))
               | rng.choice((0, oc.FMT_INDICATED)) | rng.randrange(16) << 4
               | rng.choice((6, 0, 14, rng.randrange(16))))
        self.wild |= fmt & 15 == 15
        return fmt

    def output_item(self) -> str:
        rng = self.rng
        r = rng.random()
        if r < 0.5:
            return self.e0_values(1)
        if r < 0.8:
            return e0([const(self.formatter())] + self.value(2))
        if r < 0.9:  # STR address (| 0x200: no length), count
            return e0([const(rng.randrange(32) | rng.choice((0, oc.STR_NO_LENGTH)))]
                      + [const(rng.randrange(40))])
        return e0(self.value(1) + [const(oc.REP_MARK), const(rng.randrange(300))])

    def input_item(self) -> str:
        rng = self.rng
        r = rng.random()
        if r < 0.3:  # a plain byte
            return "0" + self.wr()
        if r < 0.55:  # a number
            fmt = rng.choice((0x1B6, 0x1C0, 0x10E, oc.FMT_NUM, oc.FMT_SNUM, self.formatter()))
            return "1" + e0([const(fmt), const(rng.randrange(4))]) + self.wr()
        if r < 0.7:  # WAIT up to 6 characters
            n = rng.randint(1, 6)
            chars = [const(rng.choice(b"0123 ab\r")) for _ in range(n)]
            return "1" + e0(chars + [const(oc.WAIT_MARK), const(n)])
        if r < 0.8:
            mark = rng.choice((oc.WAITSTR_MARK, oc.WAITSTR_LEN_MARK)) | rng.randrange(32)
            return "1" + e0([const(mark), const(rng.randrange(8))])
        if r < 0.9:
            return "1" + e0([const(oc.SKIP_MARK), const(rng.randrange(5))])
        # STR bv\n{\e}
        items = [const(rng.randrange(32) | oc.STR_NO_LENGTH)] if rng.random() < 0.5 else []
        if items:
            items = [const(rng.choice(b"\r ab"))] + items
        else:
            items = [const(rng.randrange(32))]
        return "1" + e0(items + [const(rng.randrange(6))])

    def serial_extra(self, serin: bool) -> list:
        """The labels and timeout pushed before the baud mode (tokens.md §4.1), as pieces that
        pick each label among the instructions laid out so far."""
        rng = self.rng
        r = rng.random()

        def lbl(starts: list[int]) -> list[str]:
            if rng.random() < 0.1:
                self.wild = True
                return [const(label_value(rng.randrange(STREAM_BITS)))]
            return [const(label_value(rng.choice(starts)))]

        if serin:
            if r < 0.4:
                return [push([const(1)])]
            if r < 0.7:
                return [lambda s: push(lbl(s) + [const(rng.randrange(300))])]
            if r < 0.85:
                return [lambda s: push(lbl(s) + [const(0), const(1)])]
            return [lambda s: push(lbl(s) + lbl(s) + [const(rng.randrange(300))])]
        if r < 0.5:
            return []
        return [lambda s: push(lbl(s) + [const(rng.randrange(300))])]

    def baud(self) -> int:
        rng = self.rng
        return rng.choice((84, 84 | 0x4000, 6, 240 | 0x2000, 32 | 0x8000, rng.randrange(65536)))

    def pin(self) -> int:
        return self.rng.choice((16, 16, self.rng.randrange(16)))


def random_image(rng: random.Random, n: int | None = None) -> tuple[bytes, bool]:
    """A random well-formed image of `n` instructions and an END (n random when None), and
    whether it is wild (see Generator.wild). ValueError if it does not fit in the EEPROM."""
    g = Generator(rng)
    if n is None:
        n = rng.randint(1, 7)
    gosubs = rng.randint(0, 3)
    slot_of: dict[int, int] = {}
    program: list[Instruction] = []

    def target() -> Ref:
        if rng.random() < 0.05:
            g.wild = True
            return Ref(("bit", rng.randrange(STREAM_BITS)))
        return Ref(rng.randrange(n + 1))

    ops = sorted(oc_known())
    for k in range(n):
        ins = Instruction()
        program.append(ins)
        p = ins.pieces
        op = rng.choice(ops)
        if op == oc.OP_GOSUB and len(slot_of) >= gosubs:
            op = oc.OP_DONE
        if op in (oc.OP_SERIN_NOFLOW, oc.OP_SERIN_FLOW, oc.OP_SEROUT_FLOW):
            p.extend(g.serial_extra(op != oc.OP_SEROUT_FLOW))
            npins = 3 if op in (oc.OP_SERIN_FLOW, oc.OP_SEROUT_FLOW) else 2
            p.append(push([const(g.baud()), const(g.pin())]
                          + ([const(rng.randrange(16))] if npins == 3 else [])))
            p.append(opcode(op))
            if op == oc.OP_SEROUT_FLOW:
                p.append(lst([g.output_item() for _ in range(g.count())]))
            else:
                p.append(lst([g.input_item() for _ in range(g.count(1, 4))]))
            continue
        if op == oc.OP_SEROUT_NOFLOW:
            pace = [const(rng.randrange(5))] if rng.random() < 0.3 else []
            p.append(push(pace + [const(g.baud()), const(g.pin())]))
            p.append(opcode(op))
            p.append(lst([g.output_item() for _ in range(g.count())]))
            continue
        arity = {oc.OP_SEROUT_FLOW: 3}.get(op, _arity(op))
        p.append(g.pushes(arity))
        p.append(opcode(op))
        if op in (oc.OP_GOTO, oc.OP_IF):
            p.append(target())
        elif op == oc.OP_GOSUB:
            gid = len(slot_of) + 1
            slot_of[gid] = k
            if rng.random() < 0.05:
                gid = rng.randrange(256)  # mostly a return slot the header does not have
                g.wild |= gid > gosubs
            p.append(format(gid, "08b"))
            p.append(target())
        elif op in (oc.OP_SLEEP, oc.OP_NAP, oc.OP_WRITE):
            p.append(Ref(("next",)))  # NX
        elif op == oc.OP_READ:
            p.append(Ref(("next",)))  # NX
            p.append(g.wr())
        elif op == oc.OP_NEXT:
            p.append(g.e0_values(2))
            p.append(g.wr())
            p.append(target())
        elif op == oc.OP_BRANCH:
            targets = [target() for _ in range(g.count(1, 5))]
            for j, t in enumerate(targets):
                p.append(t)
                p.append("1" if j < len(targets) - 1 else "0")
        elif op == oc.OP_LOOKUP:
            p.append(lst([g.e0_values(1) for _ in range(g.count())]))
            p.append(g.wr())
        elif op == oc.OP_LOOKDOWN:
            p.append(format(rng.randrange(8), "03b"))
            p.append(lst([g.e0_values(1) for _ in range(g.count())]))
            p.append(g.wr())
        elif op in (oc.OP_RANDOM, oc.OP_PULSIN, oc.OP_COUNT, oc.OP_RCTIME):
            p.append(g.wr())
        elif op == oc.OP_DTMFOUT:
            p.append(lst([g.e0_values(1) for _ in range(g.count(1, 4))]))
        elif op in (oc.OP_XOUT, oc.OP_SHIFTOUT):
            p.append(lst([g.e0_values(2) for _ in range(g.count(1, 4))]))
        elif op == oc.OP_SHIFTIN:
            p.append(lst([g.e0_values(2) + g.wr() for _ in range(g.count(1, 4))]))
        elif op == oc.OP_BUTTON:
            p.append(g.wr())
            p.append(target())
    program.append(Instruction([opcode(oc.OP_END)]))  # what the tokenizer appends
    image = assemble(program, gosubs, slot_of)
    return image, g.wild


def oc_known() -> frozenset[int]:
    """The opcodes the decoder executes."""
    from stampgen.vm.decode import KNOWN_OPCODES

    return KNOWN_OPCODES


def _arity(op: int) -> int:
    """Values the opcode takes from the stack (the smallest layout the decoder accepts)."""
    from stampgen.vm.instructions import BS2

    return BS2[op].arity[0]

"""The compiled expressions agree with a plain stack interpreter of the same items.

The executor turns expression items into Python source (stampgen.vm.codegen: a symbolic stack,
temporaries where a store happens in the middle, IF conditions simplified to Python booleans).
Here every LET and IF of the golden corpus's random programs (../shared/corpus/rand_*.json, the
reference tokenizer's images, full of deep, mixed-size and indexed expressions) runs both ways
from random RAM contents, and the RAM afterwards (or the branch taken) must be the same.

The reference below is written straight from tokens.md §2.1 / §8 and semantics.md §3 (RPN on a
16-bit stack, left-to-right unsigned arithmetic, stores truncate, comparisons give $FFFF).
Only the operators whose result no source gives come from stampgen.vm.ops, so both sides share
those choices (they are tested in test_vm_unknowns.py).
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

from stampgen.pbasic import opcodes as oc
from stampgen.vm import Machine, ops
from stampgen.vm.decode import Item, reachable

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
BITS = (1, 4, 8, 16)  # bit, nib, byte, word
UNITS = (256, 64, 32, 16)  # how many of each fit in the 32-byte RAM


def _signed(v: int) -> int:
    return v - 65536 if v & 0x8000 else v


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


def _random_images() -> list[bytes]:
    out = []
    for path in sorted(CORPUS.glob("rand_*.json")):
        doc = json.loads(path.read_text())
        if doc.get("ok"):
            out.append(bytes.fromhex(doc["eeprom"]))
    return out


def test_lets_and_ifs_of_random_programs_match_the_stack_interpreter() -> None:
    rng = random.Random(4)
    checked = {oc.OP_DONE: 0, oc.OP_IF: 0}
    for image in _random_images():
        m = Machine(image)
        for ins in reachable(image).values():
            if ins.op not in checked:
                continue
            for _ in range(3):
                start = [0] + [rng.choice((0, 1, 0x8000, 0xFFFF, rng.randrange(65536)))
                               for _ in range(15)]
                expected = list(start)
                left = interpret(ins.pushes, expected)
                lines: list = []
                how = m._compiler.instruction(ins, lines)
                m._words[:] = start
                env = dict(m._env)
                env["t"] = 0
                exec("\n".join(lines), env)
                assert m._words == expected, (ins.addr, lines)
                if ins.op == oc.OP_IF:
                    taken = bool(eval(how[1], env))
                    assert taken == (left[-1] != 0), (ins.addr, how[1])
            checked[ins.op] += 1
    # the corpus holds thousands of them; make sure this test really saw them
    assert checked[oc.OP_DONE] > 1000 and checked[oc.OP_IF] > 200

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
import random
from pathlib import Path

from stampgen.pbasic import opcodes as oc
from stampgen.vm import Machine
from stampgen.vm.decode import reachable
from stampgen.vm.reference import interpret

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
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

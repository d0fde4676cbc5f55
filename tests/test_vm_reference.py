"""Whole programs on the compiled VM agree with a slow, direct interpreter of the same tokens.

The VM compiles traces of instructions into Python (stampgen.vm.codegen): GOTO and GOSUB are
followed inline, RETURNs matched at compile time, loops become `while`, fetch costs are summed
and added only where time is observed. This test runs the golden corpus's 400 random programs
(../shared/corpus/rand_*.json: LET, IF, GOTO, GOSUB/RETURN, FOR/NEXT, LOOKUP, LOOKDOWN, READ,
WRITE, DEBUG, PULSOUT, PAUSE, pin instructions), the corpus's feature snippets and the behaviour
vectors that use only those instructions (plus BRANCH, RANDOM, REVERSE) a second way, one
decoded instruction at a time with nothing folded, and compares everything observable: DEBUG
bytes, every pin event with its virtual time, and for programs that end the RAM, EEPROM,
statement count and final time.

The interpreter follows tokens.md §4/§8 and semantics.md §2-§5 directly; it shares with the VM
only the decoder, the cost table (stampgen.vm.timing), the number formatter (tested against the
manuals in test_vm_ops.py) and the expression stack interpreter of test_vm_codegen.py.
"""

from __future__ import annotations

import json
from pathlib import Path

from test_vm_codegen import BINARY, interpret  # noqa: I001 - the stack interpreter

from stampgen.pbasic import opcodes as oc
from stampgen.vm import Device, Machine, StopReason
from stampgen.vm.decode import DecodeError, Instr, Item, Stream, decode_at, header, reachable
from stampgen.vm.ops import format_number, random_next
from stampgen.vm.timing import instruction_cost

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
LIMIT_US = 300_000


class Events(Device):
    """Every output event, as comparable tuples."""

    def __init__(self) -> None:
        self.log: list[tuple] = []

    def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
        self.log.append(("level", t_us, pin, value, output))

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        self.log.append(("pulse", t_us, pin, width_us))

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        self.log.append(("serial", t_us, pin, byte, baud))


class Reference:
    """One instruction at a time over 16 RAM words, a 2 KB EEPROM and the pins."""

    def __init__(self, image: bytes) -> None:
        self.ee = bytearray(image)
        self.words = [0] * 16
        self.t = 0
        self.count = 0
        self.debug = bytearray()
        self.events = Events()
        self.stack = [0] * 4
        self.sp = 0
        self.reported = (0, 0)  # (dirs, outs) last told to the devices
        self._decoded: dict[int, Instr] = {}
        self._stream = Stream(self.ee)
        self.pc, _ = header(self._stream)

    def instr(self, pc: int) -> Instr:
        if pc not in self._decoded:
            self._decoded[pc] = decode_at(self._stream, pc)
        return self._decoded[pc]

    def sync(self) -> None:
        """Level events for every pin whose direction or driven level changed."""
        dirs, outs = self.words[2], self.words[1]
        ld, lo = self.reported
        for p in range(16):
            bit = 1 << p
            if (dirs ^ ld) & bit or ((outs ^ lo) & dirs) & bit:
                self.events.level(self.t, p, int(bool(outs & bit)), bool(dirs & bit))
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
        self.count += 1
        self.t += instruction_cost(ins.op, ins.nitems)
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
                self.events.pulse(self.t, pin, width)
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
            self.serout(args, f[0])
        else:
            raise AssertionError(f"instruction {ins.name} is not in the random corpus")
        return True

    def serout(self, args: list[int], items: tuple) -> None:
        pin, mode = args[-1], args[-2]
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
        assert pin >= 16 and mode & 0x1FFF == 84, "the random programs only DEBUG"
        for b in data:
            self.debug.append(b)
            self.events.serial(self.t, 16, b, 9600)
            self.t += 10 * (84 + 20) + pace * 1000


#: what the reference interpreter runs (DEBUG only on pin 16)
SUPPORTED = frozenset({
    oc.OP_END, oc.OP_DONE, oc.OP_GOTO, oc.OP_IF, oc.OP_GOSUB, oc.OP_RETURN, oc.OP_NEXT,
    oc.OP_LOOKUP, oc.OP_LOOKDOWN, oc.OP_BRANCH, oc.OP_RANDOM, oc.OP_READ, oc.OP_WRITE,
    oc.OP_PAUSE, oc.OP_PULSOUT, oc.OP_HIGH, oc.OP_LOW, oc.OP_TOGGLE, oc.OP_INPUT, oc.OP_OUTPUT,
    oc.OP_REVERSE, oc.OP_SEROUT_NOFLOW,
})


def _runs_on_the_reference(image: bytes) -> bool:
    for ins in reachable(image).values():
        if ins.op not in SUPPORTED:
            return False
        if ins.op == oc.OP_SEROUT_NOFLOW and ins.pushes[-1] != Item("const", 16):
            return False
    return True


def compare(name: str, image: bytes, limit_us: int = LIMIT_US) -> str:
    """Run both ways for `limit_us` of virtual time and compare; 'end', 'time' or 'crash'."""
    ref = Reference(image)
    running, crash = True, None
    while running and ref.t < limit_us:
        try:
            running = ref.step()
        except DecodeError as exc:  # it WROTE over its own code, then ran into garbage
            running, crash = False, exc.message
    m = Machine(image)
    events = m.attach(Events())
    reason = m.run(until_us=limit_us)
    if crash is not None:
        assert reason is StopReason.CRASH and m.crash_message == crash, name
        assert events.log == ref.events.log and m.eeprom == ref.ee, name
        return "crash"
    if not running:
        assert reason is StopReason.END, name
        assert m.debug_output == bytes(ref.debug), name
        assert events.log == ref.events.log, name
        assert m.words[1:] == ref.words[1:], name
        assert m.eeprom == ref.ee, name
        assert (m.statements, m.time_us) == (ref.count, ref.t), name
        return "end"
    assert reason is StopReason.TIME and m.time_us >= limit_us, name
    assert [e for e in events.log if e[1] < limit_us] == \
        [e for e in ref.events.log if e[1] < limit_us], name
    return "time"


def _corpus(pattern: str) -> list[tuple[str, bytes]]:
    out = []
    for path in sorted(CORPUS.glob(pattern)):
        doc = json.loads(path.read_text())
        if doc.get("ok"):
            out.append((path.stem, bytes.fromhex(doc["eeprom"])))
    return out


def test_random_programs_agree_with_the_reference_interpreter() -> None:
    outcomes = [compare(name, image) for name, image in _corpus("rand_*.json")]
    # both kinds are really compared (and the one program that overwrites its own code)
    assert outcomes.count("end") > 100 and outcomes.count("time") > 10


def test_feature_snippets_agree_with_the_reference_interpreter() -> None:
    snippets = [(n, im) for n, im in _corpus("*.json") if not n.startswith("rand_")]
    chosen = [(n, im) for n, im in snippets if _runs_on_the_reference(im)]
    assert len(chosen) > 100
    outcomes = [compare(name, image) for name, image in chosen]
    assert outcomes.count("end") > 50


def test_vector_programs_agree_with_the_reference_interpreter() -> None:
    from stampgen.pbasic import tokenize

    vectors = sorted((CORPUS.parent / "vectors").glob("*.json"))
    images = [(p.stem, tokenize(json.loads(p.read_text())["source"]).eeprom) for p in vectors]
    chosen = [(n, im) for n, im in images if _runs_on_the_reference(im)]
    assert len(chosen) > 50
    # every vector ends (vectors/README.md), some after many seconds of DEBUG output
    assert all(compare(name, image, 60_000_000) == "end" for name, image in chosen)

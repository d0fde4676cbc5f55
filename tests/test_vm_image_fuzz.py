"""Structure-aware fuzzing of the virtual BS2 (issue 9 §4): it never hangs or tracebacks.

1. Random well-formed EEPROM images (tests/bs2_images.py: every opcode the decoder knows, with
   its stack layout and inline fields right, random expressions up to 160 items deep, lists
   past 257 elements, random jump targets): a run ends with a StopReason or a VMError, never
   another exception, within a wall limit. A "tame" image (nothing in it but what a tokenizer
   could write: no jump to a random bit, no base-1 formatter, no GOSUB without a return slot)
   never gives a VMError at all.
2. Random PBASIC built from the statements of the language, near the tokenizer's limits (long
   lists, long operator chains): whatever the tokenizer accepts runs without a VMError.

Seeded and bounded: each image runs for 20 ms of virtual time (at most 200 statements, each
costs at least 100 µs); STAMPGEN_FUZZ_IMAGES sets the number of images (default 5000, in five
tests) and STAMPGEN_FUZZ_PROGRAMS the number of PBASIC programs (default 150).
"""

from __future__ import annotations

import os
import random
import signal
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from bs2_images import random_image

from stampgen.errors import StampgenError
from stampgen.pbasic import PBasicError, tokenize
from stampgen.vm import Machine, StopReason, VMError, codegen, emulate, machine
from stampgen.vm.disasm import disassemble

IMAGES = int(os.environ.get("STAMPGEN_FUZZ_IMAGES", "5000"))
PROGRAMS = int(os.environ.get("STAMPGEN_FUZZ_PROGRAMS", "150"))
PARTS = 5
#: wall seconds one image may take (generous for a busy machine; a hang is minutes)
WALL_S = float(os.environ.get("STAMPGEN_FUZZ_WALL_S", "30"))
INPUT = b"12 ab\r$1F -7 %101\r"


@contextmanager
def wall_limit(seconds: float, what: str) -> Iterator[None]:
    """Fail with `what` instead of hanging: SIGALRM after `seconds` of wall time."""

    def expired(signum: int, frame: object) -> None:
        raise TimeoutError(f"{what}: still running after {seconds} s of wall time")

    old = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def run_image(image: bytes) -> str:
    """Run one image as the fuzzer does: the StopReason's value, or 'vmerror'."""
    m = Machine(image)
    m.feed_input(INPUT)
    m.close_input()
    try:
        return m.run(until_us=20_000).value
    except VMError as exc:
        assert "bit address" in exc.message
        assert exc.debug == m.debug_output  # the output until the error comes with it
        return "vmerror"


@pytest.mark.parametrize("part", range(PARTS))
def test_random_well_formed_images(part: int) -> None:
    seen: Counter[str] = Counter()
    count = IMAGES // PARTS + (part < IMAGES % PARTS)
    seed = 0
    while sum(seen.values()) < count:
        seed += 1
        rng = random.Random(f"image {part} {seed}")
        try:
            image, wild = random_image(rng)
        except ValueError:  # too big for the EEPROM: draw another
            continue
        with wall_limit(WALL_S, f"image {part} {seed}"):
            how = run_image(image)
            if seed % 20 == 0:
                try:
                    disassemble(image)
                except StampgenError as exc:
                    assert "bit address" in exc.message
        assert not (how == "vmerror" and not wild), f"a tame image refused: image {part} {seed}"
        seen[how] += 1
    # the fuzzer reaches every way of stopping, so it cannot quietly stop exploring
    assert seen["end"] > count // 10 and seen["time"] > count // 10, seen
    assert seen["input"] and seen["stop"], seen


# ---- random PBASIC ------------------------------------------------------------------------

HEAD = ("' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
        "a VAR Word\nw VAR Word\nb VAR Byte\nn VAR Nib\nf VAR Bit\narr VAR Byte(4)\n")
VARS = ["a", "w", "b", "n", "f", "arr(1)", "arr(n)"]
BINARY = ["+", "-", "*", "/", "//", "*/", "**", "&", "|", "^", "<<", ">>", "MIN", "MAX",
          "DIG", "REV", "HYP", "ATN"]
UNARY = ["-", "~", "ABS ", "SQR ", "DCD ", "NCD ", "SIN ", "COS "]
COMPARE = ["=", "<>", "<", ">", "<=", ">="]
FORMATS = ["DEC", "SDEC", "HEX", "SHEX", "IHEX", "BIN", "IBIN", "DEC3", "HEX2", "BIN8", "ISBIN4"]


class Source:
    """Random statements of the language; some near the tokenizer's limits."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.labels = 0

    def atom(self) -> str:
        rng = self.rng
        r = rng.random()
        if r < 0.45:
            return str(rng.choice((0, 1, 2, 3, 7, 10, 15, 16, 100, 255, 1000, 32768, 65535,
                                   rng.randrange(65536))))
        if r < 0.9:
            return rng.choice(VARS)
        return rng.choice(("IN3", "INS", "OUTS", "DIR4"))

    def expr(self, depth: int = 2) -> str:
        rng = self.rng
        r = rng.random()
        if r < 0.02:  # a long chain, past any nesting a hand-written program has
            return rng.choice(("NCD ", "DCD ", "~", "ABS ")) * rng.randrange(20, 75) + "a"
        if r < 0.04:
            return "(" * 7 + "1" + "+1)" * 7
        if depth <= 0 or r < 0.35:
            return self.atom()
        if r < 0.5:
            return rng.choice(UNARY) + self.atom()
        if r < 0.6:
            return f"({self.expr(depth - 1)})"
        return f"{self.expr(depth - 1)} {rng.choice(BINARY)} {self.atom()}"

    def cond(self) -> str:
        rng = self.rng
        c = f"{self.expr(1)} {rng.choice(COMPARE)} {self.expr(1)}"
        if rng.random() < 0.3:
            c = f"({c}) {rng.choice(('AND', 'OR'))} ({self.atom()} {rng.choice(COMPARE)} 3)"
        return ("NOT " if rng.random() < 0.1 else "") + c

    def values(self) -> str:
        rng = self.rng
        k = rng.randrange(260, 700) if rng.random() < 0.1 else rng.randint(1, 6)
        return ", ".join(self.expr(0) if rng.random() < 0.3 else str(rng.randrange(300))
                         for _ in range(k))

    def output(self) -> str:
        rng = self.rng
        items = []
        for _ in range(rng.randint(1, 4)):
            r = rng.random()
            if r < 0.3:
                items.append(f"{rng.choice(FORMATS)} {self.expr(1)}")
            elif r < 0.5:
                k = rng.randrange(250, 700) if rng.random() < 0.1 else rng.randint(1, 8)
                items.append('"' + "".join(rng.choice("abc XYZ09") for _ in range(k)) + '"')
            elif r < 0.6:
                items.append(f"STR arr\\{rng.randint(1, 4)}")
            elif r < 0.7:
                items.append(f'REP "*"\\{rng.randint(0, 5)}')
            elif r < 0.8:
                items.append(f"? {self.atom()}")
            else:
                items.append(rng.choice(("CR", "LF", "CLS", "13", self.atom())))
        return ", ".join(items)

    def statement(self, depth: int = 2) -> str:
        rng = self.rng
        var = rng.choice(VARS)
        r = rng.randrange(20)
        if r < 4:
            return f"{var} = {self.expr()}"
        if r == 4 and depth:
            return (f"IF {self.cond()} THEN\n{self.block(depth - 1)}\nELSE\n"
                    f"{self.block(depth - 1)}\nENDIF")
        if r == 5 and depth:
            return (f"FOR n = {rng.randrange(4)} TO {rng.randrange(12)} STEP {rng.randint(1, 3)}"
                    f"\n{self.block(depth - 1)}\nNEXT")
        if r == 6:
            return f"LOOKUP {self.expr(1)}, [{self.values()}], {var}"
        if r == 7:
            cmp = rng.choice(("", "<", ">=", "<>"))
            return f"LOOKDOWN {self.expr(1)}, {cmp}[{self.values()}], {var}"
        if r == 8:
            return f"DEBUG {self.output()}"
        if r == 9:
            return f"DEBUGIN {rng.choice(('DEC', 'HEX', 'SDEC', 'NUM'))} {var}"
        if r == 10:
            return f"READ {self.expr(1)}, {var}" if rng.random() < 0.5 else \
                f"WRITE {rng.randrange(1000)}, {self.expr(1)}"
        if r == 11:
            return f"RANDOM a\nPAUSE {rng.randrange(5)}"
        if r == 12:
            return f"{rng.choice(('HIGH', 'LOW', 'TOGGLE', 'INPUT'))} {rng.randrange(16)}"
        if r == 13:
            return f"PULSOUT {rng.randrange(16)}, {self.expr(1)}"
        if r == 14 and depth:
            cases = "\n".join(f"CASE {rng.randrange(10)}, {rng.randrange(10)}\n"
                              f"{self.block(depth - 1)}" for _ in range(rng.randint(1, 3)))
            return f"SELECT {self.expr(1)}\n{cases}\nCASE ELSE\n{self.block(depth - 1)}\nENDSELECT"
        if r == 15:
            k = rng.randrange(260, 600) if rng.random() < 0.1 else rng.randint(1, 5)
            return f"ON {self.expr(1)} GOSUB {', '.join(['Sub'] * k)}"
        if r == 16:
            return "GOSUB Sub"
        if r == 17:
            return f"SEROUT 16, 84, [{self.output()}]"
        if r == 18:
            self.labels += 1
            return f"SERIN 16, 84, 50, T{self.labels}, [DEC {var}]\nT{self.labels}:"
        return f"{var} = {self.expr(0)} : {rng.choice(VARS)} = {self.expr(1)}"

    def block(self, depth: int) -> str:
        return "\n".join(self.statement(depth) for _ in range(self.rng.randint(1, 3)))

    def program(self) -> str:
        body = "\n".join(self.statement() for _ in range(self.rng.randint(2, 8)))
        return HEAD + body + "\nEND\nSub:\n" + self.block(0) + "\nRETURN\n"


def test_random_pbasic_that_compiles_runs_without_a_vm_error() -> None:
    rng = random.Random(9)
    ran: Counter[str] = Counter()
    for k in range(PROGRAMS):
        src = Source(rng).program()
        try:
            image = tokenize(src).eeprom
        except PBasicError:
            ran["refused by the tokenizer"] += 1
            continue
        with wall_limit(WALL_S, f"program {k}"):
            result = emulate(image, max_time=0.05, input=INPUT)
        assert result.reason in tuple(StopReason), src
        ran[result.reason.value] += 1
    assert sum(ran.values()) - ran["refused by the tokenizer"] > PROGRAMS // 2, ran


def _outcome(image: bytes) -> tuple:
    machine.DEFAULT_CACHE.clear()  # compile again, with the current MAX_DEPTH
    m = Machine(image)
    m.feed_input(INPUT)
    m.close_input()
    try:
        reason: object = m.run(until_us=20_000)
    except VMError as exc:
        reason = exc.message
    return reason, m.debug_output, m.ram, m.time_us, m.statements, bytes(m.eeprom)


def test_temporaries_for_deep_expressions_change_no_result(monkeypatch: pytest.MonkeyPatch) -> None:
    # every operator node through a temporary (MAX_DEPTH 1) against the default: the same
    # output, RAM, clock, statement count and EEPROM on random images
    rng = random.Random(31)
    images = []
    while len(images) < 200:
        try:
            images.append(random_image(rng)[0])
        except ValueError:
            continue
    normal = [_outcome(image) for image in images]
    monkeypatch.setattr(codegen, "MAX_DEPTH", 1)
    try:
        spilled = [_outcome(image) for image in images]
    finally:
        machine.DEFAULT_CACHE.clear()
    assert spilled == normal

"""The VM runs every program the tokenizer accepts, and never hangs or tracebacks (issue 9 §4).

Raw token streams are written with the assembler of tests/bs2_images.py, which is first checked
against the tokenizer itself: it must lay out a tokenized program bit for bit.
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from bs2_images import Instruction, Ref, assemble, const, e0, lst, opcode, push, var
from click.testing import CliRunner

from stampgen.cli import main
from stampgen.pbasic import PBasicError, tokenize
from stampgen.pbasic import opcodes as oc
from stampgen.vm import Machine, StopReason, VMError, codegen, emulate, machine
from stampgen.vm.devices import EventLog
from stampgen.vm.ops import format_number
from stampgen.vm.pins import PinIO

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\nx VAR Word\n"
W0 = 3  # RAM word of the first Word variable


@contextmanager
def wall_limit(seconds: float) -> Iterator[None]:
    """Fail instead of hanging: SIGALRM after `seconds` of wall time."""

    def expired(signum: int, frame: object) -> None:
        raise TimeoutError(f"still running after {seconds} s of wall time")

    old = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def debug(*items: str) -> Instruction:
    """DEBUG: #84 (9600 baud) #16 (the programming port) | SEROUT | the output items."""
    return Instruction([push([const(84), const(16)]), opcode(oc.OP_SEROUT_NOFLOW),
                        lst(list(items))])


def text(s: str) -> list[str]:
    return [e0([const(c)]) for c in s.encode()]


def let(value: list[str], size: int = oc.SIZE_WORD, addr: int = W0) -> Instruction:
    return Instruction([push(value + [var(size, addr, write=True)]), opcode(oc.OP_DONE)])


END = Instruction([opcode(oc.OP_END)])


def bits(ins: Instruction) -> int:
    """Length of an instruction made of bit strings only."""
    return sum(len(p) for p in ins.pieces)


def test_the_assembler_lays_out_what_the_tokenizer_does() -> None:
    src = HEAD + 'DEBUG "hi", DEC 5\nx = x + 1\nEND\n'
    image = assemble([
        debug(*text("hi"), e0([const(0x1B6), const(5)])),
        let([var(3, W0), const(1), f"{oc.ADD:06b}"]),
        END,
        END,  # the END the tokenizer appends
    ])
    assert image == tokenize(src).eeprom


# ---- a DEBUG formatter of base 1 ----------------------------------------------------------


def test_a_base_1_formatter_is_a_vm_error_not_a_hang() -> None:
    # `DEBUG [#$10F, #5]` as raw tokens: $10F is BIN ($10E) with the base nibble 15, base 1.
    # Before: format_number looped for ever, its string growing. The DEBUG output before it
    # and where it stopped come with the error (stampgen.vm choice 17).
    image = assemble([debug(*text("ok")), debug(e0([const(0x10F), const(5)])), END])
    with wall_limit(20), pytest.raises(VMError) as err:
        emulate(image, max_time=1)
    exc = err.value
    assert "bit address" in exc.message and "base 1" in exc.message
    assert exc.debug == b"ok"
    assert exc.statements == 1
    assert exc.address == 14 + bits(debug(*text("ok")))  # the header, then the first DEBUG
    assert exc.time_us > 2 * 1042  # after the two bytes of the first DEBUG at 9600 baud


def test_a_base_1_number_input_is_refused_too() -> None:
    # SERIN 16 (DEBUGIN) #84 #16 | SERIN | 1 E0(#$10F #0) Wr.W3: a number input in base 1
    serin = Instruction([push([const(1), const(84), const(16)]), opcode(oc.OP_SERIN_NOFLOW),
                         lst(["1" + e0([const(0x10F), const(0)]) + e0([var(3, W0, True)])])])
    with pytest.raises(VMError, match="base 1"):
        emulate(assemble([serin, END]), input=b"0000\r")


def test_format_number_refuses_base_1_itself() -> None:
    with wall_limit(20), pytest.raises(ValueError, match="base 1"):
        format_number(0x10F, 5)
    assert format_number(0x10E, 5) == b"101"  # BIN 5: the neighbouring nibble, base 2


# ---- deep expressions ---------------------------------------------------------------------


def _plus_chain(n: int) -> list[str]:
    """1 + 1 + ... (n additions), nested n deep in postfix: #1 {#1 +}."""
    return [const(1)] + [const(1), f"{oc.ADD:06b}"] * n


@pytest.mark.parametrize("n", [100, 150, 400])
def test_a_deep_pushed_expression_runs(n: int) -> None:
    # Before: "SyntaxError: too many nested parentheses" from the block compiler (or, past 64
    # items, "more than 64 expression items" from the decoder)
    image = assemble([let(_plus_chain(n)), debug(e0([const(0x1B6), var(3, W0)])), END])
    assert emulate(image).debug == str(n + 1).encode()


def test_a_deep_inline_expression_and_unary_chains_run() -> None:
    # DCD 5 = 32, DCD 32 = DCD (32 & 15) = 1, then 1 -> 2 -> 4 -> 16 -> 1 ... (period 4), so
    # 100 DCDs: after the first two, 98 steps from 1, 98 % 4 = 2 -> 4
    dcd100 = [const(5)] + [f"{oc.DCD:06b}"] * 100
    # NCD 5 = 3, NCD 3 = 2, NCD 2 = 2: 120 NCDs of 5 are 2
    ncd120 = [const(5)] + [f"{oc.NCD:06b}"] * 120
    image = assemble([
        debug(e0([const(0x1B6)] + dcd100), *text(","),
              e0([const(0x1B6)] + _plus_chain(300)), *text(","),
              e0([const(0x1B6)] + ncd120)),
        END,
    ])
    assert emulate(image).debug == b"4,301,2"


def test_a_deep_condition_and_index_compile() -> None:
    # IF (1 + 1 ... (150 additions) = 151) jumps over DEBUG "n"; then an indexed byte read
    # whose index is the same chain: 151 wraps to byte 151 % 32 = 23, where 7 was stored
    cond = _plus_chain(150) + [const(151), f"{oc.EQ:06b}"]
    index = _plus_chain(150)
    program = [
        let([const(7)], oc.SIZE_BYTE, 23),
        Instruction([push(cond), opcode(oc.OP_IF), Ref(3)]),
        debug(*text("n")),
        debug(*text("y"), e0([const(0x1B6)] + index + [var(oc.SIZE_BYTE, 0, indexed=True)])),
        END,
    ]
    assert emulate(assemble(program)).debug == b"y7"


def test_spilling_every_subexpression_changes_no_result(monkeypatch: pytest.MonkeyPatch) -> None:
    # the temporaries that deep expressions get, forced on every node (MAX_DEPTH 1), give the
    # same output, RAM, clock and statement count on programs of every instruction
    src = HEAD + (
        "y VAR Byte\nz VAR Word\ni VAR Nib\n"
        "FOR i = 1 TO 9 STEP 2\n"
        " y = y + i * 3\n"
        " x = x + (y * 3 // 7) ^ (x << 1) MAX 999 + SQR (x + y) - ABS (-x) */ $180\n"
        " LOOKUP y // 4, [x + 1, y * 2, 3, x ** 500], z\n"
        " LOOKDOWN z, >=[x, y, 100, 5], y\n"
        " IF (x > y AND z <> 0) OR NOT (x = 3) THEN z = z + DCD (y & 7) ELSE z = NCD x\n"
        " DEBUG DEC x, \" \", SDEC z, \" \", HEX y, CR\n"
        " WRITE y, x + z\n READ y + 1, z\n"
        "NEXT\n"
    )
    image = tokenize(src).eeprom

    def run() -> tuple:
        machine.DEFAULT_CACHE.clear()
        m = Machine(image)
        reason = m.run(until_us=5e6)
        return reason, m.debug_output, m.ram, m.time_us, m.statements, bytes(m.eeprom)

    normal = run()
    monkeypatch.setattr(codegen, "MAX_DEPTH", 1)
    spilled = run()
    machine.DEFAULT_CACHE.clear()
    assert normal[0] is StopReason.END and normal[1].count(b"\r") == 5
    assert spilled == normal


def test_code_python_refuses_is_a_vm_error(monkeypatch: pytest.MonkeyPatch) -> None:
    # the last resort: if Python's compiler still refused a block (here, by switching the
    # temporaries off), the instruction is refused with its address, after the output so far
    monkeypatch.setattr(codegen, "MAX_DEPTH", 10**9)
    machine.DEFAULT_CACHE.clear()
    image = assemble([debug(*text("a")), let(_plus_chain(150)), END])
    try:
        with pytest.raises(VMError, match="too large for the VM's compiler") as err:
            emulate(image)
        assert err.value.debug == b"a"
    finally:
        machine.DEFAULT_CACHE.clear()


# ---- the tokenizer's limits are the VM's ----------------------------------------------------


def test_the_issues_three_refused_programs_run() -> None:
    # each was "a list never ends" / "more than 64 expression items" before
    s = "".join(chr(65 + i % 26) for i in range(258))
    assert emulate(HEAD + f'DEBUG "{s}"\n').debug == s.encode()
    values = ", ".join(str(i % 100) for i in range(258))
    assert emulate(HEAD + f"LOOKUP 257, [{values}], x\nDEBUG DEC x\n").debug == b"57"
    # NCD 5 = 3, then NCD 3 = 2 and NCD 2 = 2 for ever
    assert emulate(HEAD + "x = 5\nx = " + "NCD " * 63 + "x\nDEBUG DEC x\n").debug == b"2"


def largest(make: Callable[[int], str], n: int, code: int = 127) -> str:
    """make(n), after checking that it is the largest the tokenizer accepts: make(n + 1) fails
    with error `code` (127 "EEPROM full", 144 "Expression is too complex")."""
    with pytest.raises(PBasicError) as err:
        tokenize(make(n + 1))
    assert err.value.code == code
    return make(n)


def test_the_largest_lists_and_expressions_the_tokenizer_accepts_run() -> None:
    def chars(n: int) -> str:
        return "".join(chr(97 + i % 26) for i in range(n))

    src = largest(lambda n: HEAD + f'DEBUG "{chars(n)}"\n', 1088)
    assert emulate(src).debug == chars(1088).encode()
    src = largest(lambda n: HEAD + f"LOOKUP {n - 1}, [{'1, ' * (n - 1)}0], x\nDEBUG DEC x\n",
                  1807)
    assert emulate(src).debug == b"0"  # the last value
    # LOOKDOWN keeps the first match: 9 is the last two values (past the flat-chain threshold)
    src = largest(lambda n: HEAD + f"x = 9\nLOOKDOWN x, [{'5, ' * (n - 2)}9, 9], x\n"
                                   "DEBUG DEC x\n", 1476)
    assert emulate(src).debug == b"1474"
    assert emulate(src.replace("x = 9", "x = 5")).debug == b"0"
    src = largest(lambda n: HEAD + f"x = {n - 1}\nON x GOTO {'A, ' * (n - 1)}B\n"
                                   'A: DEBUG "A"\nEND\nB: DEBUG "B"\n', 1080)
    assert emulate(src).debug == b"B"
    # NCD 5 = 3, then NCD 3 = 2 and NCD 2 = 2; 69 items of 7 bits after the first of 6, and
    # the word read of 11: 6 + 68 * 7 + 11 = 493 bits, under the 496 of tokens.md §2.6
    src = largest(lambda n: HEAD + "x = 5\nx = " + "NCD " * n + "x\nDEBUG DEC x\n", 69, 144)
    assert emulate(src).debug == b"2"
    # DCD 5 = 32, DCD 32 = DCD 0 = 1, then a period of 4 (1, 2, 4, 16): 69 DCDs give
    # (1, 2, 4, 16)[(69 - 2) % 4] = 16
    src = largest(lambda n: HEAD + "x = 5\nx = " + "DCD " * n + "x\nDEBUG DEC x\n", 69, 144)
    assert emulate(src).debug == b"16"


# ---- a VMError mid-run keeps what came before ------------------------------------------------


def test_emulate_prints_the_output_then_where_it_stopped(tmp_path: Path) -> None:
    image = tmp_path / "bad.bin"
    image.write_bytes(assemble([debug(*text("hello\r")), debug(e0([const(0x1FF), const(5)])),
                                END]))
    separate = "mix_stderr" in CliRunner.__init__.__code__.co_varnames
    runner = CliRunner(mix_stderr=False) if separate else CliRunner()
    with wall_limit(20):
        res = runner.invoke(main, ["emulate", str(image), "--raw"], catch_exceptions=False)
        piped = runner.invoke(main, ["emulate", str(image)], catch_exceptions=False)
    assert res.exit_code == 1
    assert res.stdout_bytes == b"hello\r"  # the exact DEBUG bytes before the stop
    assert piped.exit_code == 1 and piped.stdout_bytes == b"hello\n"  # piped: CR ends a line
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("stampgen: error: the program stopped at 0.00")
    address = 14 + bits(debug(*text("hello\r")))
    assert f"after 1 statement: cannot decode the program at bit address {address}:" in err[0]
    assert f"(EEPROM byte ${2047 - address // 8:03X})" in err[0]


# ---- no wall-time work for pins nothing drives ------------------------------------------------


def test_count_pulsin_rctime_skip_sampling_when_no_device_drives_a_pin(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # `stampgen emulate` always attaches its DEBUG printer, a device that drives no pin; COUNT
    # 0, 65535 sampled it every 4 µs: 16 million calls, a dozen wall seconds, to read 0
    calls = []
    real = PinIO.sample
    monkeypatch.setattr(PinIO, "sample", lambda self, t, pin: calls.append(t) or real(
        self, t, pin))
    src = HEAD + "COUNT 0, 65535, x\nDEBUG DEC x\nPULSIN 1, 1, x\nDEBUG DEC x\n" \
        "RCTIME 2, 0, x\nDEBUG DEC x, DEC INS\n"
    with wall_limit(20):
        result = emulate(src, max_time=100, devices=[EventLog()])
    # an undriven input reads 0: no cycles, no pulse (0 after the 131 ms limit), and RCTIME
    # in state 0 times the 0 for 131,070 µs, which is 65535 units, over the limit: 0
    assert result.debug == b"0000" and result.reason is StopReason.END
    assert calls == []

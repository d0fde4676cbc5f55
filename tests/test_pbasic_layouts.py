"""Instruction layouts the corpus hardly exercises, against the bit strings of tokens.md §4.

Each expected stream is assembled here from the spec's notation with a small encoder written
from §1.3 and §2.2 alone (not the tokenizer's own helpers): P(e) = 1 X(e), C(k) = P(#k),
OP(x) = 0 + 6 bits, A(L) = 14-bit address field, Lbl(L) = 1 101110 1 A(L), Wr(v) = X(write v) 0,
input items start with a type bit and lists end with 0.
"""

from __future__ import annotations

import pytest

from stampgen.pbasic import tokenize

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
DECLS = "b VAR Byte\nw VAR Word\ns VAR Byte(4)\n"
# tokens.md §6.4: w is the only word -> W0 (word 3); bytes from 2*(3+1) = 8: b = 8, s = 9..12
B, S = 8, 9


def const(v: int) -> str:
    """X(#v), tokens.md §2.2: 10nnnn, then one bit for 0 / 2^n, else the n+1 bits of v."""
    n = max(v.bit_length() - 1, 0)
    if v & (v - 1) == 0:
        return "10" + format(n, "04b") + ("1" if v == 0 else "0")
    return "10" + format(n, "04b") + format(v, f"0{n + 1}b")


def P(x: str) -> str:  # noqa: N802 - the spec's notation
    return "1" + x


def C(v: int) -> str:  # noqa: N802
    return P(const(v))


def OP(code: int) -> str:  # noqa: N802
    return "0" + format(code, "06b")


def A(addr: int) -> str:  # noqa: N802
    return format(addr & 7, "03b") + format(addr >> 3, "011b")


def Lbl(addr: int) -> str:  # noqa: N802
    return "1" + "101110" + "1" + A(addr)


def byte_write(addr: int) -> str:
    return "111010" + format(addr, "05b")


def word_write(addr: int) -> str:
    return "111011" + format(addr, "04b")


START = A(14)  # no GOSUBs: the program starts at bit 14 (tokens.md §1.2)
END = OP(0x00)


def stream(body: str) -> str:
    image = tokenize(HEAD + DECLS + body).eeprom
    return "".join(format(byte, "08b") for byte in image[::-1])


def expect(body: str, bits: str) -> None:
    """*body* compiles to START, *bits*, the final END, then zero padding."""
    got = stream(body)
    want = START + bits + END
    assert got[: len(want)] == want
    assert set(got[len(want) :]) <= {"0"}


SERIN_NOFLOW, SERIN_FLOW, SEROUT_NOFLOW, SEROUT_FLOW = 0x22, 0x23, 0x20, 0x21


def _serin_tail(pin_bits: str, opcode: int) -> str:
    """P(84) P(pin) OP, then the input sequence [b] (one plain item: 0 Wr(b), list end 0)."""
    return C(84) + pin_bits + OP(opcode) + "0" + byte_write(B) + "0" + "0"


def test_serin_parity_label() -> None:
    # §4.1: SERIN p, b, PL, [..] -> Lbl(PL) C(0) C(1) P(b) P(p) OP inseq; PL is the next line
    body_len = len(Lbl(0) + C(0) + C(1) + _serin_tail(C(1), SERIN_NOFLOW))
    bits = Lbl(14 + body_len) + C(0) + C(1) + _serin_tail(C(1), SERIN_NOFLOW)
    expect("SERIN 1, 84, Here, [b]\nHere:\n", bits)


def test_serin_parity_and_timeout() -> None:
    # §4.1: SERIN p, b, PL, to, TL, [..] -> Lbl(PL) Lbl(TL) P(to) P(b) P(p) OP inseq
    # both labels are the start (bit 14)
    bits = Lbl(14) + Lbl(14) + C(500) + _serin_tail(C(1), SERIN_NOFLOW)
    expect("Top:\nSERIN 1, 84, Top, 500, Top, [b]\n", bits)


def test_serin_flow_with_timeout() -> None:
    # §4.1: SERIN p\f, b, to, TL, [..] -> Lbl(TL) P(to) P(b) P(p) P(f) OP(SerinFlow) inseq
    bits = Lbl(14) + C(100) + C(84) + C(1) + C(2) + OP(SERIN_FLOW) + "0" + byte_write(B) + "00"
    expect("Top:\nSERIN 1\\2, 84, 100, Top, [b]\n", bits)


def test_serout_pace_and_flow_timeout() -> None:
    # §4.1: SEROUT p, b, pace, [..] -> P(pace) P(b) P(p) OP outseq (item E0(e), list end 0);
    # SEROUT p\f, b, to, TL, [..] -> Lbl(TL) P(to) P(b) P(p) P(f) OP(SeroutFlow) outseq
    item = "110010" + format(B, "05b")  # read b
    first = C(20) + C(84) + C(3) + OP(SEROUT_NOFLOW) + item + "0" + "0"
    second = Lbl(14) + C(100) + C(84) + C(3) + C(4) + OP(SEROUT_FLOW) + item + "0" + "0"
    expect("Top:\nSEROUT 3, 84, 20, [b]\nSEROUT 3\\4, 84, 100, Top, [b]\n", first + second)


@pytest.mark.parametrize(
    ("item", "bits"),
    [  # §4.3 input items; then the list end 0
        ("NUM w", "1" + const(0x1106) + "1" + const(0) + "0" + word_write(3) + "0"),
        ("SNUM w", "1" + const(0x1506) + "1" + const(0) + "0" + word_write(3) + "0"),
        ("HEX2 b", "1" + const(0x3E0) + "1" + const(0) + "0" + byte_write(B) + "0"),
        ("STR s\\4", "1" + const(S) + "1" + const(4) + "0"),
        ("STR s\\4\\13", "1" + const(13) + "1" + const(S | 0x200) + "1" + const(4) + "0"),
        ("SKIP 3", "1" + const(0x400) + "1" + const(3) + "0"),
        ("WAITSTR s", "1" + const(S | 0x800) + "1" + const(32) + "0"),
        ("WAITSTR s\\2", "1" + const(S | 0xA00) + "1" + const(2) + "0"),
        # WAIT(c1..ck): ck first, ..., c1, then 0xC44 and k; "ok" is two characters
        ('WAIT("ok", 13)', "1" + const(13) + "1" + const(ord("k")) + "1" + const(ord("o"))
         + "1" + const(0xC44) + "1" + const(3) + "0"),
    ],
)
def test_debugin_items(item: str, bits: str) -> None:
    # §4.1: DEBUGIN items -> C(1) C(84) C(16) OP(SerinNoFlow) inseq
    expect(f"DEBUGIN {item}\n", C(1) + C(84) + C(16) + OP(SERIN_NOFLOW) + bits + "0")


def _chars(text: str) -> str:
    """One output item per character: E0(#ch), joined by 1 (tokens.md §4.2)."""
    return "".join(const(ord(ch)) + "0" + "1" for ch in text)


@pytest.mark.parametrize(
    ("item", "bits"),
    [  # §4.2 output items (the last one of the list is followed by 0, not 1)
        ("STR s", const(S | 0x200) + "1" + const(32) + "0"),
        ("REP \"*\"\\5", const(42) + "1" + const(0x400) + "1" + const(5) + "0"),
        # ? e: the text "b = ", then DEC (0x1B6) and the value, then CR
        ("? b", _chars("b = ") + const(0x1B6) + "1" + "110010" + format(B, "05b") + "0" + "1"
         + const(13) + "0"),
        # HEX ? e: the formatter gets the 0x800 "indicated" bit ($ prefix)
        ("HEX ? b", _chars("b = ") + const(0x1C0 | 0x800) + "1" + "110010" + format(B, "05b")
         + "0" + "1" + const(13) + "0"),
        # STR ? bv\n: the text, ' = "', the STR item, '"', CR
        ("STR ? s\\2", _chars('s = "') + const(S) + "1" + const(2) + "0" + "1" + const(34) + "0"
         + "1" + const(13) + "0"),
        # ASC ? e: text, ' = "', the value, '"', CR
        ("ASC ? b", _chars('b = "') + "110010" + format(B, "05b") + "0" + "1" + const(34) + "0"
         + "1" + const(13) + "0"),
    ],
)
def test_debug_items(item: str, bits: str) -> None:
    # §4.1: DEBUG items -> C(84) C(16) OP(SeroutNoFlow) outseq
    expect(f"DEBUG {item}\n", C(84) + C(16) + OP(SEROUT_NOFLOW) + bits + "0")

"""Operators and DEBUG number formatting against the manuals' own examples (semantics.md §3, §5.2).

Each expected value is quoted from the manual page named beside it or derived by hand in a comment.
Programs run through the real pipeline: stampgen.pbasic tokenizes, the VM executes.
"""

from __future__ import annotations

import pytest

from stampgen.pbasic import tokenize
from stampgen.vm import emulate
from stampgen.vm.ops import format_number

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\nw VAR Word\nb VAR Byte\n"


def out(body: str) -> bytes:
    return emulate(tokenize(HEAD + body + "\nEND\n").eeprom).debug


@pytest.mark.parametrize("expr, value", [
    ("12 + 3 * 2 / 4", 7),  # strictly left to right, M22 p.103
    ("100 */ $0180", 150),  # M22 p.112
    ("$FDE8 ** $FDE8", 0xFBD4),  # M22 p.111
    ("1000 // 6", 4),  # M22 p.113
    ("9742 DIG 2", 7),  # M20 p.72
    ("%10101101 REV 4", 0b1011),  # M22 p.118
    ("%11001011 REV 4", 0b1101),  # M20 p.73
    ("NCD %1101", 4),  # M22 p.107
    ("DCD 12", 4096),  # M20 p.64
    ("SQR 100", 10),  # M22 p.109
    ("SQR 99", 9),  # truncates, M20 p.66
    ("ABS -99", 99),  # M22 p.105
    ("0 - 1 MIN 0", 65535),  # unsigned: 65535 is not below 0, M18 p.243
    ("65535 + 1 MAX 65535", 0),  # 65535+1 wraps to 0, M22 p.116
    ("- 99", 65437),  # two's complement, M18 p.270
    ("$FFFF + 2", 1),  # carry lost, M22 p.109
    ("300 * 300", 24464),  # low 16 bits of 90000 = 90000 - 65536
    ("1 << 15 >> 3", 4096),
    ("$F0F0 & $FF00 | $000F ^ $0FF0", ((0xF0F0 & 0xFF00) | 0x000F) ^ 0x0FF0),
    ("~ 0", 65535),
    ("SIN 64", 127),  # M18 p.238
    ("COS 0", 127),  # COS is the x coordinate: COS 0 = SIN 64
])
def test_operator_values(expr: str, value: int) -> None:
    assert out(f"w = {expr}\nDEBUG DEC w") == str(value).encode()


def test_lookdown_comparison_operator() -> None:
    # M22 p.273: "Value greater than item 2 in list" because the first item 17 is greater
    # than is 13; the comparison is Target op Value
    src = ("result VAR Nib\nb = 17\nresult = 15\nLOOKDOWN b, >[26, 177, 13, 1, 0, 17, 99], result\n"
           "DEBUG \"Value greater than item \", DEC result, \" in list\"")
    assert out(src) == b"Value greater than item 2 in list"
    # no item satisfies the comparison: the variable is left unaffected (M22 p.271)
    assert out("result VAR Nib\nresult = 15\nLOOKDOWN 5, <[1, 2], result\nDEBUG DEC result") \
        == b"15"


def test_byte_store_truncates() -> None:
    # -99 stored into a byte is 157 (M22 p.105): $FF9D & $FF
    assert out("b = -99\nDEBUG DEC b, \" \", SDEC b") == b"157 157"


def test_unsigned_comparison() -> None:
    # -99 < 100 is false because -99 is 65437 (M18 p.270)
    assert out('IF -99 < 100 THEN\n DEBUG "T"\nELSE\n DEBUG "F"\nENDIF') == b"F"


@pytest.mark.parametrize("fmt, value, text", [
    # M22 p.166: x = -65
    (0x100 | 0x200 | 0x400 | ((16 - 5) << 4) | 6, 0xFFBF, b"-00065"),  # SDEC5
    (0x100 | 0x200 | 0x400 | 0x800 | ((16 - 4) << 4) | 0, 0xFFBF, b"-$0041"),  # ISHEX4
    (0x100 | 0x200 | 0x400 | 0x800 | 0 | 14, 0xFFBF, b"-%0000000001000001"),  # ISBIN16
    (0x100 | 0x200 | ((16 - 5) << 4) | 6, 0xFFBF, b"65471"),  # DEC5
    (0x100 | 0x200 | 0x800 | ((16 - 4) << 4), 0xFFBF, b"$FFBF"),  # IHEX4
    (0x100 | 0x200 | 0x800 | 14, 0xFFBF, b"%1111111110111111"),  # IBIN16
    (0x100 | 0x200 | ((16 - 4) << 4) | 6, 65, b"0065"),  # DEC4 65, M22 p.163
    (0x100 | 0x200 | ((16 - 4) << 4) | 6, 56422, b"6422"),  # DEC4 drops leading digits
    (0x1B6, 0, b"0"),  # plain DEC of 0
    (0x1C0, 0xABCD, b"ABCD"),  # HEX is upper case
    (0x10E, 5, b"101"),  # BIN without leading zeros
])
def test_format_number(fmt: int, value: int, text: bytes) -> None:
    assert format_number(fmt, value) == text


def test_formatters_through_debug() -> None:
    got = out("w = -65\nDEBUG SDEC5 w, \" \", ISHEX4 w, \" \", IBIN w, \" \", HEX2 w, \" \", DEC w")
    assert got == b"-00065 -$0041 %1111111110111111 BF 65471"

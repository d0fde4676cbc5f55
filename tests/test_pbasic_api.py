"""The tokenizer's API and format details, against values derived by hand from the spec."""

from __future__ import annotations

import pytest

import stampgen
from stampgen.errors import StampgenError
from stampgen.pbasic import ERROR_TEXTS, PBasicError, Program, tokenize
from stampgen.pbasic import opcodes as oc
from stampgen.pbasic.bitstream import BitStream, address_field
from stampgen.pbasic.errors import line_col
from stampgen.pbasic.expr import const_item
from stampgen.pbasic.symbols import MODULES

HEAD25 = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"


def _bits(code: int, payload: int, width: int) -> str:
    return format(code, "06b") + (format(payload, f"0{width}b") if width else "")


@pytest.mark.parametrize(
    ("value", "bits"),
    [  # tokens.md §2.2 examples
        (0, "100000" + "1"),
        (1, "100000" + "0"),
        (3, "100001" + "11"),
        (850, "101001" + "1101010010"),
        (65535, "101111" + "1" * 16),
        (32768, "101111" + "0"),
    ],
)
def test_constant_encoding(value: int, bits: str) -> None:
    assert _bits(*const_item(value)) == bits


def test_formatter_words_match_spec_examples() -> None:
    # tokens.md §4.2: DEC 0x1B6, DEC3 0x3D6, SDEC 0x5B6, HEX 0x1C0, IHEX2 0xBE0, BIN 0x10E,
    # IBIN 0x90E, ISHEX 0xDC0
    assert oc.formatter_word(10, None, False, False) == 0x1B6
    assert oc.formatter_word(10, 3, False, False) == 0x3D6
    assert oc.formatter_word(10, None, True, False) == 0x5B6
    assert oc.formatter_word(16, None, False, False) == 0x1C0
    assert oc.formatter_word(16, 2, False, True) == 0xBE0
    assert oc.formatter_word(2, None, False, False) == 0x10E
    assert oc.formatter_word(2, None, False, True) == 0x90E
    assert oc.formatter_word(16, None, True, True) == 0xDC0


def test_address_field_and_stream_layout() -> None:
    # address 14 = 0b1110: low 3 bits 110, then 14 >> 3 = 1 in 11 bits
    assert format(address_field(14), "014b") == "110" + "00000000001"
    stream = BitStream()
    stream.write(0b1, 1)  # stream bit 0 -> bit 7 of byte 0x7FF
    stream.write(0b0000000_1, 8)  # stream bit 8 -> bit 7 of byte 0x7FE
    image = bytearray(2048)
    assert stream.to_eeprom(image) == 2
    assert image[0x7FF] == 0x80 and image[0x7FE] == 0x80


def test_worked_example_packet() -> None:
    # protocol.md §4.1: the one packet of DEBUG "HI", CR / STOP, downloaded to a real BS2
    program = tokenize("' {$STAMP BS2}\nDEBUG \"HI\", CR\nSTOP\n")
    packet = bytes.fromhex("FF 00 00 00 00 30 A0 C7 92 66 48 13 84 4C 35 07 C0 4B")
    assert program.packets == [packet]
    assert sum(program.packets[0]) % 256 == 0
    assert program.language == 200 and program.module == 2 and program.debug
    assert program.var_counts == [0, 0, 0, 0]
    assert program.flags[0x7F0:0x7F3] == bytes([0x80] * 3)  # unused bytes in a sent block
    assert program.flags[0x7FF] == 0x83  # program byte, downloaded


def test_program_api_types() -> None:
    program = stampgen.tokenize(HEAD25 + "x VAR Byte\nx = 3\nEND\n")
    assert isinstance(program, Program)
    assert isinstance(program.eeprom, bytes) and len(program.eeprom) == 2048
    assert isinstance(program.flags, bytes) and len(program.flags) == 2048
    assert all(isinstance(p, bytes) and len(p) == 18 for p in program.packets)
    assert program.var_counts == [0, 0, 1, 0]
    assert not program.debug and program.language == 250


def test_let_bits_by_hand() -> None:
    # W0 = 3, then the final END. Header: start address 14 (no GOSUBs) = 110 00000000001.
    # P(#3) = 1 100001 11; P(write W0) = 1 111011 0011 (word write, address 3);
    # OP(Done) = 0 011010; final END = 0 000000.
    program = tokenize(HEAD25 + "W0 = 3\n")
    bits = "11000000000001" + "110000111" + "11110110011" + "0011010" + "0000000"
    bits += "0" * (-len(bits) % 8)
    expected = bytes(int(bits[i : i + 8], 2) for i in range(0, len(bits), 8))
    assert program.eeprom[2048 - len(expected) :] == expected[::-1]
    assert program.eeprom[: 2048 - len(expected)] == bytes(2048 - len(expected))


def test_data_bytes_and_flags() -> None:
    # DATA 1, WORD 1000 -> 01 E8 03 (little-endian word); (3) reserves undefined bytes
    program = tokenize(HEAD25 + "T DATA 1, WORD 1000, (3)\nX DATA 9\n")
    assert program.eeprom[:5] == bytes([1, 0xE8, 0x03, 0, 0])
    assert program.eeprom[6] == 9  # X follows the 3 reserved bytes
    assert [f & 3 for f in program.flags[:7]] == [2, 2, 2, 1, 1, 1, 2]
    assert [p[0] for p in program.packets] == [0x80]  # DATA only: no program packets
    assert program.program_bytes == 0


def test_error_attributes() -> None:
    # tokens.md §7.1: `x = 5 +` on line 5 -> 5:8, length 1, error 141 (at the line end)
    source = HEAD25 + "x VAR Byte\nW0 = 1\nx = 5 +\n"
    with pytest.raises(PBasicError) as info:
        tokenize(source)
    err = info.value
    assert isinstance(err, StampgenError)
    assert (err.code, err.line, err.column, err.length) == (141, 5, 8, 1)
    assert err.message == ERROR_TEXTS[141]
    assert err.message == "Expected a constant, variable, unary operator, or '('"
    assert source[err.start] == "\n"
    assert str(err) == "5:8: error 141: " + err.message


@pytest.mark.parametrize(
    ("body", "code", "text"),
    [
        ("GOTO Nowhere\n", 111, "Nowhere"),  # tokens.md §7.1
        ("x VAR Byte\nLOOKDOWN x, [1], 5\n", 135, "5"),
        ("y VAR Word\ny = 70000\n", 109, "70000\n"),  # the digits and the character after
        ("z = 1\n", 174, "z"),
        ("x VAR Byte\nx = (5\n", 142, "\n"),
    ],
)
def test_error_spans(body: str, code: int, text: str) -> None:
    source = HEAD25 + body
    with pytest.raises(PBasicError) as info:
        tokenize(source)
    err = info.value
    assert err.code == code
    assert source[err.start : err.start + err.length] == text


def test_missing_stamp_directive() -> None:
    with pytest.raises(PBasicError) as info:
        tokenize("END\n")
    assert (info.value.code, info.value.start, info.value.length) == (156, 0, 0)


def _code_bits(program: Program, count: int) -> str:
    """The first *count* bits after the 14-bit start address (no GOSUBs), read from 0x7FF down."""
    stream = "".join(format(program.eeprom[0x7FF - k], "08b") for k in range(8))
    return stream[14 : 14 + count]


@pytest.mark.parametrize(("name", "module", "done", "baud"),
                         [("BS2", 2, 0x1A, 84), ("bs2e", 3, 0x1D, 84), ("BS2sx", 4, 0x1D, 240),
                          ("BS2P", 5, 0x1F, 240), ("BS2pe", 6, 0x1F, 84)])
def test_family_modules_move_done_and_debug_baud(name: str, module: int, done: int,
                                                 baud: int) -> None:
    """modules.md §4: the module id, `var = expr`'s end code and DEBUG's 9600-baud constant.

    ``B0 = 1`` is 1 P(1) 1 P(write B0) 0 Done, and ``DEBUG 65`` starts 1 P(baud) 1 P(16)
    0 SEROUT, as on the BS2 (tokens.md §4.1, §4.2) but with the module's codes.
    """
    head = f"' {{$STAMP {name}}}\n"
    let = tokenize(head + "B0 = 1\n")
    assert let.module == module and not let.debug
    want = "1" + _bits(*const_item(1)) + "1" + _bits(oc.ITEM_WRITE | oc.SIZE_BYTE, 6, 5)
    want += "0" + format(done, "06b")
    assert _code_bits(let, len(want)) == want
    debug = tokenize(head + "DEBUG 65\n")
    assert debug.debug and debug.module == module
    want = "1" + _bits(*const_item(baud)) + "1" + _bits(*const_item(16))
    want += "0" + format(oc.OP_SEROUT_NOFLOW, "06b")
    assert _code_bits(debug, len(want)) == want


@pytest.mark.parametrize(("name", "lang", "extra"),
                         [("BS2", "", 0), ("BS2e", "", 3), ("BS2sx", "", 3), ("BS2p", "", 20),
                          ("BS2pe", "", 20), ("BS2e", "' {$PBASIC 2.5}\n", 3),
                          ("BS2pe", "' {$PBASIC 2.5}\n", 20)])
def test_family_words_fill_the_symbol_table(name: str, lang: str, extra: int) -> None:
    """1.30's 1024-name table holds the built-ins: 363 (+33 in PBASIC 2.5) on a BS2, plus GET PUT
    RUN on the BS2e/sx and 20 module words on the BS2p/pe (modules.md §3), so error 128 comes
    that many CONs earlier (BS2 2.0 fails at the 662nd CON, BS2e at the 659th, BS2p at the
    642nd, BS2e 2.5 at the 626th: the counts tokenizer 1.30 gives)."""
    room = 1024 - 363 - (33 if lang else 0) - extra  # user names that fit

    def program(n: int) -> str:
        cons = "".join(f"c{k} CON {k}\n" for k in range(n))
        return f"' {{$STAMP {name}}}\n{lang}{cons}END\n"

    assert tokenize(program(room)).module == MODULES[name.upper()]
    with pytest.raises(PBasicError) as info:
        tokenize(program(room + 1))
    assert info.value.code == 128 and info.value.line == room + 2 + (1 if lang else 0)


def test_nothing_to_tokenize() -> None:
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD25 + "x VAR Byte\nMain:\n")
    assert info.value.code == 157


def test_gosub_table() -> None:
    # 2 GOSUBs: start address 14*(2+1) = 42; slot k holds the address after GOSUB k
    program = tokenize(HEAD25 + "GOSUB A\nGOSUB A\nEND\nA: RETURN\n")
    bits = "".join(format(b, "08b") for b in program.eeprom[::-1])
    assert bits[:14] == format(address_field(42), "014b")
    # GOSUB = 0 001010, id 8 bits, address 14 bits: 29 bits each
    assert bits[14:28] == format(address_field(42 + 29), "014b")
    assert bits[28:42] == format(address_field(42 + 58), "014b")


def test_line_col_line_endings() -> None:
    text = "ab\ncd\r\nef\rg"
    assert line_col(text, 0) == (1, 1)
    assert line_col(text, 3) == (2, 1)
    assert line_col(text, 6) == (2, 4)  # the LF of a CRLF stays on its line
    assert line_col(text, 7) == (3, 1)
    assert line_col(text, 10) == (4, 1)


def test_crlf_and_cr_give_the_same_image() -> None:
    source = HEAD25 + "x VAR Byte\nFOR x = 1 TO 3\n  DEBUG DEC x, CR\nNEXT\n"
    want = tokenize(source).eeprom
    assert tokenize(source.replace("\n", "\r\n")).eeprom == want
    assert tokenize(source.replace("\n", "\r")).eeprom == want
    assert tokenize(source.replace(" ", "\t")).eeprom == want


def test_symbol_table_fills_up() -> None:
    # tokens.md §6.5: the symbol table holds 1024 names, the ~400 built-ins included, so 600
    # user constants fit and 700 do not (error 128 at the name that no longer fits)
    def consts(n: int) -> str:
        return HEAD25 + "".join(f"K{i} CON {i}\n" for i in range(n)) + "END\n"

    assert tokenize(consts(600)).packets
    with pytest.raises(PBasicError) as info:
        tokenize(consts(700))
    err = info.value
    assert err.code == 128 and err.message == "Symbol table full"
    assert consts(700)[err.start : err.start + err.length].startswith("K")


@pytest.mark.parametrize(
    ("source", "code", "marked"),
    [  # a quoted name in a directive: its element is the text between the quotes, so errors
       # about it mark that text; an empty one marks the character after the opening quote
        ("' {$STAMP BS2}\n' {$PBASIC \"2.5\"}\nEND\n", 112, "2.5"),
        ("' {$STAMP BS2}\n' {$PBASIC 2.5 \"x\"}\nEND\n", 201, "x"),
        ("' {$STAMP BS2, \"\"}\nEND\n", 101, '"'),
        ("' {$STAMP BS2, \"abc\nEND\n", 102, "abc"),
    ],
)
def test_directive_file_name_errors(source: str, code: int, marked: str) -> None:
    with pytest.raises(PBasicError) as info:
        tokenize(source)
    err = info.value
    assert err.code == code
    assert source[err.start : err.start + err.length] == marked

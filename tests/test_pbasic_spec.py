"""Facts the format spec (../shared/spec/tokens.md) marks as checked against Parallax's tokenizer.

Each test names the section it comes from; expected bit strings are derived by hand in comments
from the item codes of tokens.md §2 (constants 10nnnn, word read 110011 + 4-bit address, write
111011, operators: + 15, * 18, & 10, | 11, ~ 2, NEG 3, > 30, < 31, = 28).
"""

from __future__ import annotations

import pytest

from stampgen.pbasic import PBasicError, tokenize

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"


def stream(source: str) -> str:
    """The program bit stream as a string of 0/1 (bit 0 = bit 7 of byte 0x7FF)."""
    image = tokenize(source).eeprom
    return "".join(format(b, "08b") for b in image[::-1])


def let_bits(source_expr: str) -> str:
    """Bits of ``W0 = <expr>`` after the 14-bit start address (no GOSUBs)."""
    return stream(HEAD + f"W0 = {source_expr}\n")[14:]


def word(addr: int) -> str:
    return "110011" + format(addr, "04b")


def op(code: int) -> str:
    return "1" + format(code, "06b")


WRITE_W0 = "1" + "111011" + "0011"  # write W0 (word address 3)
DONE = "0" + "011010"


@pytest.mark.parametrize(
    ("expr", "items"),
    [
        # §2.5: a + b * c -> a b + c *  (W1..W3 are word addresses 4..6)
        ("W1 + W2 * W3", word(4) + "1" + word(5) + op(15) + "1" + word(6) + op(18)),
        # §2.5: -a + b -> a NEG b +
        ("-W1 + W2", word(4) + op(3) + "1" + word(5) + op(15)),
        # §2.5: a + SQR b * c -> a b SQR + c *
        ("W1 + SQR W2 * W3", word(4) + "1" + word(5) + op(0) + op(15) + "1" + word(6) + op(18)),
    ],
)
def test_strict_left_to_right(expr: str, items: str) -> None:
    assert let_bits(expr).startswith("1" + items + WRITE_W0 + DONE)


def test_condition_layout() -> None:
    # §2.5: x > 3 AND y < 100 OR NOT x = 2 -> x 3 > y 100 < & x 2 = ~ |
    # constants: 3 = 100001 11, 100 = 100110 1100100, 2 = 100001 0
    bits = stream(HEAD + "IF W1 > 3 AND W2 < 100 OR NOT W1 = 2 THEN Done\nDone:\n")[14:]
    cond = (word(4) + "1" + "100001" + "11" + op(30) + "1" + word(5) + "1" + "100110" + "1100100"
            + op(31) + op(10) + "1" + word(4) + "1" + "100001" + "0" + op(28) + op(2) + op(11))
    assert bits.startswith("1" + cond + "0" + "001101")  # then OP(If) = 0 001101


def test_bare_and_negated_conditions() -> None:
    # §2.5: IF x THEN -> x ; IF NOT x -> x ~
    if_op = "0001101"
    assert stream(HEAD + "IF W1 THEN L\nL:\n")[14:].startswith("1" + word(4) + if_op)
    assert stream(HEAD + "IF NOT W1 THEN L\nL:\n")[14:].startswith("1" + word(4) + op(2) + if_op)


def test_stack_limit() -> None:
    # §2.6: 1+(1+(...(1+1))) fails with 9 constants and passes with 8; SQR as the last fails
    def nested(n: int, last: str = "1") -> str:
        return "1+(" * (n - 1) + last + ")" * (n - 1)

    tokenize(HEAD + f"W0 = {nested(8)}\n")
    for expr in (nested(9), nested(8, "SQR 1")):
        with pytest.raises(PBasicError) as info:
            tokenize(HEAD + f"W0 = {expr}\n")
        assert info.value.code == 144


def test_con_expressions() -> None:
    # §6.2: 2 + 3 * 4 = 20, -A + 100 = 80 (A = 20), 10 - -3 = 13, BS2 = 2, $PBASIC = 250
    cases = {"2 + 3 * 4": 20, "-A + 100": 80, "10 - -3": 13, "BS2": 2, "$PBASIC": 250}
    for expr, value in cases.items():
        direct = stream(HEAD + f"A CON 20\nW0 = {value}\n")
        assert stream(HEAD + f"A CON 20\nK CON {expr}\nW0 = K\n") == direct, expr
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD + "X CON 5 // 2\n")
    assert info.value.code == 129


@pytest.mark.parametrize(
    ("decl", "use", "code"),
    [  # §2.3 modifier errors
        ("x VAR Byte", "x.BYTE0 = 1", 139),
        ("n VAR Nib", "n.BIT4 = 1", 140),
        ("y VAR Word", "y.BIT16 = 1", 137),
        ("x VAR Byte", "x.WORD0 = 1", 137),
        ("t VAR Bit", "t.BIT0 = 1", 138),
    ],
)
def test_modifier_errors(decl: str, use: str, code: int) -> None:
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD + f"{decl}\n{use}\n")
    assert info.value.code == code


def test_var_allocation_order() -> None:
    # §6.4: 1 word, 6 bytes (3 + an array of 3), 3 nibs, 2 bits -> word 3; bytes 8-13;
    # nibs 28-30; bits 124-125. Writing the last of each shows its address in the write item.
    decls = "wv VAR Word\nba VAR Byte\nbb VAR Byte\nbc VAR Byte\narr VAR Byte(3)\n" \
            "na VAR Nib\nnb VAR Nib\nnc VAR Nib\nta VAR Bit\ntb VAR Bit\n"
    # X = 0 is P(#0) P(write X) OP(Done): 1 100000 1, then 1 + the write item
    for name, item in (("wv", "111011" + format(3, "04b")), ("ba", "111010" + format(8, "05b")),
                       ("nc", "111001" + format(30, "06b")), ("tb", "111000" + format(125, "08b"))):
        bits = stream(HEAD + decls + f"{name} = 0\n")[14:]
        assert bits.startswith("1" + "100000" + "1" + "1" + item + DONE), name
    assert tokenize(HEAD + decls + "wv = 0\n").var_counts == [2, 3, 6, 1]


def test_str_accepts_word_variable() -> None:
    # §4.2 quirk: DEBUG STR y with y = W0 compiles with address 3 (3 | 0x200 = 515, then 32)
    bits = stream(HEAD + "DEBUG STR W0\n")
    # 515 = 1000000011b -> code 101001 + 10 payload bits 1000000011
    assert "101001" + "1000000011" + "1" + "100101" + "0" in bits


def test_gosub_limit() -> None:
    # §1.2: G may be at most 255; a 256th gives error 145. Start address 14*(G+1).
    ok = HEAD + "GOSUB S\n" * 255 + "END\nS: RETURN\n"
    assert stream(ok)[:14] == format((14 * 256) & 7, "03b") + format((14 * 256) >> 3, "011b")
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD + "GOSUB S\n" * 256 + "END\nS: RETURN\n")
    assert info.value.code == 145


def test_sign_extended_string_byte() -> None:
    # §2.2: a source byte >= 0x80 in a string is sign-extended (e9 -> 65513 = 0xFFE9)
    assert stream(HEAD + 'W0 = "\u00e9"\n') == stream(HEAD + "W0 = 65513\n")


def test_nothing_to_tokenize_and_data_only() -> None:
    # §1.4: labels and declarations only -> 157; DATA only -> accepted, no program bytes
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD + "x VAR Byte\nK CON 3\nHere:\n")
    assert info.value.code == 157
    program = tokenize(HEAD + "T DATA 1, 2, 3\n")
    assert program.program_bytes == 0 and len(program.packets) == 1
    # 2.0: DO and LOOP are not reserved, so they are labels -> nothing to tokenize
    with pytest.raises(PBasicError) as info:
        tokenize("' {$STAMP BS2}\nDO\nLOOP\n")
    assert info.value.code == 157


def test_next_takes_no_variable() -> None:
    # §4.4: NEXT x -> 129
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD + "x VAR Byte\nFOR x = 1 TO 2\nNEXT x\n")
    assert info.value.code == 129


def test_case_condition_operators() -> None:
    # §2.5: in a CASE condition NOT gives 141 and AND/OR/XOR give 142
    for case, code in (("NOT 1", 141), ("1 AND 2", 142), ("1 OR 2", 142)):
        with pytest.raises(PBasicError) as info:
            tokenize(HEAD + f"x VAR Byte\nSELECT x\nCASE {case}\nx = 1\nENDSELECT\n")
        assert info.value.code == code, case


def test_pin_in_index_is_a_constant() -> None:
    # §2.5: x(p) = p with p PIN 3 -> index #3, value IN3 (bit read 110000 + 00000011)
    bits = stream(HEAD + "p PIN 3\nx VAR Byte\nx(p) = p\n")[14:]
    value = "110000" + "00000011"
    index = "100001" + "11"  # constant 3
    assert bits.startswith("1" + value + "1" + index + "1" + "111110")  # indexed byte write


def test_eeprom_full() -> None:
    # §1.6: 420 statements of 39 bits each are more than 16384 bits -> 127
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD + "W1 = W2 + W3 * W4\n" * 420)
    assert info.value.code == 127


@pytest.mark.parametrize(
    ("directives", "same_as"),
    [  # §7.3: sections not chosen are removed before any other pass; directives emit nothing
        ("#IF 0 #THEN\nHIGH 1\n#ELSE\nLOW 1\n#ENDIF\n", "LOW 1\n"),
        ("#DEFINE Fast\n#IF Fast #THEN\nHIGH 2\n#ENDIF\n", "HIGH 2\n"),  # plain #DEFINE = 65535
        ("#DEFINE N = 3\n#IF N = 3 AND $PBASIC = 250 #THEN\nHIGH 3\n#ENDIF\n", "HIGH 3\n"),
        ("#IF Undefined #THEN\nHIGH 4\n#ELSE\nLOW 4\n#ENDIF\n", "LOW 4\n"),  # undefined = 0
        ("#SELECT $STAMP\n#CASE BS2\nHIGH 5\n#CASE #ELSE\nLOW 5\n#ENDSELECT\n", "HIGH 5\n"),
    ],
)
def test_conditional_compilation(directives: str, same_as: str) -> None:
    assert tokenize(HEAD + directives).eeprom == tokenize(HEAD + same_as).eeprom


def test_conditional_compilation_errors() -> None:
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD + '#ERROR "Wrong board"\n')
    assert (info.value.code, info.value.message) == (199, "Wrong board")
    # §7.3: SQR-type operators and MIN MAX ... are not allowed in directives (189)
    for expr in ("SQR 4", "1 MIN 2"):
        with pytest.raises(PBasicError) as info:
            tokenize(HEAD + f"#IF {expr} #THEN\n#ENDIF\nEND\n")
        assert info.value.code == 189, expr
    with pytest.raises(PBasicError) as info:
        tokenize("' {$STAMP BS2}\n#IF 1 #THEN\n#ENDIF\n")  # 2.0: '#' is not a character
    assert info.value.code == 103

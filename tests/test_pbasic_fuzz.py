"""Robustness: whatever the input, tokenize() returns a Program or raises PBasicError.

The issue's list: seeded random text and bytes, sources over 64 KB, NUL bytes, non-ASCII, CRLF
and lone-CR line endings, tabs. Mutations start from every kind of corpus program (2.0 and 2.5
snippets, random programs, failing ones) and insert pieces of every kind of element: each
built-in name of the symbol table (instructions, formatters, modifiers, operators, constants),
every conditional-compile directive, punctuation, numbers and line ends.
Seeded, so a failure is reproducible; small enough to run in a few seconds.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from stampgen.pbasic import ERROR_TEXTS, PBasicError, Program, tokenize
from stampgen.pbasic.errors import line_col
from stampgen.pbasic.symbols import builtin_symbols

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
HEAD25 = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
HEAD20 = "' {$STAMP BS2}\n"
DIRECTIVES = ["#DEFINE", "#DEFINE A = 1", "#ERROR \"x\"", "#IF", "#IF 1 #THEN", "#THEN", "#ELSE",
              "#ENDIF", "#SELECT", "#SELECT $STAMP", "#CASE", "#CASE BS2", "#CASE #ELSE",
              "#CASE 1 TO 3", "#ENDSELECT", "#BOGUS", "' {$PBASIC 2.5}", "' {$STAMP BS2}",
              "' {$PORT COM1}", "' {$STAMP BS2SX}", "{$PBASIC 2.0}"]
PIECES = ["(", ")", "[", "]", ",", ":", ".", "?", "\\", "@", "=", "<", ">", "<>", "-", "+", "*/",
          '"', '""', '"ab"', "'", "\n", "\r", "\r\n", "\t", "\x00", "\x1a", "99999", "65535", "$",
          "$FF", "%", "%102", "x", "y", "Lbl", "Lbl:", "x VAR Byte", "y VAR Word", "K CON 3",
          "p PIN 1", "D DATA 1", "\u00e9", "\u20ac", "\x85", "a" * 33]
SNIPPETS = sorted(builtin_symbols(True)) + DIRECTIVES + PIECES


def _check(source: str) -> None:
    """A Program with the documented shapes, or a PBasicError that makes sense for *source*."""
    try:
        result = tokenize(source)
    except PBasicError as err:
        assert err.code == 0 or err.code in ERROR_TEXTS, err.code
        if err.code not in (0, 199):
            assert err.message == ERROR_TEXTS[err.code]
        assert 0 <= err.start <= len(source) + 1 and err.length >= 0
        assert (err.line, err.column) == line_col(source, err.start)
        return
    assert isinstance(result, Program)
    assert len(result.eeprom) == 2048 and len(result.flags) == 2048
    assert all(len(p) == 18 and sum(p) % 256 == 0 for p in result.packets)
    assert len(result.var_counts) == 4 and result.language in (200, 250)


def _corpus_sources() -> list[str]:
    """Every tenth corpus program of each kind (named snippets, rand_, err_; 2.0 and 2.5)."""
    files = sorted(CORPUS.glob("*.bs2"))
    return [p.read_bytes().decode("latin-1") for p in files[::10]]


SOURCES = _corpus_sources() or [HEAD25 + "x VAR Byte\nx = 1\nEND\n", HEAD20 + "END\n"]


def _mutate(rng: random.Random, source: str) -> str:
    for _ in range(rng.randint(1, 4)):
        p = rng.randrange(len(source) + 1)
        piece = rng.choice(SNIPPETS)
        sep = rng.choice(["", " ", "\n"])
        source = source[:p] + sep + piece + sep + source[p + rng.choice([0, 0, 1, 3]) :]
    return source


def test_mutated_programs() -> None:
    rng = random.Random(20261213)
    for _ in range(600):
        _check(_mutate(rng, rng.choice(SOURCES)))


def test_random_token_soup() -> None:
    rng = random.Random(7)
    for _ in range(300):
        head = rng.choice([HEAD25, HEAD20])
        _check(head + " ".join(rng.choice(SNIPPETS) for _ in range(rng.randint(1, 40))))


def test_random_bytes_and_text() -> None:
    rng = random.Random(11)
    for _ in range(200):
        _check("".join(chr(rng.randrange(256)) for _ in range(rng.randint(0, 200))))
        _check(HEAD25 + "".join(chr(rng.randrange(0x20, 0x3000)) for _ in range(50)))
        _check(rng.choice([HEAD25, HEAD20]) + bytes(rng.randrange(256) for _ in range(100))
               .decode("latin-1"))


@pytest.mark.parametrize("ending", ["\r\n", "\r", "\n\n", "\n\r"])
def test_line_endings(ending: str) -> None:
    for s in SOURCES[:40]:
        _check(s.replace("\n", ending))


def test_tabs_for_blanks() -> None:
    rng = random.Random(3)
    for s in SOURCES[:40]:
        _check(s.replace(" ", "\t"))
        _check("".join("\t" if c == " " and rng.random() < 0.5 else c for c in s))
    program = tokenize(HEAD25 + "x\tVAR\tByte\nx\t=\t1\n")
    assert program.var_counts == [0, 0, 1, 0]


def test_huge_sources() -> None:
    # over 64 KB: 7000 lines of 6 elements overflow the 10240-element list (107, tokens.md
    # §6.5), a huge comment, huge nesting, a huge string, a huge DATA line
    body = "x VAR Byte\n" + "x = x + 1\n" * 7000
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD25 + body)
    assert info.value.code == 107
    assert len(HEAD25 + body) > 65536
    _check(HEAD25 + "' " + "z" * 70000 + "\nEND\n")
    _check(HEAD25 + "x VAR Byte\nx = " + "(" * 40000 + "1" + ")" * 40000 + "\n")
    _check(HEAD25 + "IF 1 THEN\n" * 20000)
    _check(HEAD25 + 'DEBUG "' + "q" * 70000 + '"\n')
    _check(HEAD25 + "D DATA " + ", ".join(["1"] * 20000) + "\n")
    _check(HEAD25 + "#IF 1 #THEN\n" * 30000)
    program = tokenize(HEAD25 + ("' padding\n" * 7000) + "HIGH 1\n")  # 70 KB, still compiles
    assert program.packets


def test_nul_bytes() -> None:
    _check(HEAD25 + "x VAR Byte\x00\nx\t=\t1\x00END")
    # NUL is a line end (tokens.md §5: characters 0-8 and 10-31), so this is two statements
    two_lines = tokenize(HEAD25 + "HIGH 1\nLOW 2\n").eeprom
    assert tokenize(HEAD25 + "HIGH 1\x00LOW 2\n").eeprom == two_lines

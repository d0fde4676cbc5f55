"""Robustness: whatever the input, tokenize() returns a Program or raises PBasicError.

Seeded, so a failure is reproducible; small enough to run in about a second.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from stampgen.pbasic import PBasicError, Program, tokenize

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
HEAD25 = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"
SNIPPETS = [
    "IF", "THEN", "ELSE", "ENDIF", "FOR", "NEXT", "DO", "LOOP", "SELECT", "CASE", "ENDSELECT",
    "GOSUB", "GOTO", "(", ")", "[", "]", ",", ":", "\n", "\\", "?", "=", "<", "-", "STR", "DEC",
    "WAIT", "WORD", "@", '"', "'", "#IF", "x", "99999", "%", "$", "ON", "EXIT", "SERIN", "SEROUT",
    "DEBUGIN", "LOOKDOWN", "READ", "WRITE", "DATA", "VAR", "CON", "PIN", "\r", "\t", "\x00",
    "\u00e9", "\u20ac", "\r\n", "{$PBASIC 2.5}", "' {$STAMP BS2}",
]


def _check(source: str) -> None:
    try:
        result = tokenize(source)
    except PBasicError as err:
        assert err.code in range(0, 231)
        assert err.line >= 1 and err.column >= 1 and err.length >= 0
        return
    assert isinstance(result, Program)
    assert len(result.eeprom) == 2048 and len(result.flags) == 2048


def _corpus_sources() -> list[str]:
    return [p.read_bytes().decode("latin-1") for p in sorted(CORPUS.glob("rand_*.bs2"))[:60]]


def test_mutated_programs() -> None:
    rng = random.Random(20261213)
    sources = _corpus_sources() or [HEAD25 + "x VAR Byte\nx = 1\nEND\n"]
    for _ in range(400):
        s = rng.choice(sources)
        for _ in range(rng.randint(1, 4)):
            p = rng.randrange(len(s) + 1)
            s = s[:p] + rng.choice(SNIPPETS) + s[p + rng.randint(0, 3) :]
        _check(s)


def test_random_token_soup() -> None:
    rng = random.Random(7)
    for _ in range(300):
        _check(HEAD25 + " ".join(rng.choice(SNIPPETS) for _ in range(rng.randint(1, 40))))


def test_random_bytes_and_text() -> None:
    rng = random.Random(11)
    for _ in range(200):
        _check("".join(chr(rng.randrange(256)) for _ in range(rng.randint(0, 200))))
        _check(HEAD25 + "".join(chr(rng.randrange(0x20, 0x3000)) for _ in range(50)))


@pytest.mark.parametrize("ending", ["\r\n", "\r", "\n\n"])
def test_line_endings(ending: str) -> None:
    for s in _corpus_sources()[:20]:
        _check(s.replace("\n", ending))


def test_huge_sources() -> None:
    # over 64 KB: 7000 lines of 6 elements overflow the 10240-element list (107, tokens.md
    # §6.5), a huge comment, huge nesting
    body = "x VAR Byte\n" + "x = x + 1\n" * 7000
    with pytest.raises(PBasicError) as info:
        tokenize(HEAD25 + body)
    assert info.value.code == 107
    _check(HEAD25 + "' " + "z" * 70000 + "\nEND\n")
    _check(HEAD25 + "x VAR Byte\nx = " + "(" * 40000 + "1" + ")" * 40000 + "\n")
    _check(HEAD25 + "IF 1 THEN\n" * 20000)


def test_nul_bytes_and_tabs() -> None:
    _check(HEAD25 + "x VAR Byte\x00\nx\t=\t1\x00END")
    program = tokenize(HEAD25 + "x\tVAR\tByte\nx\t=\t1\n")
    assert program.var_counts == [0, 0, 1, 0]

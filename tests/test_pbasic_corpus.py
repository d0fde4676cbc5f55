"""The whole golden corpus: every program must give Parallax's exact output or exact error.

One test per corpus file. The expected values come from Parallax's tokenizer 1.30
(../shared/corpus/*.json); nothing here is computed by our own code.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stampgen.pbasic import PBasicError, tokenize

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CORPUS = SHARED / "corpus"
CASES = sorted(CORPUS.glob("*.json"))

pytestmark = pytest.mark.skipif(not CASES, reason=f"no golden corpus at {CORPUS}")


def _source(case: Path) -> str:
    return case.with_suffix(".bs2").read_bytes().decode("latin-1")


@pytest.mark.parametrize("case", CASES, ids=[c.stem for c in CASES])
def test_corpus_program(case: Path) -> None:
    expected = json.loads(case.read_text())
    source = _source(case)
    if expected["ok"]:
        program = tokenize(source)
        assert program.eeprom.hex() == expected["eeprom"]
        assert program.flags.hex() == expected["flags"]
        assert len(program.packets) == expected["packets"]
        assert program.packet_bytes.hex() == expected["packet_bytes"]
        assert program.var_counts == expected["var_counts"]
        assert program.debug == expected["debug"]
        assert program.module == expected["module"]
        assert program.language == expected["language"]
    else:
        with pytest.raises(PBasicError) as info:
            tokenize(source)
        err = info.value
        got = (err.code, err.message, err.line, err.column, err.start, err.length)
        want = (expected["code"], expected["message"], expected["line"], expected["col"],
                expected["start"], expected["length"])
        assert got == want


def test_corpus_is_complete() -> None:
    """Guard against a silently shrunken corpus (the brief: 541 of 803 programs compile)."""
    oks = sum(1 for c in CASES if json.loads(c.read_text())["ok"])
    assert len(CASES) >= 803 and oks >= 541


VECTORS = sorted((SHARED / "vectors").glob("*.json"))


@pytest.mark.parametrize("vector", VECTORS, ids=[v.stem for v in VECTORS])
def test_vector_sources_compile(vector: Path) -> None:
    """The VM's behaviour vectors all tokenize with Parallax's tokenizer, so they must with ours."""
    source = json.loads(vector.read_text())["source"]
    program = tokenize(source)
    assert len(program.eeprom) == 2048
    assert program.packets and program.packets[-1][0] == 0xFF  # program ends in block 127


OK_CASES = [c for c in CASES if json.loads(c.read_text())["ok"]]


@pytest.mark.parametrize("case", OK_CASES, ids=[c.stem for c in OK_CASES])
def test_corpus_program_with_crlf(case: Path) -> None:
    """CR and LF both end a line and ends in a row fold (tokens.md §5): CRLF, same image."""
    expected = json.loads(case.read_text())
    program = tokenize(_source(case).replace("\n", "\r\n"))
    assert program.eeprom.hex() == expected["eeprom"]
    assert program.packet_bytes.hex() == expected["packet_bytes"]

"""Programs on which stampgen once differed from Parallax's tokenizer 1.30 (issue 9 §5).

Each ``tests/pbasic130/NAME.bs2`` holds a program and ``NAME.json`` what tokenizer 1.30 made of
it, in the golden corpus format; its ``origin`` says where the program came from. The results
were recorded from the npm package pbasic-tokenizer (an emscripten build of 1.30, which gives
the whole golden corpus unchanged) with ``tools/difffuzz.py --record``; nothing here is
computed by our own code. The name's prefix is the class of the difference (F1-F6 in the issue,
``fuzz_`` for those the differential fuzzer found).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stampgen.pbasic import PBasicError, tokenize

CASES = sorted((Path(__file__).parent / "pbasic130").glob("*.json"))


def test_cases_are_there() -> None:
    assert len(CASES) >= 40


@pytest.mark.parametrize("case", CASES, ids=[c.stem for c in CASES])
def test_as_tokenizer_130(case: Path) -> None:
    expected = json.loads(case.read_text())
    source = case.with_suffix(".bs2").read_bytes().decode("latin-1")
    if expected["ok"]:
        program = tokenize(source)
        got = (program.eeprom.hex(), program.flags.hex(), len(program.packets),
               program.packet_bytes.hex(), program.var_counts, program.debug)
        want = (expected["eeprom"], expected["flags"], expected["packets"],
                expected["packet_bytes"], expected["var_counts"], expected["debug"])
        assert got == want
    else:
        with pytest.raises(PBasicError) as info:
            tokenize(source)
        err = info.value
        got = (err.code, err.message, err.line, err.column, err.start, err.length)
        want = (expected["code"], expected["message"], expected["line"], expected["col"],
                expected["start"], expected["length"])
        assert got == want

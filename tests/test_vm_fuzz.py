"""Corrupt images never crash the VM or the disassembler: only clear StampgenErrors come out.

Random bit flips in the program area of golden-corpus images (seeded, so reproducible) give
streams the tokenizer never writes; decoding must refuse them with a message naming the bit
address (issue 4: "a corrupt bit stream (the error names the bit address)"), and whatever still
decodes must run without an internal error.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from stampgen.errors import StampgenError
from stampgen.vm import Machine
from stampgen.vm.disasm import disassemble

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"


def _images() -> list[tuple[bytes, list[int]]]:
    out = []
    for path in sorted(CORPUS.glob("*.json")):
        doc = json.loads(path.read_text())
        if doc.get("ok"):
            flags = bytes.fromhex(doc["flags"])
            program = [i for i, f in enumerate(flags) if f & 3 == 3]
            out.append((bytes.fromhex(doc["eeprom"]), program))
    return out


@pytest.mark.parametrize("seed", [11, 12])
def test_bit_flips_give_clear_errors_or_run(seed: int) -> None:
    rng = random.Random(seed)
    images = _images()
    refused = 0
    for _ in range(150):
        image, program = rng.choice(images)
        b = bytearray(image)
        for _ in range(rng.randint(1, 3)):
            b[rng.choice(program)] ^= 1 << rng.randrange(8)
        try:
            disassemble(bytes(b))
        except StampgenError as exc:
            assert "bit address" in exc.message
            refused += 1
        try:
            m = Machine(bytes(b))
            m.feed_input(b"12 ab\r")
            m.close_input()
            m.run(until_us=50_000)
        except StampgenError as exc:
            assert "bit address" in exc.message
    assert refused > 10  # the flips do hit decodable structure

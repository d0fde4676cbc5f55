"""Every behaviour vector in ../shared/vectors gives exactly its expected DEBUG bytes.

The vectors are PBASIC programs with the DEBUG output a published Parallax source states
(vectors/README.md); they are tokenized with stampgen.pbasic and run on the virtual BS2.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stampgen.pbasic import tokenize
from stampgen.vm import StopReason, emulate

VECTORS = Path(__file__).resolve().parents[1].parent / "shared" / "vectors"
FILES = sorted(VECTORS.glob("*.json"))


def test_vectors_are_there() -> None:
    assert len(FILES) >= 60


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_vector_debug_output(path: Path) -> None:
    vec = json.loads(path.read_text())
    result = emulate(tokenize(vec["source"]).eeprom, max_time=60)
    # every vector ends with END (vectors/README.md), so the run must end, not time out
    assert result.reason is StopReason.END
    assert result.debug == vec["expected_debug"].encode("latin-1")

"""tools/difffuzz.py without its oracle: the generators and the result shapes it compares.

The oracle itself (npm pbasic-tokenizer) is not a CI dependency; what it found lives in
tests/pbasic130. These tests keep the tool runnable: its seeded generators are reproducible, our
tokenizer answers every program they make with a Program or a PBasicError (never a crash), and
the oracle's raw records are read as the corpus JSON reads them.
"""

from __future__ import annotations

import importlib.util
import random
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "difffuzz.py"


@pytest.fixture(scope="module")
def difffuzz():  # noqa: ANN201 - a module
    spec = importlib.util.spec_from_file_location("difffuzz", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["difffuzz"] = module
    spec.loader.exec_module(module)
    return module


def _programs(difffuzz, seed: int, count: int) -> list[str]:  # noqa: ANN001
    rng = random.Random(seed)
    corpus = difffuzz.corpus_sources()
    if not corpus:
        pytest.skip("no golden corpus beside the checkout")
    kinds = sorted(difffuzz.GENERATORS)
    return [difffuzz.GENERATORS[kinds[k % len(kinds)]](rng, corpus) for k in range(count)]


def test_generators_are_seeded(difffuzz) -> None:  # noqa: ANN001
    assert _programs(difffuzz, 7, 40) == _programs(difffuzz, 7, 40)
    assert _programs(difffuzz, 7, 40) != _programs(difffuzz, 8, 40)


def test_ours_never_crashes_on_generated_programs(difffuzz) -> None:  # noqa: ANN001
    results = [difffuzz.ours(src) for src in _programs(difffuzz, 11, 140)]
    crashes = [r["message"] for r in results if not r["ok"] and r["code"] == -1]
    assert crashes == []
    # the mix is not degenerate: both successes and several kinds of error occur
    assert any(r["ok"] for r in results)
    assert len({r["code"] for r in results if not r["ok"]}) >= 10


def test_oracle_records_read_as_the_corpus_does(difffuzz) -> None:  # noqa: ANN001
    base = {"ok": False, "start": 31, "length": 9}
    got = difffuzz.from_oracle(base | {"error": "199-a\rb"})
    assert (got["code"], got["message"]) == (199, "a\rb")
    assert difffuzz.from_oracle(base | {"error": "199-"})["message"] == ""  # #ERROR 0
    assert difffuzz.from_oracle({"crash": "boom"})["code"] == -2
    assert difffuzz.line_col("ab\ncd\r\nef", 7) == (3, 1)  # CRLF is one line end
    assert difffuzz.line_col("ab\ncd\r\nef", 4) == (2, 2)

"""The BS2-family golden corpus (../shared/corpus-family): BS2e, BS2sx, BS2p, BS2pe programs.

Every program must give Parallax tokenizer 1.30's exact output (image, flags, packets, var_counts,
debug flag, module, language) or its exact error (code, message, line, column, start, length).
The expected values come from that tokenizer (corpus-family/*.json); none from our own code.

The corpus is split into classes by file name (:func:`case_class`): the file kind (``rt``,
``unit``, ``mem``, ``res``, ``dir``, ``wrong``, ``fam``) and, for ``cmd``, the command
(``cmd_get``, ``cmd_i2cin``, ...). Every file of a class in :data:`CLAIMED` is a test of its own
and must pass; :func:`test_family_class_counts` reports the pass count of every class, fails if
a claimed class is below 100 % or a file falls in no known class, and fails too if an unclaimed
class reaches 100 % (so the claim is updated rather than left stale).

Every class is claimed: 1588/1588 (rt 764, cmd_* 438, wrong 113, res 85, fam 72, dir 46,
unit 40, mem 30). Before the family work every class but a few error cases failed: the tokenizer
refused every module but the BS2.
"""

from __future__ import annotations

import functools
import json
import re
from collections import Counter
from pathlib import Path

import pytest

from stampgen.pbasic import PBasicError, tokenize

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
FAMILY = SHARED / "corpus-family"
CASES = sorted(FAMILY.glob("*.json"))

pytestmark = pytest.mark.skipif(not CASES, reason=f"no family corpus at {FAMILY}")

KINDS = ("rt", "unit", "mem", "res", "dir", "wrong", "fam", "cmd")
COMMANDS = ("get", "put", "run", "store", "i2cin", "i2cout", "lcdcmd", "lcdin", "lcdout", "owin",
            "owout", "pollin", "pollout", "pollrun", "pollmode", "pollwait", "auxio", "mainio",
            "ioterm", "spstr")
#: the classes this tokenizer reproduces in full
CLAIMED = frozenset({"rt", "unit", "mem", "res", "dir", "wrong", "fam"}
                    | {f"cmd_{name}" for name in COMMANDS})

_NAME = re.compile(r"^(?:bs2|bs2e|bs2sx|bs2p|bs2pe|bs2px)_([a-z]+)_(?:([a-z0-9]+)_)?")


def case_class(stem: str) -> str:
    """The class of a corpus file from its name (README.md: ``<module>_<kind>_<rest>``)."""
    if stem.startswith("dir_"):
        return "dir"  # the dir_spell_* cases have no module prefix
    m = _NAME.match(stem)
    if m is None or m.group(1) not in KINDS:
        return "?"
    if m.group(1) == "cmd":
        return f"cmd_{m.group(2)}" if m.group(2) in COMMANDS else "dir"  # bs2px_dir_cmd_p
    return m.group(1)


def _source(case: Path) -> str:
    return case.with_suffix(".bs2").read_bytes().decode("latin-1")


@functools.cache
def mismatch(case: Path) -> str | None:
    """None if our tokenizer gives exactly the oracle's result for *case*, else what differs."""
    expected = json.loads(case.read_text())
    try:
        program = tokenize(_source(case))
    except PBasicError as err:
        got = (err.code, err.message, err.line, err.column, err.start, err.length)
        if not expected["ok"]:
            want = (expected["code"], expected["message"], expected["line"], expected["col"],
                    expected["start"], expected["length"])
            return None if got == want else f"error {got}, expected {want}"
        return f"error {got}, expected a program"
    if not expected["ok"]:
        return f"a program, expected error {expected['code']} at line {expected['line']}"
    got = {"eeprom": program.eeprom.hex(), "flags": program.flags.hex(),
           "packets": len(program.packets), "packet_bytes": program.packet_bytes.hex(),
           "var_counts": program.var_counts, "debug": program.debug, "module": program.module,
           "language": program.language}
    wrong = [key for key, value in got.items() if expected[key] != value]
    return f"differs in {', '.join(wrong)}" if wrong else None


CLAIMED_CASES = [c for c in CASES if case_class(c.stem) in CLAIMED]


@pytest.mark.parametrize("case", CLAIMED_CASES, ids=[c.stem for c in CLAIMED_CASES])
def test_family_program(case: Path) -> None:
    assert mismatch(case) is None


def test_family_class_counts() -> None:
    """Per-class pass counts over the whole corpus; claimed classes must be complete."""
    total: Counter[str] = Counter()
    passed: Counter[str] = Counter()
    for case in CASES:
        cls = case_class(case.stem)
        total[cls] += 1
        passed[cls] += mismatch(case) is None
    report = ", ".join(f"{cls} {passed[cls]}/{total[cls]}" for cls in sorted(total))
    print("family corpus:", report)
    assert "?" not in total, report
    short = [cls for cls in CLAIMED if passed[cls] < total[cls] or not total[cls]]
    assert not short, f"claimed but incomplete: {short}; {report}"
    stale = [cls for cls in total if cls not in CLAIMED and passed[cls] == total[cls]]
    assert not stale, f"complete but not claimed (add to CLAIMED): {stale}; {report}"


def test_family_corpus_is_complete() -> None:
    """Guard against a silently shrunken corpus (README.md: 1,588 programs)."""
    assert len(CASES) >= 1588
    assert {case_class(c.stem) for c in CASES} >= {"rt", "unit", "mem", "cmd_get", "cmd_spstr"}

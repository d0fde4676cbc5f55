"""Every compiling program of the golden corpus decodes completely and runs without a VM error.

The images are the reference tokenizer's own output (../shared/corpus/*.json), so this checks the
decoder against the real format, independently of stampgen's tokenizer.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stampgen.pbasic import opcodes as oc
from stampgen.vm import Machine, StopReason
from stampgen.vm.decode import Stream, decode_at, header, reachable

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"


def _images() -> list[tuple[str, bytes, bytes]]:
    out = []
    for path in sorted(CORPUS.glob("*.json")):
        doc = json.loads(path.read_text())
        if doc.get("ok"):
            out.append((path.stem, bytes.fromhex(doc["eeprom"]), bytes.fromhex(doc["flags"])))
    return out


ENTRIES = _images()
IMAGES = [(name, image) for name, image, _ in ENTRIES]


def test_corpus_has_compiling_programs() -> None:
    assert len(IMAGES) > 500


def test_every_reachable_instruction_decodes() -> None:
    opcodes_seen: set[int] = set()
    for name, image, flags in ENTRIES:
        code = reachable(image)  # raises DecodeError naming the bit address on failure
        assert code, name
        # A linear sweep from the start must walk through the whole program area (the bytes the
        # tokenizer flagged as program, tokens.md §1.5) instruction by instruction, ending with the
        # final END it always appends (§1.4), and meet every reachable instruction on the way.
        program_bytes = sum(1 for f in flags if f & 3 == 3)
        end_bit = program_bytes * 8
        stream = Stream(image)
        addr, _slots = header(stream)
        swept = set()
        last = None
        while addr <= end_bit - 7:
            last = decode_at(stream, addr)
            swept.add(addr)
            addr = last.end
        assert last is not None and last.op == oc.OP_END, name
        assert end_bit - 8 < addr <= end_bit, name  # only the padding of the last byte is left
        assert set(code) <= swept, name
        opcodes_seen.update(ins.op for ins in code.values())
    # the corpus exercises (nearly) every BS2 instruction, so the decoder met them all
    assert len(opcodes_seen) >= 38


def test_every_program_runs_one_virtual_second() -> None:
    reasons = set()
    for name, image in IMAGES:
        m = Machine(image)
        m.close_input()  # no DEBUGIN input will come
        reason = m.run(until_us=1_000_000)
        reasons.add(reason)
        if reason is StopReason.TIME:
            assert m.time_us >= 1_000_000, name
    assert StopReason.END in reasons and StopReason.TIME in reasons


@pytest.mark.parametrize("name", ["boebot_forward", "boebot_maneuvers", "boebot_ir_roam"])
def test_boebot_programs_drive_the_servo_pins(name: str) -> None:
    image = dict(IMAGES)[name]
    pulses: list[tuple[float, int, float]] = []

    from stampgen.vm import Device

    class Probe(Device):
        def pulse(self, t_us: float, pin: int, width_us: float) -> None:
            pulses.append((t_us, pin, width_us))

    m = Machine(image)
    m.attach(Probe())
    m.run(until_us=4_000_000)
    pins = {p for _, p, _ in pulses}
    assert {12, 13} <= pins
    # servo pulses are 1.3 .. 1.7 ms (PULSOUT 650 .. 850 in 2 µs units)
    assert all(1300 <= w <= 1700 for _, p, w in pulses if p in (12, 13))

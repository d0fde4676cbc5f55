"""The instruction table (stampgen.vm.instructions) is the one place an opcode's facts live:
the decoder, the timing model, the block compiler and the disassembler all follow it, and a
variant's table is the BS2's copied and overridden without touching the BS2's."""

from __future__ import annotations

import pytest

from stampgen.pbasic import opcodes as oc
from stampgen.pbasic import tokenize
from stampgen.vm.codegen import BlockCompiler
from stampgen.vm.decode import KNOWN_OPCODES, DecodeError, Stream, decode_at, header, reachable
from stampgen.vm.disasm import describe
from stampgen.vm.instructions import BS2, InstructionSet, plain_text
from stampgen.vm.timing import BASE_US, ITEM_US, instruction_cost, table_cost

IMAGE = tokenize("' {$STAMP BS2}\n' {$PBASIC 2.5}\nHIGH 5\nPAUSE 20\nEND\n").eeprom


def _first(image: bytes, table: InstructionSet = BS2):
    stream = Stream(image)
    start, _ = header(stream)
    return stream, start, decode_at(stream, start, table)


def test_every_bs2_opcode_has_one_complete_entry() -> None:
    # tokens.md §3, BS2 column: 0x00-0x1A and 0x20-0x2B
    assert set(BS2) == set(range(0x1B)) | set(range(0x20, 0x2C)) == KNOWN_OPCODES
    for op, spec in BS2.items():
        assert spec.op == op and spec.name == oc.OPCODE_NAMES[op] and spec.arity
        assert BASE_US[op] == spec.base_us
    with pytest.raises(ValueError, match="defined twice"):
        BS2.define(oc.OP_END, arity=(0,))(lambda c, ins, args, lines: None)


def test_the_published_timings_are_the_table_costs() -> None:
    # semantics.md §6.1: HIGH 1 140 µs (100 + 1 item), READ 0, x 550 µs (470 + 2 items)
    assert instruction_cost(oc.OP_HIGH, 1) == 140 and instruction_cost(oc.OP_READ, 2) == 550


def test_a_copied_table_overrides_without_changing_the_bs2() -> None:
    variant = BS2.copy("BS2x")
    variant.override(oc.OP_HIGH, base_us=60, text=plain_text, name="HI")
    variant.remove(oc.OP_PAUSE)
    assert BS2[oc.OP_HIGH].base_us == 100 and oc.OP_PAUSE in BS2
    assert table_cost(variant, oc.OP_HIGH, 1) == 60 + ITEM_US
    stream, start, ins = _first(IMAGE, variant)
    assert describe(ins, variant) == "HI       5" and describe(ins) == "HIGH     5"
    # the block compiler reads the costs from its table: HIGH's 100 + 40 becomes 60 + 40
    # (then PAUSE is not in the variant: the block ends before it, as before undecodable code)
    env: dict = {}
    bs2_block = BlockCompiler(env).compile_block(stream, start, [])
    var_block = BlockCompiler(env, variant).compile_block(stream, start, [])
    assert "PINOP(t, 5, 'HIGH')" in bs2_block.source and bs2_block.count == 3
    assert var_block.count == 1 and "return " in var_block.source
    with pytest.raises(DecodeError, match="is not a BS2x instruction"):
        decode_at(stream, ins.end, variant)


def test_a_new_instruction_is_one_entry() -> None:
    variant = BS2.copy("BS2y")
    variant.remove(oc.OP_HIGH)

    @variant.define(oc.OP_HIGH, arity=(1,), base_us=7)
    def _emit(c, ins, args, lines):  # noqa: ANN001, ANN202 - the emitter protocol
        lines.append(f"PINOP(t, {args[-1]}, 'LOW')")  # a HIGH that drives low
        return None

    stream, start, ins = _first(IMAGE, variant)
    source = BlockCompiler({}, variant).compile_block(stream, start, []).source
    assert "PINOP(t, 5, 'LOW')" in source
    assert "t += 47" in source  # 7 + one item's 40 µs, before the PINOP that observes t


def test_reachable_follows_the_table_targets_and_fall_through() -> None:
    src = "' {$STAMP BS2}\n' {$PBASIC 2.5}\nx VAR Byte\nA:\nx = x + 1\nIF x < 3 THEN A\nEND\n"
    code = reachable(tokenize(src).eeprom)
    ops = sorted((a, ins.op) for a, ins in code.items())
    assert [op for _, op in ops] == [oc.OP_DONE, oc.OP_IF, oc.OP_END]
    assert code[ops[1][0]].targets() == [ops[0][0]]  # IF jumps back to A

"""The Machine API: RAM aliasing, pins, devices, input streaming, EEPROM, stop reasons, errors."""

from __future__ import annotations

import pytest

from stampgen.errors import StampgenError
from stampgen.pbasic import tokenize
from stampgen.vm import Device, Machine, StopReason, VMError, emulate

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"


def machine(body: str) -> Machine:
    return Machine(tokenize(HEAD + body).eeprom)


def test_ram_aliasing_words_bytes_nibs_bits() -> None:
    m = machine("W0 = $1234\nB2 = $AB\nW2.NIB3 = 7\nW3.BIT0 = 1\nB7 = B0 + 1\nEND\n")
    assert m.run() is StopReason.END
    ram = m.ram
    # W0 is word 3 = RAM bytes 6 (low, B0) and 7 (high, B1)
    assert ram[6:8] == bytes([0x34, 0x12])
    assert m.words[3] == 0x1234
    # B2 is the low byte of W1 (RAM byte 8); W2.NIB3 the top nibble of RAM byte 11
    assert ram[8] == 0xAB
    assert ram[11] >> 4 == 7
    assert ram[12] & 1 == 1
    assert ram[13] == 0x35  # B7 = B0 + 1 = $34 + 1
    assert len(ram) == 32


def test_ram_is_cleared_at_start_and_pins_are_inputs() -> None:
    m = machine("END\n")
    assert m.ram[2:] == bytes(30)
    assert m.pins.dirs == 0 and m.pins.outs == 0


def test_pins_and_level_events() -> None:
    events: list[tuple] = []

    class Probe(Device):
        def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
            events.append((pin, value, output))

    m = machine("HIGH 3\nLOW 4\nTOGGLE 3\nINPUT 4\nOUTS = %1000000\nDIR6 = 1\nEND\n")
    m.attach(Probe())
    m.run()
    assert events == [(3, 1, True), (4, 0, True), (3, 0, True), (4, 0, False), (6, 1, True)]
    assert m.pins.is_output(3) and not m.pins.is_output(4)
    assert m.pins.level(6) == 1 and m.pins.level(4) is None


def test_inputs_are_sampled_from_devices_at_the_time_of_the_read() -> None:
    class Switch(Device):
        def sample(self, t_us: float, pin: int) -> int | None:
            return int(t_us >= 50_000) if pin == 7 else None

    m = machine("x VAR Bit\ny VAR Bit\nx = IN7\nPAUSE 100\ny = IN7\n"
                "DEBUG BIN x, BIN y, BIN IN8\nEND\n")
    m.attach(Switch())
    m.run()
    assert m.debug_output == b"010"  # undriven inputs read 0


def test_output_pins_read_their_own_latch() -> None:
    m = machine("HIGH 2\nDEBUG BIN IN2, BIN INS.BIT2\nEND\n")
    m.run()
    assert m.debug_output == b"11"


def test_debug_bytes_reach_devices_live() -> None:
    seen: list[tuple[int, int, int]] = []

    class Term(Device):
        def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
            seen.append((pin, byte, baud))

    m = machine('DEBUG "Hi", CR\nSEROUT 16, 84, ["!"]\nEND\n')
    m.attach(Term())
    m.run()
    assert seen == [(16, 72, 9600), (16, 105, 9600), (16, 13, 9600), (16, 33, 9600)]


def test_debugin_input_can_be_fed_incrementally() -> None:
    m = machine("x VAR Word\nDO\n DEBUGIN DEC x\n DEBUG DEC x * 2, CR\nLOOP\n")
    assert m.run(until_us=1e6) is StopReason.INPUT
    assert m.debug_output == b""
    m.feed_input(b"2")
    assert m.run(until_us=2e6) is StopReason.INPUT  # a number needs its end character
    m.feed_input(b"1\r30")
    assert m.run(until_us=3e6) is StopReason.INPUT
    assert m.debug_output == b"42\r"
    m.feed_input(b" ")
    m.run(until_us=4e6)
    assert m.debug_output == b"42\r60\r"
    assert m.pending_input == 0


def test_waiting_for_input_lets_virtual_time_pass() -> None:
    m = machine("x VAR Byte\nDEBUGIN x\nDEBUG x\nEND\n")
    assert m.run(until_us=500_000) is StopReason.INPUT
    assert m.time_us == 500_000
    m.feed_input("A", t_us=700_000)
    assert m.run(until_us=1e6) is StopReason.END
    assert m.debug_output == b"A"
    assert m.time_us > 700_000


def test_emulate_with_closed_input_stops_when_input_runs_out() -> None:
    src = HEAD + "x VAR Byte\nDO\n DEBUGIN x\n DEBUG x + 1\nLOOP\n"
    r = emulate(src, max_time=5, input=b"ABC")
    assert r.debug == b"BCD"
    assert r.reason is StopReason.INPUT


def test_serin_timeout_jumps_to_its_label_when_no_input_comes() -> None:
    src = HEAD + ("x VAR Byte\nSERIN 16, 84, 250, NoData, [x]\nDEBUG \"got\"\nEND\n"
                  "NoData:\nDEBUG \"timeout\"\nEND\n")
    r = emulate(src, max_time=5)
    assert r.debug == b"timeout"
    assert 250_000 <= r.time_us < 260_000
    assert emulate(src, max_time=5, input="x").debug == b"got"


def test_serin_timeout_runs_on_across_runs_while_waiting() -> None:
    # streaming use (a virtual Stamp on a serial port): the program waits, the host calls run()
    # in small steps; the 500 ms timeout counts from the first attempt, not from each retry
    m = machine('x VAR Byte\nSERIN 16, 84, 500, Late, [x]\nDEBUG "got"\nEND\n'
                'Late: DEBUG "late"\nEND\n')
    for until in (100_000, 200_000, 300_000, 400_000):
        assert m.run(until_us=until) is StopReason.INPUT
        assert m.time_us == until
    assert m.run(until_us=900_000) is StopReason.END
    assert m.debug_output == b"late"
    assert 500_000 <= m.time_us < 510_000 + 20_000


def test_serin_formatters() -> None:
    src = HEAD + ("a VAR Word\nb VAR Word\ns VAR Byte(4)\n"
                  "DEBUGIN WAIT(\"GO\"), SKIP 1, HEX a, SDEC b, STR s\\4\\\";\"\n"
                  "DEBUG DEC a, \",\", SDEC b, \",\", STR s\\4\nEND\n")
    r = emulate(src, input=b"xxGO!ff -12 ab;")
    assert r.debug == b"255,-12,ab\x00\x00"


def test_end_and_stop_reasons() -> None:
    assert emulate(HEAD + "STOP\n").reason is StopReason.STOP
    assert emulate(HEAD + "DEBUG \"x\"\n").reason is StopReason.END  # the appended END


def test_runaway_program_is_stopped_by_the_time_limit() -> None:
    r = emulate(HEAD + "x VAR Word\nDO\n x = x + 1\nLOOP\n", max_time=0.5)
    assert r.reason is StopReason.TIME
    assert r.time_us >= 500_000
    assert r.statements > 500
    # the same figures as `emulate --stats`
    assert r.stats["statements"] == r.statements and r.stats["reason"] == "time"
    assert r.stats["virtual_s"] == round(r.time_us / 1e6, 6)


def test_run_after_end_does_nothing() -> None:
    m = machine("DEBUG \"a\"\nEND\n")
    assert m.run() is StopReason.END
    t = m.time_us
    assert m.run(until_us=10e6) is StopReason.END
    assert m.time_us == t and m.debug_output == b"a"


def test_write_changes_the_eeprom_and_counts_writes() -> None:
    m = machine("x VAR Byte\nFOR x = 1 TO 3\n WRITE 10, x * 7\nNEXT\n"
                "READ 10, x\nDEBUG DEC x\nEND\n")
    m.run()
    assert m.eeprom[10] == 21 and m.eeprom_writes[10] == 3
    assert m.debug_output == b"21"


def _program(value: int, loc: int, byte: int) -> str:
    """A program that copies DATA byte 0 over EEPROM byte `loc`, then prints a constant."""
    return HEAD + (f"DATA {byte}\nx VAR Byte\nREAD 0, x\nWRITE {loc}, x\n"
                   f"DEBUG DEC {value}\nEND\n")


def test_write_into_the_program_takes_effect() -> None:
    # Self-modifying code: find the one program byte where `DEBUG DEC 9` and `DEBUG DEC 10`
    # differ (constants of the same width: 4 payload bits each), then let the first program
    # WRITE the second one's byte there before the DEBUG runs. DATA sits at the low end and
    # WRITE's constants are the same in both, so nothing else moves (tokens.md §1.1, §2.2).
    for a, b in [(9, 10), (9, 11), (12, 13), (12, 14), (13, 14)]:
        img_a = tokenize(_program(a, 2000, 200)).eeprom
        img_b = tokenize(_program(b, 2000, 200)).eeprom
        diff = [i for i in range(2048) if img_a[i] != img_b[i]]
        if len(diff) == 1:
            break
    else:  # pragma: no cover - the encodings above always differ in one byte for some pair
        pytest.fail("no single-byte difference found")
    (loc,) = diff
    assert loc >= 1024  # 11-bit location constant, the same width as the placeholder 2000
    plain = emulate(_program(a, loc, img_a[loc]))  # writes the byte it already holds
    assert plain.debug == str(a).encode()
    for _ in range(2):  # the second run reuses the compiled code cached for this image
        patched = emulate(_program(a, loc, img_b[loc]))
        assert patched.machine.eeprom[loc] == img_b[loc]
        assert patched.debug == str(b).encode()  # the recompiled code prints the new constant
    # and the original image, run afterwards, still has its own code
    assert emulate(img_a).debug == str(a).encode()  # writes 200 at 2000, below its code


def test_image_size_is_checked() -> None:
    with pytest.raises(StampgenError, match="2048 bytes, this one has 100"):
        Machine(bytes(100))


def test_corrupt_stream_names_the_bit_address() -> None:
    image = bytearray(tokenize(HEAD + "DEBUG \"x\"\nEND\n").eeprom)
    # start address 14, then '0' + opcode 0x3F (reserved): bits 14..20 = 0111111
    bits = "".join(format(image[a], "08b") for a in (2047, 2046, 2045))
    bits = bits[:14] + "0111111" + bits[21:]
    for k, a in enumerate((2047, 2046, 2045)):
        image[a] = int(bits[8 * k : 8 * k + 8], 2)
    m = Machine(bytes(image))
    with pytest.raises(VMError, match="bit address 14: opcode 0x3f"):
        m.run()


def test_top_level_api_as_the_issue_names_it() -> None:
    # issue 4: `stampgen.emulate(source_or_image, max_time=..., input=b"") -> result`
    import stampgen
    import stampgen.vm

    src = HEAD + "x VAR Byte\nDEBUGIN DEC x\nDEBUG DEC x + 1\n"
    r = stampgen.emulate(src, max_time=1.0, input=b"41\r")
    assert r.debug == b"42" and r.reason is StopReason.END
    assert stampgen.emulate(tokenize(src).eeprom, input="9 ").debug == b"10"  # an image, str input
    assert stampgen.Machine is stampgen.vm.Machine

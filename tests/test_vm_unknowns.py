"""The behaviours no source fixes, as chosen and documented in the `stampgen.vm` docstring.

One test per numbered choice there; a change of choice must change the docstring too.
"""

from __future__ import annotations

import math

from stampgen.pbasic import tokenize
from stampgen.vm import Device, Machine, StopReason, emulate
from stampgen.vm.ops import random_next

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\nw VAR Word\nb VAR Byte\n"


def run(body: str, **kw) -> bytes:
    return emulate(tokenize(HEAD + body + "\nEND\n").eeprom, **kw).debug


def test_1_division_by_zero() -> None:
    assert run("b = 0\nDEBUG DEC 7 / b, \" \", DEC 7 // b") == b"65535 7"


def test_2_sin_table_rounding_and_low_8_bits() -> None:
    # round(127·sin(2π·1/256)) = round(3.116) = 3; round(127·sin(135°)) = round(89.80) = 90
    assert run("DEBUG SDEC SIN 1, \" \", SDEC SIN 96, \" \", SDEC COS 128, \" \", SDEC SIN 320") \
        == b"3 90 -127 127"  # SIN 320 uses 320 & 255 = 64


def test_3_atn_and_hyp() -> None:
    # atan2(100, 100) = 45° = 32 brads; atan2(100, -100) = 135° = 96 brads; 3-4-5 triangle
    assert run("DEBUG DEC 100 ATN 100, \" \", DEC -100 ATN 100, \" \", DEC 3 HYP 4, \" \", "
               "DEC -3 HYP 4") == b"32 96 5 5"
    assert math.isclose(math.atan2(100, -100) * 128 / math.pi, 96)


def test_4_operator_arguments_out_of_range() -> None:
    assert run("b = 16\nDEBUG DEC 1 << b, \" \", DEC $8000 >> b, \" \", DEC DCD b, \" \", "
               "DEC 12345 DIG 5, \" \", DEC 5 REV 0, \" \", DEC ABS $8000, \" \", DEC NCD 0") \
        == b"0 0 1 0 0 32768 0"


def test_5_comparisons_are_all_ones() -> None:
    # with true = $FFFF, ($FFFF & 4) = 4 is true; with true = 1, (1 & 4) = 0 would be false
    assert run('IF 3 > 2 AND 4 THEN\n DEBUG "Y"\nELSE\n DEBUG "N"\nENDIF') == b"Y"


def test_6_gosub_deeper_than_4_forgets_the_way_back() -> None:
    src = ('GOSUB SubA\nDEBUG "0"\nEND\nSubA: GOSUB SubB\nDEBUG "1"\nRETURN\n'
           'SubB: GOSUB SubC\nDEBUG "2"\nRETURN\nSubC: GOSUB SubD\nDEBUG "3"\nRETURN\n'
           'SubD: GOSUB SubE\nDEBUG "4"\nRETURN\nSubE: DEBUG "5"\nRETURN')
    got = run(src, max_time=0.3)
    # the 5th GOSUB overwrote the 1st entry: after "54321" the outermost RETURN goes back
    # into D, and the program circles for ever without reaching "0"
    assert got.startswith(b"543214321432")
    assert b"0" not in got


def test_6_return_without_gosub_restarts_keeping_ram() -> None:
    assert run('b = b + 1\nDEBUG DEC b\nIF b = 3 THEN Done\nRETURN\nDone:') == b"123"


def test_6_four_nested_gosubs_return_normally() -> None:
    src = ('GOSUB SubA\nDEBUG "0"\nEND\nSubA: GOSUB SubB\nDEBUG "1"\nRETURN\n'
           'SubB: GOSUB SubC\nDEBUG "2"\nRETURN\nSubC: GOSUB SubD\nDEBUG "3"\nRETURN\n'
           'SubD: DEBUG "4"\nRETURN')
    assert run(src) == b"43210"


def test_7_random_is_a_full_65535_cycle_with_0_an_ordinary_seed() -> None:
    assert run("w = 0\nRANDOM w\nDEBUG DEC w") == str(random_next(0)).encode()
    assert random_next(0) != 0 and random_next(0xFFFF) == 0xFFFF
    seen = {0}
    v = random_next(0)
    while v != 0:
        assert v not in seen
        seen.add(v)
        v = random_next(v)
    assert len(seen) == 65535  # every value but $FFFF, in one cycle


def test_8_button_workspace() -> None:
    class Pressed(Device):
        def sample(self, t_us: float, pin: int) -> int | None:
            return 0 if pin == 3 else None  # active low, held down the whole time

    def passes(delay: int, rate: int) -> bytes:
        src = (HEAD + "ws VAR Byte\nn VAR Byte\nFOR n = 1 TO 9\n"
               f" BUTTON 3, 0, {delay}, {rate}, ws, 1, Hit\n DEBUG \"-\"\n GOTO Nx\n"
               "Hit: DEBUG \"X\"\nNx:\nNEXT\nEND\n")
        return emulate(tokenize(src).eeprom, devices=[Pressed()]).debug

    assert passes(0, 1) == b"XXXXXXXXX"  # no debounce, no auto-repeat: every pass
    assert passes(255, 1) == b"X--------"  # debounce, no auto-repeat: once per press
    assert passes(3, 2) == b"X--X-X-X-"  # after the press, delay 3 passes, then every 2


def test_9_indexes_wrap_in_ram_and_ins_is_read_only() -> None:
    # B0 is byte 6: B0(32) is byte 38, which wraps to byte 6
    assert run("B0(32) = 7\nDEBUG DEC B0") == b"7"
    assert run("INS = $FFFF\nDEBUG DEC INS") == b"0"  # no device drives the inputs


def test_10_debug_sends_low_byte_and_no_sign_space() -> None:
    assert run("w = 321\nDEBUG w, SDEC 5") == b"A5"


def test_11_eeprom_locations_wrap_at_2048() -> None:
    assert run("DATA @5, 99\nREAD 2048 + 5, b\nDEBUG DEC b") == b"99"
    m = emulate(tokenize(HEAD + "WRITE 2049, 42\nEND\n").eeprom).machine
    assert m.eeprom[1] == 42 and m.eeprom_writes[1] == 1


def test_12_step_0_loops_for_ever() -> None:
    r = emulate(tokenize(HEAD + "FOR b = 1 TO 5 STEP 0\nNEXT\nDEBUG \"done\"\nEND\n").eeprom,
                max_time=0.5)
    assert r.reason is StopReason.TIME and r.debug == b""


def test_13_input_is_not_echoed_and_partial_input_changes_nothing() -> None:
    assert run("DEBUGIN b", input=b"A") == b""
    m = Machine(tokenize(HEAD + "DEBUGIN b, w\nEND\n").eeprom)
    m.feed_input(b"Z")
    assert m.run(until_us=1e6) is StopReason.INPUT
    assert m.ram[8] == 0  # b (the first byte variable) not stored: the statement is retried
    m.feed_input(b"\x01\x02")  # wait: w is a word stored from one byte (plain item)
    assert m.run(until_us=2e6) is StopReason.END
    assert m.ram[8] == ord("Z")


def test_14_watchdog_glitch_inside_nap_and_not_after_end() -> None:
    levels: list[tuple[float, int, bool]] = []

    class Probe(Device):
        def level(self, t_us: float, pin: int, value: int, output: bool) -> None:
            levels.append((t_us, value, output))

    m = Machine(tokenize(HEAD + "HIGH 0\nNAP 0\nEND\n").eeprom)
    m.attach(Probe())
    assert m.run(until_us=10e6) is StopReason.END
    t_high = levels[0][0]
    # NAP 0 is 18 ms, all of it the glitch: P0 floats from the NAP's start to its end
    # (HIGH's action comes after its 140 µs fetch, NAP's after its 240 µs fetch)
    assert levels == [(t_high, 1, True), (t_high + 240, 1, False), (t_high + 18_240, 1, True)]
    t_end = m.time_us
    assert m.run(until_us=20e6) is StopReason.END and m.time_us == t_end  # END stops the clock
    assert len(levels) == 3


def test_15_writing_over_the_program_crashes_it_cleanly() -> None:
    # WRITE 2046 overwrites the first instruction (bits 14.. are in bytes 2046/2045); when the
    # loop comes back to it the bits no longer parse: the VM halts with CRASH, no exception
    m = Machine(tokenize(HEAD + "DO\n WRITE 2046, 255\n WRITE 2045, 255\nLOOP\n").eeprom)
    assert m.run(until_us=1e6) is StopReason.CRASH
    assert m.crash_message is not None and "bit address 14" in m.crash_message
    assert m.statements == 3  # WRITE, WRITE, GOTO
    assert m.run(until_us=2e6) is StopReason.CRASH  # and it stays halted


def test_16_an_input_is_sampled_at_the_end_of_its_statements_fetch() -> None:
    times: list[float] = []

    class Probe(Device):
        def sample(self, t_us: float, pin: int) -> int | None:
            times.append(t_us)
            return 1

    # `b = IN9` is a LET of one pin read and one store: 100 µs + 2 items x 40 µs = 180 µs
    r = emulate(tokenize(HEAD + "b = IN9\nDEBUG DEC b\nEND\n").eeprom, devices=[Probe()])
    assert r.debug == b"1" and times == [180]

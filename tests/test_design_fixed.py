"""Fixed point (*/ 8.8, ** 0.16, brads), eq. (3) timing and the firmware's lookup tables."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from stampgen import cli_errors
from stampgen.design import fixedpoint as fp
from stampgen.design import tables, timing
from stampgen.design.errors import DesignValueError
from stampgen.design.robot import DEFAULT_ROBOT

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


# ---- the BS2's multiply operators (values from the BASIC Stamp manual 2.2, p.111-112) ---------

def test_bs2_operators_match_the_manual() -> None:
    assert fp.bs2_star_slash(100, 0x0180) == 150  # "100 */ $0180 = 150"
    assert fp.bs2_star_star(0xFDE8, 0xFDE8) == 0xFBD4  # "$FDE8 ** $FDE8 = $FBD4"
    assert fp.bs2_star_star(1000, 47554) == 725  # "x ** 47554 = x * 0.72562"
    assert fp.to_q8_8(math.pi) == 0x0324  # "pi ~ $0324"


def test_q8_8_and_q0_16_round_trips_and_error_bounds() -> None:
    rng = np.random.default_rng(1)
    for m in rng.uniform(0, 255.99, 500):
        assert abs(fp.to_q8_8(m) / 256 - m) <= 0.5 / 256 + 1e-12
    for m in rng.uniform(0, 0.9999, 500):
        assert abs(fp.to_q0_16(m) / 65536 - m) <= 0.5 / 65536 + 1e-15
    for k in (0, 1, 255, 256, 65535):  # integers come back exactly
        assert fp.to_q8_8(k / 256) == k and fp.to_q0_16(k / 65536) == k
    with pytest.raises(ValueError):
        fp.to_q8_8(256.0)
    with pytest.raises(ValueError):
        fp.to_q0_16(1.0)


def test_fixed_multiplier_picks_the_finer_form_and_reports_its_error() -> None:
    small = fp.fixed_multiplier("Kv", "test", 0.125)
    assert (small.op, small.constant, small.error) == ("**", 8192, 0.0)  # 0.125 * 65536
    big = fp.fixed_multiplier("Ka", "test", 5.20326)
    assert (big.op, big.constant) == ("*/", 1332)  # round(5.20326 * 256) = round(1332.03)
    assert big.represented == 1332 / 256
    assert big.error == pytest.approx(1332 / 256 - 5.20326)
    assert big.rel_error == pytest.approx(abs(1332 / 256 - 5.20326) / 5.20326)
    # what the BS2 computes with it: 100 */ 1332 = 100 * 1332 >> 8 = 520
    assert big.apply(100) == 520
    for value in (0.0001, 0.01, 0.3, 0.99, 1.0, 7.7, 255.9):
        g = fp.fixed_multiplier("K", "test", value)
        assert g.rel_error <= fp.MAX_REL_ERROR


def test_small_star_star_constants_are_scaled_up_then_shifted_back() -> None:
    # Kb for k1 = 0.5: 0.5 * 5.3 / 0.25 / 127^2 = 6.5720e-4; plain ** would be 43 (1.2 % off);
    # scaled until K has 13 bits: 2^7 * 6.5720e-4 * 65536 = 5513.4 -> 5513, shift 7
    g = fp.fixed_multiplier("Kb", "test", 0.5 * 5.3 / 0.25 / 127**2)
    assert (g.op, g.shift, g.constant) == ("**", 7, 5513)
    assert g.pbasic == "** Kb >> 7"
    assert g.rel_error < 2e-4
    # what the BS2 computes: 16129 ** 5513 >> 7 = (16129 * 5513 >> 16) >> 7 = 1356 >> 7 = 10
    assert g.apply(16129) == 10 == int(16129 * g.value)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -1.0, 0.0, 1e-6, 2100.0])
def test_unrepresentable_multipliers_are_refused_with_the_range(value: float) -> None:
    with pytest.raises(DesignValueError) as info:
        fp.fixed_multiplier("Kv", "test", value * 0.125, param="k1", per_param=0.125)
    msg = info.value.message
    assert msg.startswith("k1 = ") and "holds k1 from" in msg and info.value.name == "k1"
    assert cli_errors.message(info.value).startswith("--k1 = ")  # the CLI names the option
    assert "holds --k1 from" in cli_errors.message(info.value)
    # smallest: 0.5/0.01/65536/2^8 (K scaled up by 8 bits) / 0.125 = 2.384e-05;
    # largest: 65535/256 / 0.125 = 2048
    assert "2.384e-05 to 2048" in msg


def test_brads() -> None:
    assert fp.to_brads(math.pi / 2) == 64  # SIN 64 = 127 in the manual: a quarter turn
    assert fp.to_brads(-math.pi / 2) == 192
    assert fp.to_brads(math.radians(44.96)) == 32  # eq. (5)'s beta with f_r 100, d 5
    assert fp.from_brads(192) == pytest.approx(-math.pi / 2)
    for a in np.linspace(-math.pi, math.pi - 0.01, 101):
        diff = (fp.from_brads(fp.to_brads(a)) - a + math.pi) % (2 * math.pi) - math.pi
        assert abs(diff) <= math.pi / 256 + 1e-12  # half a brad, on the circle


# ---- eq. (3) with the book's numbers (RBB p.83, p.135-136, p.160) ------------------------------

def test_eq3_textbook_loop() -> None:
    period = timing.loop_period_ms(850, 650, 1.6, 20)  # 1.7 + 1.3 + 1.6 + 20
    assert period == pytest.approx(24.6)
    assert timing.pulses_per_second(period) == pytest.approx(40.65, abs=0.005)
    assert timing.pulses_for_distance(51, 23, period) == 90  # 51/23/0.0246 = 90.1
    assert timing.pulses_for_distance(20, 9, period) == 90  # 20 in at 9 in/s: 90.3
    assert timing.pulses_for_distance(36, 11, period) == 133  # 36 in at 11 in/s: 133.0
    # spinning: 650/650 -> 24.2 ms, 850/850 -> 25.0 ms (robot.md 1.4)
    assert timing.loop_period_ms(650, 650, 1.6, 20) == pytest.approx(24.2)
    assert timing.loop_period_ms(850, 850, 1.6, 20) == pytest.approx(25.0)
    # turning: 90 degrees at 2.66 rad/s takes 0.59 s = 24 loops (RBB's 90-degree turn)
    assert timing.pulses_for_angle(math.pi / 2, 2.66, period) == 24


def test_statement_model_reproduces_the_book_overhead() -> None:
    # RBB's FOR / PULSOUT 13,850 / PULSOUT 12,650 / PAUSE 20 / NEXT: "code overhead 1.6 ms"
    # = PULSOUT 0.3 + PULSOUT 0.3 + PAUSE 0.3 + NEXT 0.7 (semantics.md 6.2)
    source = (SHARED / "corpus" / "boebot_forward.bs2").read_text()
    t = timing.loop_timing(source, label=None)[False]
    assert t.exe_ms == pytest.approx(1.6)
    assert t.pause_ms == 20 and t.pulses == 2
    assert timing.loop_period_ms(850, 650, t.exe_ms, t.pause_ms) == pytest.approx(24.6)


def test_statement_model_details() -> None:
    # base + 0.04 ms per expression element (see the constants' derivation in timing.py)
    assert timing.statement_time("HIGH 1").exe_ms == pytest.approx(0.14)  # EME: 140 us
    assert timing.statement_time("PULSOUT 13, 850").exe_ms == pytest.approx(0.30)  # RBB
    assert timing.statement_time("READ 0, x").exe_ms == pytest.approx(0.55)  # Tracy Allen
    assert timing.statement_time("PAUSE 20").exe_ms == pytest.approx(0.42)  # M18
    assert timing.statement_time("PAUSE 20").pause_ms == 20
    assert timing.statement_time("GOTO Main").exe_ms == pytest.approx(0.32)
    assert timing.statement_time("x = 5").exe_ms == pytest.approx(0.18)  # 0.10 + x, 5
    assert timing.statement_time("x = x + 1").exe_ms == pytest.approx(0.10 + 4 * 0.04)
    # a Word READ is two byte reads: 2 * (0.47 + 2 * 0.04) + 2 * 0.04
    assert timing.statement_time("READ 0, Word x").exe_ms == pytest.approx(1.18)
    # DEBUG "T", HEX4 x, HEX4 y: 1 + 4 + 4 = 9 bytes at 10/9600 s; 5 elements; 0.2 base
    t = timing.statement_time('DEBUG "T", HEX4 x, HEX4 y')
    assert t.debug_bytes == 9
    assert t.exe_ms == pytest.approx(0.2 + 5 * 0.04 + 9 * 10 / 9.6)
    assert timing.statement_time("DEBUG SDEC v, CR").debug_bytes == 7  # "-32768" + CR
    assert timing.statement_time("DEBUG ISHEX4 v").debug_bytes == 6  # "-$0041"
    # FREQOUT 8, 1, 38500: 0.26 + 3 elements + its 1 ms
    assert timing.statement_time("FREQOUT 8, 1, 38500").exe_ms == pytest.approx(1.38)


def test_if_blocks_take_the_slowest_branch_and_split_debug_paths() -> None:
    src = "IF a = 1 THEN\n  x = 1\nELSE\n  DEBUG HEX4 x\n  PAUSE 5\nENDIF\n"
    out = timing.time_statements(src)
    # plain path: IF test (0.25 + a, =, 1) + x = 1 (0.18) + the jump over ELSE (0.32)
    assert out[False].exe_ms == pytest.approx(0.37 + 0.18 + 0.32)
    # DEBUG path: IF test + DEBUG (0.2 + HEX4, x + 4 bytes) + PAUSE 5 (0.38 + 1 element)
    assert out[True].exe_ms == pytest.approx(0.37 + 0.28 + 4 * 10 / 9.6 + 0.42)
    assert out[True].pause_ms == 5
    # single-line IF: the test, 0.1 ms for the skip, then the statement (or a bare label)
    one = timing.time_statements("IF x.BIT15 THEN x = -x")[False]
    assert one.exe_ms == pytest.approx(0.25 + 0.04 + 0.10 + 0.10 + 3 * 0.04)
    assert timing.time_statements("IF y < 64 THEN Done")[False].exe_ms == pytest.approx(0.37)


def test_loop_passes_time_each_branch_of_the_phase_chain() -> None:
    src = ("Main:\n  DO\n    PULSOUT 13, 750\n    IF phase = 0 THEN\n      x = 1\n"
           "      phase = 1\n    ELSE\n      phase = 0\n      PAUSE 3\n    ENDIF\n  LOOP\n")
    a, b = timing.loop_passes(src)
    # both: PULSOUT 0.30 + IF test 0.37 + LOOP 0.32; A: two LETs (0.18) + jump 0.32;
    # B: one LET + PAUSE 3 (0.42 + its 3 ms)
    assert a.exe_ms == pytest.approx(0.30 + 0.37 + 0.18 + 0.18 + 0.32 + 0.32)
    assert b.exe_ms == pytest.approx(0.30 + 0.37 + 0.18 + 0.42 + 0.32)
    assert (a.pause_ms, b.pause_ms) == (0, 3)


# ---- tables -----------------------------------------------------------------------------------

def test_speed_table_is_the_clipped_monotone_inverse() -> None:
    t = tables.speed_table(DEFAULT_ROBOT, "left", 0.25, 66)
    assert len(t.widths) == 133 and t.widths[66] == 750  # zero speed: the centre
    assert np.all(np.diff(t.widths) >= 0)
    assert t.widths.min() >= 650 and t.widths.max() <= 850
    # +10 cm/s is level 40: 750 + 2 + 35 atanh(10 / (48 rpm * pi * 6.7 cm / 60 s)) = 775.9 -> 776
    want = 752 + 35 * math.atanh(10 / (48 * math.pi * 6.7 / 60))
    assert t.widths[66 + 40] == round(want) == 776
    right = tables.speed_table(DEFAULT_ROBOT, "right", 0.25, 66)
    assert right.widths[66 + 40] == 1500 - 776  # mirrored servo: 724
    assert np.all(np.diff(right.widths) <= 0)
    # rounding to whole PULSOUT units costs at most half a unit's speed near the centre,
    # 0.5 * 48 * tanh(1/35) * 21.05 / 60 = 0.24 cm/s
    assert t.max_error <= 0.5 * 48 * math.tanh(1 / 35) * math.pi * 6.7 / 60 + 1e-9
    assert t.data_bytes()[66] == 150 and t.data_bytes()[0] == t.widths[0] - 600


def test_distance_and_angle_tables() -> None:
    assert tables.distance_table([51], 23, 24.6) == [(51.0, 90)]
    # 360 degrees at 2 * 16.5 / 10.6 = 3.113 rad/s with 24.6 ms loops: 2 pi / 3.113 / 0.0246
    (angle, pulses), = tables.angle_table([360], 2 * 16.5 / 10.6, 24.6)
    assert angle == 360 and pulses == round(2 * math.pi / (2 * 16.5 / 10.6) / 0.0246) == 82

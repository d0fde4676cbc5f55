"""The virtual clock: the Boe-Bot servo loop period and the durations of PAUSE, PULSOUT, FREQOUT.

Reference: Robotics with the Boe-Bot 2.2 p.89: `PULSOUT 13,850 : PULSOUT 12,650 : PAUSE 20` in a
FOR...NEXT loop takes 1.7 + 1.3 + 20 + 1.6 ms overhead = 24.6 ms per pass (semantics.md §6.1).
"""

from __future__ import annotations

import pytest

from stampgen.pbasic import tokenize
from stampgen.vm import Machine
from stampgen.vm.devices import EventLog as Log

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"


def run(body: str, until_s: float = 5.0) -> tuple[Machine, Log]:
    m = Machine(tokenize(HEAD + body).eeprom)
    log = m.attach(Log())
    m.run(until_us=until_s * 1e6)
    return m, log


def _periods(log: Log, pin: int) -> list[float]:
    starts = [e[1] for e in log.of("pulse", pin)]
    return [b - a for a, b in zip(starts, starts[1:], strict=False)]


def test_servo_loop_for_next_is_24_6_ms() -> None:
    _, log = run("counter VAR Byte\nFOR counter = 1 TO 100\n"
                 "  PULSOUT 13, 850\n  PULSOUT 12, 650\n  PAUSE 20\nNEXT\nEND\n")
    periods = _periods(log, 13)
    assert len(periods) == 99
    for p in periods:
        assert p == pytest.approx(24_600, abs=400)
    # 40.65 pulses per second (RBB p.89): 122 passes take about 3 s
    assert sum(periods) / len(periods) * 122 == pytest.approx(3.0e6, rel=0.01)


@pytest.mark.parametrize("loop", [
    "DO\n  PULSOUT 13, 850\n  PULSOUT 12, 650\n  PAUSE 20\nLOOP\n",
    "Main:\n  PULSOUT 13, 850\n  PULSOUT 12, 650\n  PAUSE 20\n  GOTO Main\n",
])
def test_servo_loop_closed_by_goto_is_within_24_6_plus_minus_0_4_ms(loop: str) -> None:
    _, log = run(loop, until_s=1.0)
    periods = _periods(log, 13)
    assert len(periods) > 30
    assert all(24_200 <= p <= 25_000 for p in periods)


def test_servo_period_follows_the_pulse_widths() -> None:
    # RBB p.136: 850/850 -> 25.0 ms, 650/650 -> 24.2 ms: the pulses add 2 µs per unit
    def period(a: int, b: int) -> float:
        _, log = run(f"DO\n PULSOUT 13, {a}\n PULSOUT 12, {b}\n PAUSE 20\nLOOP\n", 0.5)
        return _periods(log, 13)[0]

    assert period(850, 850) - period(650, 650) == 2 * (200 + 200)


def test_pause_durations() -> None:
    # PAUSE n waits n ms; everything else in the program is identical, so the difference
    # between PAUSE 250 and PAUSE 50 is exactly 200 ms of virtual time
    def gap(ms: int) -> float:
        _, log = run(f"HIGH 1\nPAUSE {ms}\nLOW 1\nEND\n")
        ev = log.of("level", 1)
        assert [e[3] for e in ev] == [1, 0]
        return ev[1][1] - ev[0][1]

    assert gap(250) - gap(50) == 200_000
    # fetch overhead (PAUSE + LOW) is below 1 ms (M18 p.288: "almost 1 millisecond")
    assert 100_000 < gap(100) < 101_000


def test_pulsout_width_and_duration() -> None:
    m, log = run("PULSOUT 5, 1000\nHIGH 6\nEND\n")
    (pulse,) = log.of("pulse", 5)
    assert pulse[3] == 2000  # 1000 units of 2 µs
    high = log.of("level", 6)[0]
    assert 2000 < high[1] - pulse[1] < 2600  # the pulse, then HIGH's fetch
    assert m.pins.is_output(5)


def test_freqout_duration_and_tones() -> None:
    _, log = run("FREQOUT 4, 2000, 3000\nFREQOUT 8, 1, 38500, 440\nHIGH 1\nEND\n")
    (t1,) = log.of("tone", 4)
    (t2,) = log.of("tone", 8)
    assert t1[3:] == (2_000_000, 3000, 0)
    assert t2[3:] == (1000, 38500, 440)
    assert 2_000_000 <= t2[1] - t1[1] < 2_001_000
    high = log.of("level", 1)[0]
    assert 1000 <= high[1] - t2[1] < 2000


def test_debug_bytes_take_one_byte_time_each_at_9600_baud() -> None:
    m, log = run('DEBUG "ABC"\nEND\n')
    ev = log.of("serial", 16)
    assert [e[3] for e in ev] == [65, 66, 67]
    assert all(e[4] == 9600 for e in ev)
    # baud mode 84 = 104 µs bits (84 + 20), 10 bits per byte
    assert [b[1] - a[1] for a, b in zip(ev, ev[1:], strict=False)] == [1040, 1040]
    assert m.debug_output == b"ABC"


def test_time_limit_stops_between_long_instructions() -> None:
    m, _ = run("DO\n PAUSE 100\nLOOP\n", until_s=0.55)
    # whole instructions only: it stops after the PAUSE that crosses the limit
    assert 550_000 <= m.time_us < 650_000


def test_published_instruction_times_within_10_percent() -> None:
    # EME: `high 1 : low 1 : high 1 : goto loop` = 710 µs per pass, HIGH/LOW 140 µs each
    _, log = run("Main:\nHIGH 1\nLOW 1\nHIGH 1\nGOTO Main\n", until_s=0.05)
    ev = log.of("level", 1)
    lows = [e[1] for e in ev if e[3] == 0]
    passes = [b - a for a, b in zip(lows, lows[1:], strict=False)]
    assert passes and all(abs(p - 710) <= 71 for p in passes)
    assert abs((lows[0] - ev[0][1]) - 140) <= 14  # HIGH -> LOW: one LOW

    # Tracy Allen (F-172513): READ 0, x 550 µs; WRITE about 6 ms
    def between(stmt: str) -> float:
        _, lg = run(f"x VAR Byte\nHIGH 2\n{stmt}\nLOW 2\nEND\n")
        e = lg.of("level", 2)
        return e[1][1] - e[0][1] - 140  # minus LOW's own 140 µs

    assert abs(between("READ 0, x") - 550) <= 55
    assert abs(between("WRITE 0, 7") - 6000) <= 600


def test_nap_and_sleep_end_each_watchdog_period_with_an_18_ms_output_glitch() -> None:
    # M22 p.286: NAP n lasts 2^n x 18 ms and on wake "all pins are inputs for ~18 ms"; SLEEP
    # is counted in 2.304 s watchdog periods (5 s -> 3 periods, M22 p.441), each with the glitch
    _, log = run("HIGH 3\nLOW 4\nNAP 3\nSLEEP 5\nINPUT 3\nEND\n", until_s=20)
    ev = [(e[1], e[3], e[4]) for e in log.of("level", 3)]
    t_nap = ev[1][0] - (144_000 - 18_000)  # when NAP 3 (144 ms) began
    glitches = ev[1:-1]
    assert [(v, out) for _, v, out in glitches] == [(1, False), (1, True)] * 4
    starts = [t for t, _, out in glitches if not out]
    ends = [t for t, _, out in glitches if out]
    assert [b - a for a, b in zip(starts, ends, strict=True)] == [18_000] * 4
    # between glitches: the rest of a 2.304 s period; before the first, SLEEP's own fetch
    # (stampgen.vm.timing: 200 µs + 40 µs for its one item)
    gaps = [b - a for a, b in zip(ends, starts[1:], strict=False)]
    assert gaps == [240 + 2_286_000, 2_286_000, 2_286_000]
    assert ends[0] - t_nap == 144_000
    assert [e[3:] for e in log.of("level", 4)][1:] == [(0, False), (0, True)] * 4
    assert ev[-1][1:] == (1, False)  # the INPUT after the SLEEP


def test_nap_glitch_skips_a_program_without_outputs() -> None:
    _, log = run("NAP 0\nEND\n")
    assert log.of("level", 0) == [] and len(log.events) == 0

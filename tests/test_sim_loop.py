"""Closed loop: golden-corpus EEPROM images on the virtual BS2 driving the simulated Boe-Bot.

The oracle used here is linearity: the first-order lag is linear and starts and ends at rest,
so each wheel's total travel is the sum, over its pulses, of (pulse speed) × (time that pulse
drove the motor) = speed × min(gap to the next pulse, hold). The heading change is then
(travel_right − travel_left) / L exactly, whatever τ is. The pulse times come from the virtual
BS2 itself (a recording device), so the check is independent of the robot's integrator.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from stampgen.design.robot import DEFAULT_ROBOT
from stampgen.errors import StampgenError
from stampgen.sim.loop import measure_loop_period, run_image
from stampgen.sim.world import Pose, World, load_world
from stampgen.vm.devices import Device
from stampgen.vm.machine import Machine

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
HOLD_US = 30_000.0


def image(name: str) -> bytes:
    return bytes.fromhex(json.loads((CORPUS / f"{name}.json").read_text())["eeprom"])


def open_floor() -> World:
    return World(name="floor", start=Pose(0.0, 0.0, 0.0), waypoints=((200.0, 0.0),))


class PulseLog(Device):
    def __init__(self) -> None:
        self.pulses: list[tuple[float, int, float]] = []

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        self.pulses.append((t_us, pin, width_us))


def wheel_travel(pulses: list[tuple[float, int, float]], pin: int, side: str) -> float:
    """Σ speed × min(gap, hold) over one servo's pulses (cm), timed from each pulse's end."""
    mine = [(t + w, w / 2) for t, p, w in pulses if p == pin]
    total = 0.0
    for k, (end, width) in enumerate(mine):
        nxt = mine[k + 1][0] if k + 1 < len(mine) else math.inf
        total += float(DEFAULT_ROBOT.wheel_speed(side, width)) * min(nxt - end, HOLD_US) / 1e6
    return total


def pulse_log(name: str) -> list[tuple[float, int, float]]:
    m = Machine(image(name))
    log = PulseLog()
    m.attach(log)
    m.run(until_us=30e6)
    return log.pulses


def test_forward_program_travel() -> None:
    """RBB's 122-loop forward run: 3 s of full speed, then the robot coasts to rest."""
    result = run_image(image("boebot_forward"), open_floor(), max_time_s=30)
    assert result.reason == "end"
    pulses = pulse_log("boebot_forward")
    left, right = wheel_travel(pulses, 13, "left"), wheel_travel(pulses, 12, "right")
    # 121 gaps of one loop period + the last pulse's 30 ms, at 16.72 cm/s: about 50.2 cm
    assert left == pytest.approx(right)
    assert 49.0 < left < 51.0
    # the left wheel starts ~2 ms before the right one, so the robot runs at a heading of about
    # -V·2 ms / L = -0.0032 rad until the right wheel's last pulse ends 2 ms after the left's:
    # y ≈ -0.0032 × 50 cm = -0.16 cm, and x falls short of the travel by a negligible 2.5e-4 cm
    assert -0.2 < result.bot.y < -0.05
    assert result.bot.x == pytest.approx(left, abs=1e-3)
    assert result.bot.theta == pytest.approx(0.0, abs=1e-6)
    # the program beeps first (FREQOUT 4, 2000, 3000)
    (start, duration, f1, f2), *_ = result.tones
    assert (duration, f1, f2) == (2.0, 3000, 0) and start < 0.01


def test_maneuvers_heading_from_wheel_travel() -> None:
    """Forward, spin left, back up: the final heading is (s_R − s_L) / L."""
    result = run_image(image("boebot_maneuvers"), open_floor(), max_time_s=30)
    pulses = pulse_log("boebot_maneuvers")
    s_l, s_r = wheel_travel(pulses, 13, "left"), wheel_travel(pulses, 12, "right")
    assert result.bot.theta == pytest.approx((s_r - s_l) / DEFAULT_ROBOT.wheelbase_cm, rel=1e-6)
    # 21 loops of 650/650 is RBB's "about 90°" turn (24 loops for a textbook robot)
    assert 60 < math.degrees(result.bot.theta) < 110


def test_ir_roaming_avoids_walls() -> None:
    """RBB's IR roaming program in the walled box: it never touches a wall in 20 s."""
    result = run_image(image("boebot_ir_roam"), load_world("waypoints_box"), max_time_s=20)
    s = result.summary
    assert s.collisions == 0 and s.min_clearance_cm is not None and s.min_clearance_cm > 0
    assert any(row.ir_left == 0 or row.ir_right == 0 for row in result.samples)  # it saw walls


def test_ir_reads_far_from_everything_skip_no_detection() -> None:
    """An IR read skips integrating up to the burst when no shape can be within reach (a
    speed bound): the same image with that shortcut off gives the same run.
    """
    from stampgen.sim.robot import BoeBot

    class Exact(BoeBot):
        def _surely_blind(self, t_us: float, side: float, sensitivity: float) -> bool:
            return False

    world = load_world("waypoints_box")
    runs = []
    for cls in (BoeBot, Exact):  # type: ignore[misc]
        m = Machine(image("boebot_ir_roam"))
        bot = cls(world)
        m.attach(bot)
        m.run(until_us=20e6)
        bot.settle(20e6)
        runs.append(bot.samples)
    fast, exact = runs
    assert len(fast) > 500 and len(fast) == len(exact)
    # the same readings and commands; poses equal but for rounding (one breakpoint fewer)
    assert [s[4:] for s in fast] == [s[4:] for s in exact]
    worst = max(
        max(abs(a.x - b.x), abs(a.y - b.y), abs(a.theta - b.theta))
        for a, b in zip(fast, exact, strict=True)
    )
    assert worst < 1e-9
    assert any(s.ir_left == 0 for s in fast) and any(s.ir_left == 1 for s in fast)


def test_loop_period_of_the_textbook_loop() -> None:
    """PULSOUT 13,850 : PULSOUT 12,650 : PAUSE 20 in FOR..NEXT: RBB's 24.6 ms (± 0.4)."""
    period = measure_loop_period(image("boebot_forward"), open_floor(), skip_s=2.1, measure_s=2.0)
    assert period.median_ms == pytest.approx(24.6, abs=0.4)
    assert period.loops >= 70


def test_loop_period_needs_servo_pulses() -> None:
    with pytest.raises(StampgenError, match="fewer than two left-servo"):
        measure_loop_period(image("boebot_forward"), open_floor(), skip_s=6.0, measure_s=1.0)


def test_stops_when_resting_at_target() -> None:
    """A robot parked within tolerance ends the run early ("rest"), not at the time limit."""
    world = World(name="here", start=Pose(0.0, 0.0, 0.0), waypoints=((1.0, 0.0),))
    # boebot_lookup_table pulses only P13 for 6 loops, then ENDs: drives ~0.5 cm at most
    result = run_image(image("boebot_lookup_table"), world, max_time_s=30)
    assert result.reason == "end"
    assert result.summary.reached

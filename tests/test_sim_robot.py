"""The simulated Boe-Bot driven by synthetic pin events, against hand-derived motion and sensing.

Conventions used in the derivations: the first-order lag with time constant τ, started from rest
at t1 towards speed v, gives v(t) = v (1 - e^(-(t - t1)/τ)) and a distance
    s(t) = v [(t - t1) - τ (1 - e^(-(t - t1)/τ))].
Because the lag is linear and ends at rest, the total distance a wheel covers after its drive
stops equals v times the time it was driven, whatever τ is.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stampgen.design.robot import DEFAULT_ROBOT
from stampgen.sim.geometry import Circle, Polygon
from stampgen.sim.robot import BoeBot, RobotParams, ir_sensitivity
from stampgen.sim.world import Pose, World

TAU = 0.06  # s, the default lag
HOLD = 0.030  # s, the default drive time after a pulse
# full-speed wheel: 48 rpm · tanh((100 - 2 dead band) / 35) on a 6.7 cm wheel (robot.md §1.2, §4.2)
V_FULL = 48 * math.tanh(98 / 35) * math.pi * 6.7 / 60  # ≈ 16.72 cm/s
L = 10.6  # wheel base, cm


def empty_world(*shapes: Circle | Polygon) -> World:
    return World(name="t", start=Pose(0.0, 0.0, 0.0), waypoints=((100.0, 0.0),), obstacles=shapes)


def lag_distance(v: float, t: float) -> float:
    return v * (t - TAU * (1 - math.exp(-t / TAU)))


def drive(bot: BoeBot, left: int, right: int, loops: int, period_us: float = 20_000.0) -> None:
    """Send `loops` pulse pairs that both *end* at 1.7 ms into each period (same switch time)."""
    for k in range(loops):
        t = k * period_us
        bot.pulse(t + 1700.0 - 2 * left, 13, 2 * left)
        bot.pulse(t + 1700.0 - 2 * right, 12, 2 * right)


def test_speed_table_is_the_design_curve() -> None:
    assert float(DEFAULT_ROBOT.wheel_speed("left", 850)) == pytest.approx(V_FULL)
    assert float(DEFAULT_ROBOT.wheel_speed("right", 650)) == pytest.approx(V_FULL)


def test_straight_run_with_lag() -> None:
    bot = BoeBot(empty_world())
    drive(bot, 850, 650, loops=50)  # the last pulse (0.98 s) drives the wheels past 1.0 s
    t = 1.0
    bot.advance(t * 1e6)
    assert bot.x == pytest.approx(lag_distance(V_FULL, t - 0.0017), rel=1e-9)
    assert bot.y == pytest.approx(0.0, abs=1e-12) and bot.theta == pytest.approx(0.0, abs=1e-12)


def test_spin_in_place() -> None:
    bot = BoeBot(empty_world())
    drive(bot, 850, 850, loops=40)  # left forward, right backward, until 0.8117 s
    t = 0.8
    bot.advance(t * 1e6)
    # ω = (v_R - v_L) / L = -2 V_FULL / L, through the lag; v = 0 so the axle does not move
    assert bot.theta == pytest.approx(-2 * lag_distance(V_FULL, t - 0.0017) / L, rel=1e-9)
    assert math.hypot(bot.x, bot.y) < 1e-12


def test_servo_stops_when_pulses_stop() -> None:
    bot = BoeBot(empty_world())
    drive(bot, 850, 650, loops=1)
    bot.finish(2e6)
    assert bot.x == pytest.approx(V_FULL * HOLD, rel=1e-9)  # 0.50 cm
    assert bot.v_left == pytest.approx(0.0, abs=1e-9)


def test_slow_pulses_run_slower() -> None:
    # 20 pulses 50 ms apart: each drives the wheels for only 30 ms of the 50
    slow = BoeBot(empty_world())
    drive(slow, 850, 650, loops=20, period_us=50_000.0)
    slow.finish(5e6)
    assert slow.x == pytest.approx(20 * V_FULL * HOLD, rel=1e-9)
    # 20 pulses 20 ms apart: driven without a break from the first to 30 ms after the last
    fast = BoeBot(empty_world())
    drive(fast, 850, 650, loops=20)
    fast.finish(5e6)
    assert fast.x == pytest.approx(V_FULL * (19 * 0.020 + HOLD), rel=1e-9)


def test_arc_matches_fine_step_integration() -> None:
    """Different wheel speeds and switch times: compare with a 1 µs Euler integration."""
    bot = BoeBot(empty_world())
    t_end = 0.3
    for k in range(15):
        t = k * 0.020e6
        bot.pulse(t, 13, 1700.0)  # left 850 from 1.7 ms
        bot.pulse(t + 2000.0, 12, 1400.0)  # right 700 from 3.4 ms
    bot.advance(t_end * 1e6)
    v_l = V_FULL
    v_r = float(DEFAULT_ROBOT.wheel_speed("right", 700))
    dt = 1e-6
    t = np.arange(0.0, t_end, dt) + dt / 2
    vl = np.where(t > 0.0017, v_l * (1 - np.exp(-(t - 0.0017) / TAU)), 0.0)
    vr = np.where(t > 0.0034, v_r * (1 - np.exp(-(t - 0.0034) / TAU)), 0.0)
    theta = np.cumsum((vr - vl) / L * dt)
    v = (vl + vr) / 2
    x = np.sum(v * np.cos(theta - (vr - vl) / L * dt / 2) * dt)
    y = np.sum(v * np.sin(theta - (vr - vl) / L * dt / 2) * dt)
    assert bot.theta == pytest.approx(theta[-1], abs=1e-7)
    assert (bot.x, bot.y) == pytest.approx((x, y), abs=1e-6)


def test_trim_moves_the_stop_point() -> None:
    bot = BoeBot(empty_world(), params=RobotParams(trim_left=10.0))
    drive(bot, 760, 750, loops=10)  # 760 is the trimmed left servo's centre: no motion
    bot.finish(1e6)
    assert (bot.x, bot.y, bot.theta) == (0.0, 0.0, 0.0)


# ---- IR ---------------------------------------------------------------------------------


def wall_at(distance: float, reflectance: float = 1.0) -> World:
    """A wall across the robot's path, `distance` cm ahead of the IR LEDs (at x = 5 cm)."""
    x0 = 5.0 + distance
    return empty_world(
        Polygon(
            ((x0, -100.0), (x0 + 10, -100.0), (x0 + 10, 100.0), (x0, 100.0)),
            reflectance=reflectance,
        )
    )


def ir_reads(world: World, freq: int, delay_us: float = 100.0) -> tuple[int, int]:
    bot = BoeBot(world)
    bot.tone(1000.0, 8, 1000.0, freq, 0)
    left = bot.sample(2000.0 + delay_us, 9)
    bot.tone(3000.0, 2, 1000.0, freq, 0)
    right = bot.sample(4000.0 + delay_us, 0)
    assert left is not None and right is not None
    return left, right


def test_ir_sensitivity_table_and_harmonic() -> None:
    assert ir_sensitivity(38000) == pytest.approx(1.0)
    assert ir_sensitivity(38500) == pytest.approx(0.9)  # halfway between 100 % and 80 %
    assert ir_sensitivity(65536 - 38500) == pytest.approx(0.9)  # 27036 Hz emits 38.5 kHz too
    assert ir_sensitivity(41500) == pytest.approx(0.255)
    assert ir_sensitivity(3000) == 0.0


def test_ir_range_depends_on_frequency_and_reflectance() -> None:
    # The LED looks 25° outward with a ±20° cone, so the nearest wall point in the cone is along
    # the 5° ray: distance D / cos 5°. Range at 38.5 kHz: 25 √0.9 = 23.72 cm.
    assert ir_reads(wall_at(20.0), 38500) == (0, 0)  # 20.08 cm: seen (active low)
    assert ir_reads(wall_at(25.0), 38500) == (1, 1)  # 25.10 cm: not seen
    # 41.5 kHz: 25 √0.255 = 12.62 cm
    assert ir_reads(wall_at(20.0), 41500) == (1, 1)
    assert ir_reads(wall_at(10.0), 41500) == (0, 0)
    # a dark wall (reflectance 0.3): 25 √(0.9 · 0.3) = 12.99 cm
    assert ir_reads(wall_at(20.0, reflectance=0.3), 38500) == (1, 1)


def test_ir_zone_sweep() -> None:
    # RBB's sweep: count the frequencies that do *not* see the object. A wall 15 cm away
    # (15.06 cm in the cone) is within 25 √S for S = 0.88, 0.95, 0.675, 0.45 (23.5, 24.4,
    # 20.5, 16.8 cm) but not 0.255 (12.6 cm): zone 1.
    world = wall_at(15.0)
    misses = sum(ir_reads(world, f)[0] for f in (37500, 38250, 39500, 40500, 41500))
    assert misses == 1


def test_ir_reading_is_valid_only_right_after_the_burst() -> None:
    world = wall_at(10.0)
    bot = BoeBot(world)
    assert bot.sample(500.0, 9) == 1  # nothing emitted yet
    bot.tone(1000.0, 8, 1000.0, 38500, 0)
    assert bot.sample(2300.0, 9) == 0
    assert bot.sample(3500.0, 9) == 1  # 1.5 ms after the burst: the receiver has let go
    assert bot.sample(2300.0, 0) == 1  # the right receiver saw no burst of its own


def test_ir_cone_sides() -> None:
    # a post 15 cm ahead-left of the left LED, 45° off the robot's axis: inside the left cone
    # (25° ± 20°), outside the right one (-25° ± 20°)
    post = Circle(5 + 15 * math.cos(math.radians(40)), 3 + 15 * math.sin(math.radians(40)), 1.0)
    assert ir_reads(empty_world(post), 38500) == (0, 1)


def test_ir_noise_is_seeded() -> None:
    world = wall_at(10.0)
    blind = BoeBot(world, params=RobotParams(ir_miss=1.0, seed=1))
    blind.tone(0.0, 8, 1000.0, 38500, 0)
    assert blind.sample(1100.0, 9) == 1
    ghost = BoeBot(empty_world(), params=RobotParams(ir_false=1.0, seed=1))
    ghost.tone(0.0, 8, 1000.0, 38500, 0)
    assert ghost.sample(1100.0, 9) == 0

    def run(seed: int) -> tuple[float, float]:
        bot = BoeBot(empty_world(), params=RobotParams(speed_spread=0.05, seed=seed))
        drive(bot, 850, 650, loops=20)
        bot.finish(1e6)
        return bot.x, bot.y

    assert run(7) == run(7)
    assert run(7) != run(8)


# ---- whiskers and piezo ---------------------------------------------------------------


def test_whiskers() -> None:
    # left whisker: from (5, 3) at +25° for 6 cm, tip at (10.44, 5.54)
    tip = (5 + 6 * math.cos(math.radians(25)), 3 + 6 * math.sin(math.radians(25)))
    bot = BoeBot(empty_world(Circle(tip[0] + 0.9, tip[1], 1.0)))
    assert bot.sample(0.0, 5) == 0  # pressed pulls the pin low
    assert bot.sample(0.0, 7) == 1  # right whisker free (pull-up)
    free = BoeBot(empty_world(Circle(tip[0] + 1.1, tip[1], 1.0)))
    assert free.sample(0.0, 5) == 1
    assert bot.sample(0.0, 3) is None  # not a robot pin


def test_piezo_and_trace_rows() -> None:
    bot = BoeBot(empty_world())
    bot.tone(0.0, 4, 2_000_000.0, 3000, 0)
    drive(bot, 850, 650, loops=3)
    bot.settle(100_000.0)
    assert bot.tones == [(0.0, 2.0, 3000, 0)]
    # one row per left-servo pulse, plus the final one
    assert len(bot.samples) == 4
    assert [s.left_width for s in bot.samples[:3]] == [850.0, 850.0, 850.0]

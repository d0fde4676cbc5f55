"""Small PBASIC programs (tokenized, run on the virtual BS2) against the simulated robot.

They exercise each sensor the way Boe-Bot programs use it, with outcomes worked out by hand.
"""

from __future__ import annotations

import math

import pytest

from stampgen.design.robot import DEFAULT_ROBOT
from stampgen.pbasic import tokenize
from stampgen.sim.geometry import Polygon
from stampgen.sim.loop import run_image
from stampgen.sim.world import Pose, World

HEAD = "' {$STAMP BS2}\n' {$PBASIC 2.5}\n"


def wall_world(x0: float) -> World:
    """An empty floor with a wall across the robot's path at x = x0."""
    wall = Polygon(((x0, -100.0), (x0 + 10.0, -100.0), (x0 + 10.0, 100.0), (x0, 100.0)))
    return World(name="wall", start=Pose(0.0, 0.0, 0.0), waypoints=((x0, 0.0),), obstacles=(wall,))


def test_whiskers_stop_the_robot_at_the_wall() -> None:
    """Drive forward until a whisker (IN5 or IN7) reads 0, then stop.

    The whisker wires reach 5 + 6 cos 25° = 10.44 cm ahead of the axle, so the robot senses the
    wall at x = 40 when its axle is at 29.56 cm; it then coasts for the servos' 30 ms drive
    time and the 60 ms lag: 16.7 cm/s × 0.09 s = 1.5 cm (less while the last loop ends).
    """
    source = (
        HEAD
        + """
DO
  IF IN5 = 0 OR IN7 = 0 THEN EXIT
  PULSOUT 13, 850
  PULSOUT 12, 650
  PAUSE 20
LOOP
END
"""
    )
    result = run_image(tokenize(source).eeprom, wall_world(40.0), max_time_s=20.0)
    assert result.reason == "end"
    reach = 5.0 + 6.0 * math.cos(math.radians(25.0))
    x = result.bot.x
    assert 40.0 - reach - 0.6 < x < 40.0 - reach + 2.0
    assert result.summary.collisions == 0  # stopped before the 7 cm body touched


def test_ir_headlight_stops_the_robot_before_the_wall() -> None:
    """RBB's IR check (FREQOUT 8, 1, 38500 : irDetect = IN9) ends the run when the wall is seen.

    The left LED sits 5 cm ahead of the axle, looks 25° outward with a ±20° cone: the nearest
    wall point it sees is along its 5° ray, D / cos 5° away, and at 38.5 kHz it sees 23.72 cm.
    With the wall at x = 60 it reports the wall once the axle passes 60 - 5 - 23.72 cos 5° =
    31.4 cm (within one loop's 0.4 cm of travel), then coasts ~1.5 cm.
    """
    source = (
        HEAD
        + """
irDetect VAR Bit
DO
  FREQOUT 8, 1, 38500
  irDetect = IN9
  IF irDetect = 0 THEN EXIT
  PULSOUT 13, 850
  PULSOUT 12, 650
  PAUSE 20
LOOP
DEBUG "seen", CR
END
"""
    )
    result = run_image(tokenize(source).eeprom, wall_world(60.0), max_time_s=20.0)
    assert result.debug == b"seen\r"
    seen_at = 60.0 - 5.0 - 25.0 * math.sqrt(0.9) * math.cos(math.radians(5.0))
    assert seen_at - 0.1 < result.bot.x < seen_at + 2.5


def test_ir_frequency_sweep_zone() -> None:
    """RBB ch. 8: count the frequencies of [37500, 38250, 39500, 40500, 41500] that do NOT see.

    A wall 15 cm in front of the LED (15.06 cm along the cone's nearest ray) is seen at the
    first four (ranges 23.5, 24.4, 20.5, 16.8 cm) but not at 41.5 kHz (12.6 cm): zone 1.
    """
    source = (
        HEAD
        + """
freqSelect VAR Nib
irFrequency VAR Word
irDetect VAR Bit
distance VAR Nib
distance = 0
FOR freqSelect = 0 TO 4
  LOOKUP freqSelect, [37500, 38250, 39500, 40500, 41500], irFrequency
  FREQOUT 8, 1, irFrequency
  irDetect = IN9
  distance = distance + irDetect
NEXT
DEBUG DEC distance
END
"""
    )
    result = run_image(tokenize(source).eeprom, wall_world(20.0), max_time_s=5.0)
    assert result.debug == b"1"


def test_noise_is_reproducible_and_changes_the_path() -> None:
    from stampgen.sim.robot import RobotParams

    source = HEAD + "FOR W0 = 1 TO 120\n PULSOUT 13, 850\n PULSOUT 12, 650\n PAUSE 20\nNEXT\nEND\n"
    image = tokenize(source).eeprom
    world = World(name="floor", start=Pose(0.0, 0.0, 0.0), waypoints=((100.0, 0.0),))
    noisy = RobotParams(seed=4, speed_spread=0.05, heading_walk_deg=0.5)

    def final(params: RobotParams) -> tuple[float, float]:
        r = run_image(image, world, params=params)
        return round(r.bot.x, 9), round(r.bot.y, 9)

    clean = final(RobotParams())
    assert final(noisy) == final(noisy)  # same seed, same run
    assert final(noisy) != clean
    # a 5 % gain spread bends a 50 cm run by centimetres, not metres
    assert math.dist(final(noisy), clean) < 15.0
    assert clean[0] == pytest.approx(
        float(DEFAULT_ROBOT.wheel_speed("left", 850)) * 3.0, rel=0.02
    )  # 120 loops of ~24.6 ms at full speed: ~3 s

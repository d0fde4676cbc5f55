"""The lookup tables the firmware carries, computed from the robot model.

* speed -> PULSOUT width, per wheel: the inverse of the servo curve at every speed level
  -V..V (V = levels, one level = `speed_unit` cm/s), rounded to whole PULSOUT units, clipped to
  the robot's pulse window and monotone. Stored as bytes `width - PULSE_BASE` so a DATA table of
  2V+1 bytes holds it and `READ Table + V + speed, b : PULSOUT pin, b + PULSE_BASE` sends it.
* distance -> pulse count and turn angle -> pulse count (eq. 3: pulses = distance / speed / temp).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from stampgen.design.robot import PULSE_FLOOR, Robot
from stampgen.design.timing import pulses_for_angle, pulses_for_distance

IntArray = npt.NDArray[np.int64]

#: DATA tables store PULSOUT widths as one byte above this (600..855 covers 650..850 with room)
PULSE_BASE = PULSE_FLOOR


@dataclass(frozen=True)
class SpeedTable:
    """PULSOUT width for each commanded wheel speed level, one wheel."""

    side: str
    speed_unit: float  #: cm/s per level
    levels: int  #: V: indices run -V..V
    widths: IntArray  #: (2V+1,) PULSOUT widths, index i <-> speed (i - V) * speed_unit
    model_speed: npt.NDArray[np.float64]  #: what the servo model says each width really does

    @property
    def speeds(self) -> npt.NDArray[np.float64]:
        return (np.arange(2 * self.levels + 1) - self.levels) * self.speed_unit

    @property
    def max_error(self) -> float:
        """Largest |model speed - commanded speed| in the table, cm/s (whole-unit rounding)."""
        return float(np.max(np.abs(self.model_speed - self.speeds)))

    def data_bytes(self) -> list[int]:
        return [int(w) - PULSE_BASE for w in self.widths]


def speed_table(robot: Robot, side: str, speed_unit: float, levels: int) -> SpeedTable:
    """Build the speed -> width table for one wheel (see the module docstring)."""
    speeds = (np.arange(2 * levels + 1) - levels) * speed_unit
    exact = robot.pulse_for_speed(side, speeds)
    widths = np.clip(np.rint(exact), robot.pulse_min, robot.pulse_max).astype(np.int64)
    # rounding can never break monotonicity of a monotone curve, but make it a guarantee
    if robot.servo(side).forward > 0:
        widths = np.maximum.accumulate(widths)
    else:
        widths = np.minimum.accumulate(widths)
    if np.any(widths - PULSE_BASE < 0) or np.any(widths - PULSE_BASE > 255):
        raise ValueError("pulse widths must lie within 600..855 to fit the byte table")
    return SpeedTable(side, speed_unit, levels, widths, robot.wheel_speed(side, widths))


def distance_table(distances_cm: npt.ArrayLike, speed_cm_s: float,
                   period_ms: float) -> list[tuple[float, int]]:
    """(distance, pulses) pairs for driving straight at `speed_cm_s`, loop period `period_ms`."""
    return [(float(d), pulses_for_distance(float(d), speed_cm_s, period_ms))
            for d in np.asarray(distances_cm, dtype=np.float64)]


def angle_table(angles_deg: npt.ArrayLike, turn_rate_rad_s: float,
                period_ms: float) -> list[tuple[float, int]]:
    """(angle in degrees, pulses) pairs for turning in place at `turn_rate_rad_s`."""
    return [(float(a), pulses_for_angle(np.radians(a), turn_rate_rad_s, period_ms))
            for a in np.asarray(angles_deg, dtype=np.float64)]

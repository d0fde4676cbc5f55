"""The Boe-Bot model: wheel geometry and the servos' transfer curve, with calibration loading.

Numbers and their sources are in ../shared/spec/robot.md (sections 1.1-1.3 and 4.2):

* wheel diameter D = 6.7 cm, wheel base (contact-patch track) L = 10.6 cm;
* PULSOUT widths in 2 us units: 750 = stop, 650..850 usable;
* left servo on P13 turns the wheel forward for widths above its centre, right servo on P12 for
  widths below (the servos are mounted mirrored);
* rotation speed rpm(D) = s * RPMmax * tanh((|D| - delta) / D0) * sign(D) for |D| > delta and 0
  inside the dead band, where D is the *forward* offset of the pulse from the servo's centre.

The tanh curve is robot.md's fit with the dead band taken off the argument, so the curve is
continuous and strictly monotone outside the dead band and can be inverted (the firmware's
speed -> pulse table is that inverse). A calibration file can replace the fit by a measured table
of (pulse width, rpm) points per servo.

Calibration files (TOML or JSON, every key optional)::

    [robot]
    wheel_diameter_cm = 6.7     # 3 .. 20
    wheelbase_cm = 10.6         # 5 .. 30
    pulse_min = 650             # 600 .. 750, the narrowest width the firmware may send
    pulse_max = 850             # 750 .. 855, the widest

    [servo.left]                # and [servo.right]; both default to the values below
    center = 750                # 700 .. 800, the width at which this servo stands still
    rpm_max = 48.0              # 5 .. 200
    delta0 = 35.0               # 5 .. 200, tanh scale in PULSOUT units
    dead_band = 2.0             # 0 .. 20 units either side of the centre
    # or, measured: wheel rpm (positive = robot moving forward) at each pulse width,
    # at least 3 points, widths strictly increasing, rpm monotone in the forward direction
    points = [[650, -47.0], [700, -33.0], [750, 0.0], [800, 33.0], [850, 47.0]]

    [timing]
    t_exe_ms = 9.5              # 0 .. 200: replaces the statement timing model (measured T_exe)
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from stampgen.design.errors import DesignError
from stampgen.design.inputs import load_json, read_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike

#: PULSOUT width (2 us units) that stops a centred servo.
PULSE_CENTER = 750
#: Widths the firmware may ever send, whatever a calibration says (a byte table offset of 600).
PULSE_FLOOR, PULSE_CEILING = 600, 855


class CalibrationError(DesignError):
    """A calibration file is missing, malformed or has a value out of range (exit code 1)."""


@dataclass(frozen=True)
class ServoCurve:
    """One continuous-rotation servo: forward wheel rpm as a function of the PULSOUT width.

    `forward` is +1 for the left servo (wider pulse = forward) and -1 for the right one. When
    `points` is given it is a measured table (width, rpm) and replaces the tanh fit.
    """

    forward: int = 1
    center: float = float(PULSE_CENTER)
    rpm_max: float = 48.0
    delta0: float = 35.0
    dead_band: float = 2.0
    points: tuple[tuple[float, float], ...] = ()

    def rpm(self, pulse: ArrayLike) -> FloatArray:
        """Wheel rpm (positive = this wheel drives the robot forward) for PULSOUT widths."""
        p = np.asarray(pulse, dtype=np.float64)
        if self.points:
            widths = np.array([w for w, _ in self.points])
            rpms = np.array([r for _, r in self.points])
            return np.interp(p, widths, rpms)
        offset = (p - self.center) * self.forward
        excess = np.maximum(np.abs(offset) - self.dead_band, 0.0)
        return np.sign(offset) * self.rpm_max * np.tanh(excess / self.delta0)

    def pulse_for_rpm(self, rpm: ArrayLike, pulse_min: float, pulse_max: float) -> FloatArray:
        """Inverse of `rpm`: the real-valued width giving `rpm`, within [pulse_min, pulse_max].

        Speeds beyond what the servo reaches in that window map to the window's edge, so the
        result is monotone in rpm and always a width the firmware may send.
        """
        target = np.asarray(rpm, dtype=np.float64)
        grid = np.linspace(pulse_min, pulse_max, int(round((pulse_max - pulse_min) * 8)) + 1)
        curve = self.rpm(grid)
        if self.forward < 0:  # forward rpm falls with the width: reverse so it increases
            grid, curve = grid[::-1], curve[::-1]
        # strictly increasing abscissa for interp: drop flat stretches (dead band, saturation)
        keep = np.concatenate(([True], np.diff(curve) > 1e-12))
        grid, curve = grid[keep], curve[keep]
        if self.dead_band > 0 and not self.points:
            # inside the dead band the servo stands still; zero speed is its centre
            zero = np.abs(target) < 1e-12
            out = np.interp(target, curve, grid)
            return np.where(zero, np.clip(self.center, pulse_min, pulse_max), out)
        return np.interp(target, curve, grid)


@dataclass(frozen=True)
class Robot:
    """A Boe-Bot: wheel geometry, the two servos and the pulse window the firmware uses."""

    wheel_diameter_cm: float = 6.7
    wheelbase_cm: float = 10.6
    pulse_min: int = 650
    pulse_max: int = 850
    left: ServoCurve = field(default_factory=lambda: ServoCurve(forward=1))
    right: ServoCurve = field(default_factory=lambda: ServoCurve(forward=-1))
    #: a measured T_exe (ms) from the calibration file, replacing the statement timing model
    t_exe_ms: float | None = None
    source: str = "built-in defaults (a typical Boe-Bot)"

    @property
    def cm_per_rev(self) -> float:
        return math.pi * self.wheel_diameter_cm

    def wheel_speed(self, side: str, pulse: ArrayLike) -> FloatArray:
        """Forward wheel speed (cm/s) for widths on the 'left' (P13) or 'right' (P12) servo."""
        servo = self.servo(side)
        return servo.rpm(pulse) * self.cm_per_rev / 60.0

    def pulse_for_speed(self, side: str, speed_cm_s: ArrayLike) -> FloatArray:
        """Inverse of `wheel_speed`, clipped to the robot's pulse window (real-valued widths)."""
        rpm = np.asarray(speed_cm_s, dtype=np.float64) * 60.0 / self.cm_per_rev
        return self.servo(side).pulse_for_rpm(rpm, self.pulse_min, self.pulse_max)

    def servo(self, side: str) -> ServoCurve:
        if side == "left":
            return self.left
        if side == "right":
            return self.right
        raise ValueError(f"side must be 'left' or 'right', not {side!r}")

    @property
    def v_max_cm_s(self) -> float:
        """Fastest speed *both* wheels reach in either direction inside the pulse window.

        The firmware's saturation keeps every wheel command within this, so any command is
        reachable forward and backward by either wheel.
        """
        edges = []
        for side in ("left", "right"):
            speeds = self.wheel_speed(side, [self.pulse_min, self.pulse_max])
            edges.extend(np.abs(speeds).tolist())
        return float(min(edges))

    @property
    def w_max_rad_s(self) -> float:
        """Fastest spin in place: one wheel at +v_max, the other at -v_max."""
        return 2.0 * self.v_max_cm_s / self.wheelbase_cm


DEFAULT_ROBOT = Robot()

_ROBOT_KEYS: dict[str, tuple[float, float]] = {
    "wheel_diameter_cm": (3.0, 20.0),
    "wheelbase_cm": (5.0, 30.0),
    "pulse_min": (PULSE_FLOOR, PULSE_CENTER),
    "pulse_max": (PULSE_CENTER, PULSE_CEILING),
}
_SERVO_KEYS: dict[str, tuple[float, float]] = {
    "center": (700.0, 800.0),
    "rpm_max": (5.0, 200.0),
    "delta0": (5.0, 200.0),
    "dead_band": (0.0, 20.0),
}
_TIMING_KEYS: dict[str, tuple[float, float]] = {"t_exe_ms": (0.0, 200.0)}


def _number(where: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CalibrationError(f"{where}: must be a number in [{lo:g}, {hi:g}], got {value!r}")
    x = float(value)
    if not math.isfinite(x) or not lo <= x <= hi:
        raise CalibrationError(f"{where}: must be a number in [{lo:g}, {hi:g}], got {value!r}")
    return x


def _table(where: str, value: Any, key_ranges: Mapping[str, tuple[float, float]],
           extra: tuple[str, ...] = ()) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise CalibrationError(f"{where}: must be a table, got {type(value).__name__}")
    out: dict[str, Any] = {}
    for key, item in value.items():
        if key in key_ranges:
            out[key] = _number(f"{where}.{key}", item, *key_ranges[key])
        elif key in extra:
            out[key] = item
        else:
            allowed = ", ".join(sorted([*key_ranges, *extra]))
            raise CalibrationError(f"{where}: unknown key {key!r} (allowed: {allowed})")
    return out


def _points(where: str, value: Any, forward: int) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list) or len(value) < 3:
        raise CalibrationError(f"{where}: must be a list of at least 3 [width, rpm] pairs")
    pts: list[tuple[float, float]] = []
    for i, pair in enumerate(value):
        if not isinstance(pair, list) or len(pair) != 2:
            raise CalibrationError(f"{where}[{i}]: must be a [width, rpm] pair, got {pair!r}")
        w = _number(f"{where}[{i}] width", pair[0], PULSE_FLOOR, PULSE_CEILING)
        r = _number(f"{where}[{i}] rpm", pair[1], -200.0, 200.0)
        pts.append((w, r))
    widths = [w for w, _ in pts]
    if any(b <= a for a, b in zip(widths, widths[1:], strict=False)):
        raise CalibrationError(f"{where}: widths must be strictly increasing")
    rpms = [r * forward for _, r in pts]
    if any(b < a for a, b in zip(rpms, rpms[1:], strict=False)):
        side = "increase" if forward > 0 else "decrease"
        raise CalibrationError(f"{where}: forward rpm must {side} with the width (monotone curve)")
    if rpms[0] >= 0 or rpms[-1] <= 0:
        raise CalibrationError(f"{where}: the points must cover both directions (rpm < 0 and > 0)")
    return tuple(pts)


def robot_from_mapping(data: Any, source: str = "<calibration>") -> Robot:
    """Validate a parsed calibration document and build the Robot it describes."""
    top = _table(source, data, {}, extra=("robot", "servo", "timing"))
    robot_kw = _table(f"{source}: robot", top.get("robot", {}), _ROBOT_KEYS)
    timing = _table(f"{source}: timing", top.get("timing", {}), _TIMING_KEYS)
    servos = _table(f"{source}: servo", top.get("servo", {}), {}, extra=("left", "right"))
    curves: dict[str, ServoCurve] = {}
    for side, forward in (("left", 1), ("right", -1)):
        where = f"{source}: servo.{side}"
        kw = _table(where, servos.get(side, {}), _SERVO_KEYS, extra=("points",))
        pts = _points(f"{where}.points", kw.pop("points"), forward) if "points" in kw else ()
        curves[side] = ServoCurve(forward=forward, points=pts, **kw)
    for key in ("pulse_min", "pulse_max"):
        if key in robot_kw:
            robot_kw[key] = int(round(robot_kw[key]))
    robot = replace(DEFAULT_ROBOT, **robot_kw, left=curves["left"], right=curves["right"],
                    t_exe_ms=timing.get("t_exe_ms"), source=source)
    if robot.pulse_max - robot.pulse_min < 40:
        raise CalibrationError(f"{source}: robot.pulse_max - robot.pulse_min must be at least 40")
    if robot.v_max_cm_s < 1.0:
        raise CalibrationError(f"{source}: the servos reach less than 1 cm/s in the pulse window")
    return robot


def load_calibration(path: str | Path) -> Robot:
    """Read a TOML (.toml) or JSON (any other suffix) calibration file into a Robot."""
    p = Path(path)
    text = read_text(p, "calibration file", CalibrationError)
    if p.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CalibrationError(f"{p}: not valid TOML: {exc}") from None
    else:
        data = load_json(p, text, CalibrationError)
    return robot_from_mapping(data, source=str(p))

"""Real Boe-Bots are not ideal: the hidden truth parameters of one robot, and a population.

The firmware's tables are built from a *model* of the robot (`stampgen.design.robot.Robot`:
the defaults, or a calibration). The "ideal robot" is that model itself: its servos follow
exactly the curve the tables were made from, so dead reckoning is perfect by construction.
A real robot differs in every part. `Truth` holds what one robot really is; `draw(seed)` picks
one from the population below (deterministic per seed); `load_truth(FILE.toml)` reads one.

Robot specs (`stampgen simulate --robot SPEC`): ``ideal`` (the model the firmware was built
for), ``random:SEED`` (one robot from the population, servos centred as RBB ch. 2 teaches),
``random:SEED:uncentred`` (the same robot before its servos were centred) or a TOML file.

The population (RBB = Robotics with the Boe-Bot v2.2; robot.md = ../shared/spec/robot.md,
which quotes each source; "assumption" = no published measurement was found; every range is
uniform unless said otherwise and independent per servo or wheel):

* Servo centre offset, uncentred: U(-15, +15) PULSOUT units (±30 µs) from 750. Assumption:
  Parallax ships the servos with a centring pot and RBB ch. 2 has every student centre them;
  forum users report servos creeping at 750 (forums.parallax.com 144351) and per-robot trims
  of 13-15 units (RBB p.131) and "705 vs 850" (forum t-78777).
* Servo centre offset, after centring: inside the servo's own dead band around 750 (the
  student turns the pot until the wheel stops; any centre within the dead band of 750 looks
  stopped). Derived from the RBB ch. 2 procedure.
* Dead band, each side of the centre independently: U(1, 4) units (±2-8 µs). Source: "the
  dead zone ... +/- 5 microseconds or so" (DPRG list 2011, robot.md §1.2); asymmetric dead
  bands reported by Parallax (parallaxinc/Simple-Libraries#144).
* Top speed (rpm far from the centre): the robot's level U(44, 60) rpm, times a per-servo
  factor N(1, 0.05) clipped to ±0.10, times a per-direction factor N(1, 0.03) clipped to
  ±0.06. Sources: RBB Fig. 3-20 "about -48 to +48 RPM over 1.3-1.7 ms"; cyber:bot "full
  speed typically 50-60 RPM" (robot.md §1.2); a student's measured left/right mismatch of ~6%
  (robot.md §1.1); the forward/reverse asymmetry is an assumption (forum thread 88264: the
  curve "isn't linear" and differs servo to servo).
* Curve shape: rpm = top * tanh((|offset| - dead band) / D0), D0 per servo and direction
  U(25, 45) units. robot.md §1.2's fit: "speed doesn't change much between 1300 and 1400 µs",
  "more or less linear between 1400 and 1600 µs" (BOE Shield text p.93).
* Lag (first-order time constant of the wheel speed): U(30, 150) ms. Assumption (robot.md §4.2:
  no measured step response of the Parallax servo was found).
* Wheel diameter: the robot's U(6.5, 6.9) cm, each wheel then ×U(0.995, 1.005) (tyre fit).
  Source: 67 mm "new Boe-Bot wheel", ActivityBot 208 mm circumference (robot.md §1.1); the
  per-wheel spread is an assumption.
* Wheel base (contact-patch track): U(10.3, 10.9) cm. Source: ActivityBot "ideally 105.8 mm,
  though it varies slightly", course code 107.5 mm (robot.md §1.1).
* Battery sag: speed falls by U(0, 3) % per minute of driving. Assumption (4×AA alkaline;
  robot.md §4.2 scales speed with the battery voltage, 6.0 V fresh to ~4.8 V depleted over
  hours of use, faster under the servos' ~1 A load).
* Floor slip: each wheel loses U(0, 2) % of its speed for good (a constant for the run), and
  the heading takes a random walk of U(0.2, 1.0) °/√s. Source for the walk: robot.md §4.2
  (0.5 °/√s, "Carpeting can cause navigation errors", RBB p.132); the ranges are assumptions.
* Per-pulse jitter: each pulse's speed is off by N(0, σ), σ = U(0.5, 3) % of it. Assumption.

The IR headlights, whiskers and the BS2's timing stay ideal (the IR model already has its own
range model; the Stamp's timing is the virtual BS2's).

A truth file (TOML, every key optional; the defaults are the ideal robot's)::

    name = "my bot"
    wheelbase_cm = 10.6          # 8 .. 14
    tau_ms = 60                  # 0 .. 1000, wheel speed lag
    battery_sag_per_min = 0.0    # 0 .. 0.5, fraction of speed lost per minute
    jitter = 0.0                 # 0 .. 0.5, per-pulse speed error (standard deviation, fraction)
    heading_walk_deg = 0.0       # 0 .. 10, °/√s
    seed = 1                     # the noise generator's seed

    [left]                       # and [right]
    center = 750.0               # 700 .. 800, the width at which the servo stands still
    rpm_forward = 48.0           # 5 .. 200, top rpm driving the robot forward
    rpm_reverse = 48.0           # 5 .. 200, backward
    delta0_forward = 35.0        # 5 .. 200, tanh scale (PULSOUT units)
    delta0_reverse = 35.0
    dead_forward = 2.0           # 0 .. 20, dead band on the forward side (units)
    dead_reverse = 2.0
    diameter_cm = 6.7            # 3 .. 20
    slip = 0.0                   # 0 .. 0.5, fraction of this wheel's speed lost to the floor
"""

from __future__ import annotations

import math
import random
import sys
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from stampgen.design.inputs import read_text
from stampgen.design.robot import PULSE_CENTER, Robot, ServoCurve
from stampgen.sim.errors import SimValueError
from stampgen.sim.robot import RobotParams

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib


@dataclass(frozen=True)
class ServoTruth:
    """One servo and its wheel as they really are (PULSOUT units, rpm, cm)."""

    center: float = float(PULSE_CENTER)
    rpm_forward: float = 48.0
    rpm_reverse: float = 48.0
    delta0_forward: float = 35.0
    delta0_reverse: float = 35.0
    dead_forward: float = 2.0
    dead_reverse: float = 2.0
    diameter_cm: float = 6.7
    slip: float = 0.0

    def speed(self, forward: int, widths: np.ndarray) -> np.ndarray:
        """Wheel speed over the floor (cm/s, + = drives the robot forward) per PULSOUT width."""
        off = (np.asarray(widths, dtype=np.float64) - self.center) * forward
        fwd = self.rpm_forward * np.tanh(np.maximum(off - self.dead_forward, 0.0)
                                         / self.delta0_forward)
        rev = self.rpm_reverse * np.tanh(np.maximum(-off - self.dead_reverse, 0.0)
                                         / self.delta0_reverse)
        rpm = np.where(off > 0, fwd, -rev)
        return rpm * math.pi * self.diameter_cm * (1.0 - self.slip) / 60.0


@dataclass(frozen=True)
class Truth:
    """A whole robot's hidden truth; see the module docstring for the ranges."""

    name: str = "ideal robot"
    left: ServoTruth = field(default_factory=ServoTruth)
    right: ServoTruth = field(default_factory=ServoTruth)
    wheelbase_cm: float = 10.6
    tau_ms: float = 60.0
    battery_sag_per_min: float = 0.0
    jitter: float = 0.0
    heading_walk_deg: float = 0.0
    seed: int = 1

    def robot(self) -> Robot:
        """The truth as the simulator's `Robot`: each servo a measured table at every width.

        Wheel diameters and slip are folded into the tables (rpm of a 6.7 cm wheel giving the
        same speed), so the simulator's `Robot.wheel_speed` gives the true floor speed.
        """
        widths = np.arange(0, 2048, dtype=np.float64)
        d = 6.7
        curves = {}
        for side, forward in (("left", 1), ("right", -1)):
            s = getattr(self, side)
            rpm = s.speed(forward, widths) * 60.0 / (math.pi * d)
            pts = tuple(zip(widths.tolist(), rpm.tolist(), strict=True))
            curves[side] = ServoCurve(forward=forward, center=s.center, points=pts)
        return Robot(wheel_diameter_cm=d, wheelbase_cm=self.wheelbase_cm,
                     left=curves["left"], right=curves["right"], source=self.name)

    def servo(self, side: str) -> ServoTruth:
        return self.left if side == "left" else self.right

    def params(self, base: RobotParams | None = None) -> RobotParams:
        """The simulator's parameters for this robot's lag, noise and battery."""
        return replace(
            base or RobotParams(),
            tau_s=self.tau_ms / 1000.0,
            seed=self.seed,
            heading_walk_deg=self.heading_walk_deg,
            jitter=self.jitter,
            sag_per_s=self.battery_sag_per_min / 60.0,
        )


def _clipped_gauss(rng: random.Random, sigma: float, limit: float) -> float:
    return 1.0 + max(-limit, min(limit, rng.gauss(0.0, sigma)))


def draw(seed: int, centred: bool = True) -> Truth:
    """Robot number `seed` of the population (the same robot for the same seed, always).

    `centred=False` gives the same robot before its servos were centred: only the centres
    differ (the draw order is fixed, so every other parameter is the same).
    """
    rng = random.Random(seed)
    level = rng.uniform(44.0, 60.0)
    d_robot = rng.uniform(6.5, 6.9)
    servos = {}
    for side in ("left", "right"):
        dead_f, dead_r = rng.uniform(1.0, 4.0), rng.uniform(1.0, 4.0)
        raw = rng.uniform(-15.0, 15.0)
        # the pot is turned until the wheel stops: 750 then lies inside the dead band (whose
        # forward side is above the centre on the left servo, below it on the right one)
        residual = (rng.uniform(-dead_f, dead_r) if side == "left"
                    else rng.uniform(-dead_r, dead_f))
        top = level * _clipped_gauss(rng, 0.05, 0.10)
        servos[side] = ServoTruth(
            center=PULSE_CENTER + (residual if centred else raw),
            rpm_forward=top * _clipped_gauss(rng, 0.03, 0.06),
            rpm_reverse=top * _clipped_gauss(rng, 0.03, 0.06),
            delta0_forward=rng.uniform(25.0, 45.0),
            delta0_reverse=rng.uniform(25.0, 45.0),
            dead_forward=dead_f,
            dead_reverse=dead_r,
            diameter_cm=d_robot * rng.uniform(0.995, 1.005),
            slip=rng.uniform(0.0, 0.02),
        )
    return Truth(
        name=f"random:{seed}" + ("" if centred else ":uncentred"),
        left=servos["left"],
        right=servos["right"],
        wheelbase_cm=rng.uniform(10.3, 10.9),
        tau_ms=rng.uniform(30.0, 150.0),
        battery_sag_per_min=rng.uniform(0.0, 0.03),
        jitter=rng.uniform(0.005, 0.03),
        heading_walk_deg=rng.uniform(0.2, 1.0),
        seed=seed,
    )


_TOP_KEYS = {
    "wheelbase_cm": (8.0, 14.0),
    "tau_ms": (0.0, 1000.0),
    "battery_sag_per_min": (0.0, 0.5),
    "jitter": (0.0, 0.5),
    "heading_walk_deg": (0.0, 10.0),
}
_SERVO_KEYS = {
    "center": (700.0, 800.0),
    "rpm_forward": (5.0, 200.0),
    "rpm_reverse": (5.0, 200.0),
    "delta0_forward": (5.0, 200.0),
    "delta0_reverse": (5.0, 200.0),
    "dead_forward": (0.0, 20.0),
    "dead_reverse": (0.0, 20.0),
    "diameter_cm": (3.0, 20.0),
    "slip": (0.0, 0.5),
}


def _num(where: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
        math.isfinite(value) and lo <= value <= hi
    ):
        raise SimValueError(f"{where}: must be a number in [{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def truth_from_mapping(data: dict[str, Any], source: str) -> Truth:
    """Validate a parsed truth file key by key (unknown keys are errors, naming the allowed)."""
    kw: dict[str, Any] = {}
    allowed = sorted([*_TOP_KEYS, "name", "seed", "left", "right"])
    for key, value in data.items():
        if key in _TOP_KEYS:
            kw[key] = _num(f"{source}: {key}", value, *_TOP_KEYS[key])
        elif key == "name":
            if not isinstance(value, str):
                raise SimValueError(f"{source}: name: must be a string, got {value!r}")
            kw[key] = value
        elif key == "seed":
            if isinstance(value, bool) or not isinstance(value, int):
                raise SimValueError(f"{source}: seed: must be an integer, got {value!r}")
            kw[key] = value
        elif key in ("left", "right"):
            if not isinstance(value, dict):
                raise SimValueError(f"{source}: {key}: must be a table")
            skw = {}
            for k, v in value.items():
                if k not in _SERVO_KEYS:
                    raise SimValueError(f"{source}: {key}.{k}: unknown key (allowed: "
                                        f"{', '.join(sorted(_SERVO_KEYS))})")
                skw[k] = _num(f"{source}: {key}.{k}", v, *_SERVO_KEYS[k])
            kw[key] = ServoTruth(**skw)
        else:
            raise SimValueError(f"{source}: unknown key {key!r} (allowed: {', '.join(allowed)})")
    kw.setdefault("name", Path(source).name)
    return Truth(**kw)


def load_truth(path: str | Path) -> Truth:
    """Read a truth file (TOML)."""
    p = Path(path)
    text = read_text(p, "robot file", SimValueError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SimValueError(f"{p}: not valid TOML: {exc}") from None
    return truth_from_mapping(data, str(p))


def truth_toml(truth: Truth) -> str:
    """A truth as a TOML file `load_truth` reads back exactly (floats in full precision)."""
    lines = [f'name = "{truth.name}"']
    for f in fields(Truth):
        if f.name in ("name", "left", "right"):
            continue
        lines.append(f"{f.name} = {getattr(truth, f.name)!r}")
    for side in ("left", "right"):
        lines.append(f"\n[{side}]")
        s = truth.servo(side)
        lines += [f"{f.name} = {getattr(s, f.name)!r}" for f in fields(ServoTruth)]
    return "\n".join(lines) + "\n"


def parse_robot_spec(spec: str) -> Truth | None:
    """`--robot SPEC`: None for ``ideal``, else the truth it names (see the module docstring)."""
    if spec == "ideal":
        return None
    if spec.startswith("random:"):
        parts = spec.split(":")
        ok = len(parts) in (2, 3) and (len(parts) == 2 or parts[2] == "uncentred")
        try:
            seed = int(parts[1]) if ok else None
        except ValueError:
            seed = None
        if seed is None or seed < 0:
            raise SimValueError(f"robot {spec!r}: use random:SEED or random:SEED:uncentred "
                                "with SEED a whole number >= 0", name="robot", value=spec)
        return draw(seed, centred=len(parts) == 2)
    if not Path(spec).is_file():
        raise SimValueError(f"robot {spec!r}: not 'ideal', 'random:SEED' or an existing "
                            "TOML file", name="robot", value=spec)
    return load_truth(spec)


def help_text() -> str:
    """`--help-robot`: this module's documentation from the specs on."""
    doc = __doc__ or ""
    return doc[doc.index("Robot specs") :].rstrip() + "\n"

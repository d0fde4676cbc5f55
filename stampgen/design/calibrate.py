"""`stampgen calibrate`: measure one Boe-Bot and write the calibration file `build` reads.

The anchor is the textbook (Robotics with the Boe-Bot, ch. 2-4: centre the servos, graph pulse
width against wheel rpm by counting turns, then tune straight runs and turns by measuring);
the procedure below measures what the firmware's tables need and solves for it instead of
trimming by trial. Every step drives the calibration program (templates/calibration.bs2.j2:
"L R N" over DEBUGIN = N servo loops of PULSOUT widths L and R) and asks for one reading:

1. Centre: for each servo, widths 730..770 one at a time (~3 s each, the other servo at its
   stop width): does the wheel turn? The widths at which it stands still are its dead band;
   the calibration gets them as zero-rpm points. (Turn the centring pot first, RBB ch. 2.)
2. Speed curve, wheels off the floor (RBB ch. 3 "TestServoSpeed"): at 9 widths each way from
   the dead band (2..100 units), count the wheel's turns in 20 s (to 1/8 turn) -> rpm.
3. Straight run on the floor, ~12 s at full speed with widths the curve says match: measure
   where the axle centre ends, ahead and to the left of the start (ruler, +-0.5 cm).
4. Spin in place, ~10 s at full speed: the total angle turned (whole turns + degrees, +-3).

Steps 3 and 4 give, with the curve, three equations for three unknowns: each wheel's floor
speed per air rpm (tyre diameter and slip, left and right) and the wheel base:
a_L + a_R = 2 v, a_R - a_L = k L v (k the run's curvature), a_R' + a_L' = w L (the spin), with
a = s u, u the air speed from the curve and s the unknown scale per wheel. Times come from the
calibration program's loop period on the virtual BS2, lengthened by 2 us per PULSOUT unit the
two widths add beyond 1500 (a spin's loop is 1.6 % shorter than a straight run's).

`SimRig` plays the robot with a drawn truth (`stampgen.sim.population`): the floor steps run
the very calibration program on the virtual BS2 driving the simulated robot; the readings get
uniform reading errors (ruler +-0.5 cm, angle +-3 degrees, turns to the nearest 1/8, a wheel
"turns" when it makes more than 0.2 rpm: about 4 degrees of wheel in 3 s). `PortRig` is the
same procedure on a real robot: it flashes the program and asks the user for each reading.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from stampgen.design.errors import DesignError

#: widths scanned for the dead band, and the offsets from its edges for the speed curve
SCAN = range(730, 771)
OFFSETS = (2, 4, 7, 10, 15, 22, 35, 60, 100)
LOOK_LOOPS = 120  # ~3 s per centring look
COUNT_LOOPS = 800  # ~20 s per wheel-turn count
RUN_LOOPS = 500  # straight run, ~12 s
SPIN_LOOPS = 400  # spin, ~10 s
NOMINAL_D = 6.7  # cm: the calibration's rpm are those of a 6.7 cm wheel with the same speed
MOVE_RPM = 0.2  # what a watching user notices in 3 s (assumption)


class CalibrationFailed(DesignError):
    """A reading that makes no sense (exit code 1): the step is named."""


class Rig(Protocol):
    """The robot being calibrated (simulated or real), as the procedure uses it."""

    period_s: float

    def wheel_turns(self, side: str, width: int, other: int, loops: int) -> bool: ...

    def count_turns(self, side: str, width: int, other: int, loops: int) -> float: ...

    def floor_run(self, wl: int, wr: int, loops: int) -> tuple[float, float]: ...

    def spin(self, wl: int, wr: int, loops: int) -> float: ...


def loop_period_s() -> float:
    """The calibration program's servo loop period on the virtual BS2 (s)."""
    from stampgen.vm.devices import Device
    from stampgen.vm.machine import Machine

    starts: list[float] = []

    class Clock(Device):
        def pulse(self, t_us: float, pin: int, width_us: float) -> None:
            if pin == 13:
                starts.append(t_us)

    m = Machine(program_image())
    m.attach(Clock())
    m.feed_input(b"850 650 100\r")
    m.run(until_us=4e6)
    gaps = np.diff(starts[5:-5])
    return float(np.median(gaps)) / 1e6


def step_period(period_s: float, wl: int, wr: int) -> float:
    """A loop's length with widths wl, wr: `period_s` is at 850 + 650 (3.0 ms of pulses)."""
    return period_s + (wl + wr - 1500) * 2e-6


def program_source() -> str:
    """The calibration program, built like any utility template."""
    from stampgen.design.plan import BuildOptions, build

    return build(BuildOptions(template="calibration")).source


def program_image() -> bytes:
    from stampgen.pbasic import tokenize

    return bytes(tokenize(program_source()).eeprom)


# ---- the simulated robot ------------------------------------------------------------------------


@dataclass
class SimRig:
    """A drawn robot on an empty floor, read by a careful user with ruler and protractor."""

    truth: Any  # stampgen.sim.population.Truth
    seed: int = 0
    period_s: float = field(default_factory=loop_period_s)
    ruler_cm: float = 0.5
    angle_deg: float = 3.0

    def __post_init__(self) -> None:
        self._rng = random.Random(f"calibrate-{self.seed}")

    def _air_rpm(self, side: str, width: int) -> float:
        s = self.truth.servo(side)
        speed = s.speed(1 if side == "left" else -1, np.array([float(width)]))[0]
        return float(speed * 60.0 / (math.pi * s.diameter_cm * (1.0 - s.slip)))

    def wheel_turns(self, side: str, width: int, other: int, loops: int) -> bool:
        return abs(self._air_rpm(side, width)) > MOVE_RPM

    def count_turns(self, side: str, width: int, other: int, loops: int) -> float:
        turns = self._air_rpm(side, width) * loops * step_period(self.period_s, width, other) / 60
        return round(turns * 8) / 8  # counted to the nearest eighth of a turn

    def _drive(self, wl: int, wr: int, loops: int) -> Any:
        from stampgen.sim.robot import BoeBot
        from stampgen.sim.world import Pose, World
        from stampgen.vm.machine import Machine

        world = World(name="floor", start=Pose(0.0, 0.0, 0.0), waypoints=((1000.0, 0.0),))
        machine = Machine(program_image())
        bot = BoeBot(world, self.truth.robot(), self.truth.params())
        machine.attach(bot)
        machine.feed_input(f"{wl} {wr} {loops}\r".encode())
        end = (loops * step_period(self.period_s, wl, wr) + 3.0) * 1e6
        machine.run(until_us=end)
        bot.settle(machine.time_us + 2e6)  # the wheels run out their last pulse and lag
        return bot

    def floor_run(self, wl: int, wr: int, loops: int) -> tuple[float, float]:
        bot = self._drive(wl, wr, loops)
        err = self._rng.uniform
        return bot.x + err(-self.ruler_cm, self.ruler_cm), bot.y + err(-self.ruler_cm,
                                                                       self.ruler_cm)

    def spin(self, wl: int, wr: int, loops: int) -> float:
        bot = self._drive(wl, wr, loops)
        return math.degrees(bot.theta) + self._rng.uniform(-self.angle_deg, self.angle_deg)


# ---- the procedure --------------------------------------------------------------------------


@dataclass(frozen=True)
class Calibration:
    """What the procedure found (widths in PULSOUT units, rpm of a 6.7 cm wheel)."""

    dead_band: dict[str, tuple[int, int]]
    points: dict[str, list[tuple[int, float]]]
    wheelbase_cm: float
    scale: dict[str, float]
    notes: list[str]

    def toml(self, source: str) -> str:
        lines = [f"# stampgen calibrate ({source})", *[f"# {n}" for n in self.notes], "",
                 "[robot]", f"wheel_diameter_cm = {NOMINAL_D}",
                 f"wheelbase_cm = {self.wheelbase_cm:.3f}"]
        for side in ("left", "right"):
            pts = ", ".join(f"[{w}, {r:.3f}]" for w, r in self.points[side])
            lines += ["", f"[servo.{side}]", f"points = [{pts}]"]
        return "\n".join(lines) + "\n"


def _dead_band(rig: Rig, side: str, other: int) -> tuple[int, int]:
    still = [w for w in SCAN if not rig.wheel_turns(side, w, other, LOOK_LOOPS)]
    if not still:
        raise CalibrationFailed(f"step 1 ({side} servo): the wheel turns at every width "
                                f"{SCAN.start}..{SCAN.stop - 1}: centre it with its pot first")
    # the run of still widths nearest 750
    runs: list[list[int]] = []
    for w in still:
        if runs and w == runs[-1][-1] + 1:
            runs[-1].append(w)
        else:
            runs.append([w])
    best = min(runs, key=lambda r: min(abs(w - 750) for w in r))
    return best[0], best[-1]


def _dense(offs: list[int], rpms: list[float]) -> list[tuple[int, float]]:
    """The measured rpm at every whole offset 1..max from the dead band's edge.

    Straight lines between a few counts miss the bend of the curve by up to ~2 %: between the
    counts the shape of a fitted rpm = A tanh(offset / D0) (robot.md 1.2's) is followed, and
    its misfit at the counts is interpolated linearly, so the result passes through every
    count whatever the servo's real shape.
    """
    if not offs:
        return []
    o, r = np.asarray(offs, dtype=float), np.asarray(rpms, dtype=float)
    best = (math.inf, 0.0, 1.0)
    for d0 in np.arange(5.0, 120.0, 0.25):
        t = np.tanh(o / d0)
        a = float(np.dot(r, t) / np.dot(t, t))
        res = float(np.sum((r - a * t) ** 2))
        if res < best[0]:
            best = (res, a, d0)
    _, a, d0 = best
    misfit = r - a * np.tanh(o / d0)
    dense = np.arange(1, int(o.max()) + 1, dtype=float)
    values = a * np.tanh(dense / d0) + np.interp(dense, o, misfit)
    return [(int(k), float(v)) for k, v in zip(dense, values, strict=True)]


def run_procedure(rig: Rig, say: Callable[[str], None] = lambda s: None) -> Calibration:
    """Steps 1-4 (module docstring) on `rig`; the calibration they give."""
    band: dict[str, tuple[int, int]] = {}
    for side in ("left", "right"):
        other = 750
        band[side] = _dead_band(rig, side, other)
        say(f"step 1: {side} servo stands still at {band[side][0]}..{band[side][1]}")
    curve: dict[str, list[tuple[int, float]]] = {}
    for side in ("left", "right"):
        lo, hi = band[side]
        fwd = 1 if side == "left" else -1
        pts = [(lo, 0.0), (hi, 0.0)]
        for sign, edge in ((1, hi), (-1, lo)):  # above the dead band, then below it
            offs, rpms = [], []
            for k in OFFSETS:
                width = edge + sign * k
                if 600 <= width <= 855:
                    turns = rig.count_turns(side, width, 750, COUNT_LOOPS)
                    offs.append(k)
                    t = COUNT_LOOPS * step_period(rig.period_s, width, 750)
                    rpms.append(turns * 60.0 / t)
            for k, r in _dense(offs, rpms):
                pts.append((edge + sign * k, r))
        pts.sort()
        # forward rpm must be monotone: a reading error at saturation must not fold the curve
        ws = [w for w, _ in pts]
        rs = np.array([r * fwd for _, r in pts])
        rs = np.maximum.accumulate(rs)
        curve[side] = list(zip(ws, (rs * fwd).tolist(), strict=True))
        say(f"step 2: {side} servo, {2 * len(OFFSETS)} counts, "
            f"{min(r for _, r in curve[side]):.1f}..{max(r for _, r in curve[side]):.1f} rpm")

    def air(side: str, width: float) -> float:  # cm/s of a 6.7 cm wheel, + = forward
        ws, rs = zip(*curve[side], strict=True)
        return float(np.interp(width, ws, rs)) * math.pi * NOMINAL_D / 60.0

    # step 3: full speed straight: the slower wheel's top speed, the other matched to it
    wl = band["left"][1] + 100
    wr_full = band["right"][0] - 100
    target = min(air("left", wl), air("right", wr_full))
    grid = np.arange(wr_full, band["right"][0] + 1)
    speeds = np.array([air("right", w) for w in grid])
    wr = int(grid[np.argmin(np.abs(speeds - target))])
    wl = int(np.arange(band["left"][1], wl + 1)[np.argmin(np.abs(
        np.array([air("left", w) for w in range(band["left"][1], wl + 1)]) - target))])
    x, y = rig.floor_run(wl, wr, RUN_LOOPS)
    t_run = RUN_LOOPS * step_period(rig.period_s, wl, wr)
    if x < 50:
        raise CalibrationFailed(f"step 3: the robot went only {x:.1f} cm ahead in {t_run:.1f} s")
    kappa = 2.0 * y / (x * x + y * y)
    arc = (2.0 * math.atan2(y, x) / kappa) if abs(kappa) > 1e-9 else x
    v = arc / t_run
    say(f"step 3: straight run {x:.1f} cm ahead, {y:+.1f} cm left -> {v:.2f} cm/s, "
        f"curvature {kappa * 100:.3f} 1/m")
    # step 4: spin anticlockwise: left backward, right forward, both full
    sl, sr = band["left"][0] - 100, band["right"][0] - 100
    angle = rig.spin(sl, sr, SPIN_LOOPS)
    t_spin = SPIN_LOOPS * step_period(rig.period_s, sl, sr)
    w_spin = math.radians(angle) / t_spin
    if w_spin <= 0.1:
        raise CalibrationFailed(f"step 4: the spin turned {angle:.0f} degrees: expected several "
                                "turns anticlockwise")
    p_l = abs(air("left", sl)) / air("left", wl)
    p_r = air("right", sr) / air("right", wr)
    base = v * (p_l + p_r) / (w_spin - v * kappa * (p_r - p_l) / 2.0)
    s_r = v * (1.0 + kappa * base / 2.0) / air("right", wr)
    s_l = v * (1.0 - kappa * base / 2.0) / air("left", wl)
    say(f"step 4: spin {angle:.0f} degrees -> wheel base {base:.2f} cm; floor/air speed "
        f"left {s_l:.3f}, right {s_r:.3f}")
    if not (5.0 <= base <= 30.0 and 0.5 <= s_l <= 1.5 and 0.5 <= s_r <= 1.5):
        raise CalibrationFailed(f"steps 3-4: wheel base {base:.2f} cm, speed scales {s_l:.3f}/"
                                f"{s_r:.3f}: re-measure the straight run and the spin")
    points = {
        "left": [(w, r * s_l) for w, r in curve["left"]],
        "right": [(w, r * s_r) for w, r in curve["right"]],
    }
    notes = [f"dead band left {band['left'][0]}..{band['left'][1]}, right "
             f"{band['right'][0]}..{band['right'][1]}",
             f"straight run {x:.1f} cm ahead, {y:+.1f} cm left in {t_run:.2f} s at {wl}/{wr}",
             f"spin {angle:.1f} degrees in {t_spin:.2f} s at {sl}/{sr}",
             f"floor speed per air rpm: left x{s_l:.4f}, right x{s_r:.4f}"]
    return Calibration(band, points, base, {"left": s_l, "right": s_r}, notes)


# ---- the real robot ---------------------------------------------------------------------------


class PortRig:
    """A real Boe-Bot on `port`: the calibration program is flashed, the user reads."""

    def __init__(self, port: str, ask: Callable[[str], str],
                 say: Callable[[str], None]) -> None:
        from stampgen.bridge import image as image_mod
        from stampgen.bridge import session
        from stampgen.bridge.transport import SerialLink

        self.period_s = loop_period_s()
        self._ask, self._say = ask, say
        self._link = SerialLink(port)
        self._link.__enter__()
        from pathlib import Path
        from tempfile import TemporaryDirectory

        with TemporaryDirectory() as tmp:
            path = Path(tmp) / "calibration.bs2"
            path.write_text(program_source(), encoding="utf-8")
            loaded = image_mod.load(str(path), None)
        session.flash_on(self._link, loaded)
        self._wait_ok(10.0)

    def close(self) -> None:
        self._link.close()

    def _wait_ok(self, timeout: float) -> None:
        import time

        buf = b""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            buf += self._link.read_available(0.05)
            if b"OK\r" in buf:
                return
        raise CalibrationFailed(f"the calibration program did not answer OK within "
                                f"{timeout:g} s (got {buf[-40:]!r})")

    def _drive(self, wl: int, wr: int, loops: int) -> None:
        self._link.write(f"{wl} {wr} {loops}\r".encode())
        self._wait_ok(loops * self.period_s * 1.5 + 5.0)

    def _number(self, question: str) -> float:
        while True:
            text = self._ask(question).strip()
            try:
                return float(text)
            except ValueError:
                self._say(f"please type a number (got {text!r})")

    def wheel_turns(self, side: str, width: int, other: int, loops: int) -> bool:
        pair = (width, other) if side == "left" else (other, width)
        self._say(f"robot on a box, wheels free: the {side} servo gets {width}")
        self._drive(*pair, loops)
        return self._ask(f"did the {side} wheel turn at all? [y/n] ").strip().lower() \
            .startswith("y")

    def count_turns(self, side: str, width: int, other: int, loops: int) -> float:
        pair = (width, other) if side == "left" else (other, width)
        self._ask(f"count the {side} wheel's turns for {loops * self.period_s:.0f} s at "
                  f"{width}: press Enter to start ")
        self._drive(*pair, loops)
        n = self._number(f"turns of the {side} wheel (to 1/8; negative if it drove the robot "
                         "backwards): ")
        return n

    def floor_run(self, wl: int, wr: int, loops: int) -> tuple[float, float]:
        self._ask("robot on the floor at a start mark, facing along a ruler line: press Enter ")
        self._drive(wl, wr, loops)
        x = self._number("axle centre: cm ahead of the start mark: ")
        y = self._number("axle centre: cm to the left of the line (negative = right): ")
        return x, y

    def spin(self, wl: int, wr: int, loops: int) -> float:
        self._ask("robot on the floor, mark its heading: press Enter to spin ")
        self._drive(wl, wr, loops)
        return self._number("total angle turned, anticlockwise, in degrees (whole turns x "
                            "360 + the rest): ")


def calibrate_command(robot_spec: str | None, port: str | None, output: str, seed: int | None,
                      say: Callable[[str], None], ask: Callable[[str], str]) -> Calibration:
    """`stampgen calibrate`: exactly one of --robot (simulated) and --port (real robot)."""
    from stampgen.errors import UsageError
    from stampgen.files import write_atomic

    if (robot_spec is None) == (port is None):
        raise UsageError("give --robot SPEC (a simulated robot) or --port PORT (a real one)")
    if robot_spec is not None:
        from stampgen.sim.population import parse_robot_spec

        truth = parse_robot_spec(robot_spec)
        if truth is None:
            from stampgen.sim.population import Truth

            truth = Truth()
        rig: Any = SimRig(truth, seed=truth.seed if seed is None else seed)
        source = f"simulated robot {truth.name}"
    else:
        assert port is not None
        from stampgen.bridge.ports import choose_port

        rig = PortRig(choose_port(port), ask, say)
        source = f"robot on {port}"
    try:
        cal = run_procedure(rig, say)
    finally:
        if isinstance(rig, PortRig):
            rig.close()
    write_atomic(output, cal.toml(source))
    say(f"wrote {output}: use it with stampgen build --calibration {output}")
    return cal

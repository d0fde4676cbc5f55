"""The simulated Boe-Bot: servos, kinematics, IR pairs, whiskers and piezo on the BS2's pins.

`BoeBot` is a `stampgen.vm.devices.Device`. The virtual BS2 tells it about PULSOUTs, FREQOUTs
and pin reads, each stamped with virtual time; the robot moves between those instants by exact
integration of the unicycle (robot.md eq. 1), so its path depends only on what the firmware
did and when, never on a host time step.

Model (numbers from ../shared/spec/robot.md §4; each is a field of `RobotParams`):

* Servos: left wheel on P13 (forward for widths above 750), right wheel on P12 (forward below
  750). A pulse's width sets the wheel's target speed through the servo curve (the design
  package's transfer curve: dead band, saturation) shifted by a per-servo trim, when the pulse
  *ends*. The motor is driven for `hold_ms` after each pulse; if no new pulse arrives by then
  the target drops to 0 (a servo whose pulses stop, stops; one fed too slowly runs slower).
  robot.md §4.1 puts the onset of that slowdown at gaps of ~25–30 ms; the default 30 ms is
  also where `stampgen build` starts warning about a slow loop.
  The wheel follows its target through a first-order lag of time constant `tau_s`.
* Kinematics: v = (v_R + v_L)/2, ω = (v_R − v_L)/L. Between breakpoints (pin events, pulse
  ends, hold expiries) both wheels relax exponentially towards constant targets, so θ(t) has a
  closed form and x, y are integrated with 4-point Gauss–Legendre on sub-intervals no longer
  than τ/2, 2-point on steps under τ/16 (relative error of the step's travel below 1e-9 and
  4e-8 respectively, measured against a 20-point rule over random speeds, lags and turn
  rates up to a full-speed spin); once the lag has settled the closed-form arc is used.
* IR: LEDs on P8 (left) and P2 (right), receivers on P9 and P0, mounted `ir_offset_cm` from the
  axle midpoint, yawed ±`ir_yaw_deg` outward, seeing a cone of half-angle `ir_half_angle_deg`.
  A FREQOUT burst on an LED pin lights it; the receiver reads 0 (active low) for
  `ir_window_us` after the burst if an obstacle surface lies in the cone within
  R = `ir_range_cm` · √(S(f) · reflectance), S = the receiver's relative sensitivity at the
  frequency (RBB p.296 table; a FREQOUT above 32768 Hz also emits 65536 − f, and the better of
  the two counts). Otherwise it reads 1.
* Whiskers: P5 (left) and P7 (right), wires of `whisker_length_cm` from `whisker_base_cm`,
  yawed ±`whisker_yaw_deg`; a wire touching an obstacle pulls its pin to 0.
* Obstacles are solid: once per servo loop (each trace row) a body that overlaps an obstacle
  or a wall is pushed back the shortest way out of it (`geometry.push_out`): the robot stops
  against it, its wheels slipping, and can back or turn away. `contacts` counts the contacts
  (each once however long it lasts), `deepest_cm` the deepest overlap before a push.
* Piezo: every burst on P4 is recorded as (t_s, duration_s, f1, f2).
* Noise (all off by default, all drawn from one seeded generator): per-wheel speed gain spread,
  per-read IR misses and false detections, a heading random walk, per-pulse speed jitter
  (`jitter`, a fraction), and battery sag (`sag_per_s`: the fraction of speed lost per second
  since the start). `stampgen.sim.population` draws these for a population of real robots.
"""

from __future__ import annotations

import bisect
import math
import random
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from stampgen.design.robot import DEFAULT_ROBOT, Robot
from stampgen.sim.geometry import (
    Circle,
    Shape,
    cone_distance,
    lower_bound_distance,
    push_out,
    segment_hits_shape,
)
from stampgen.sim.world import Pose, World
from stampgen.vm.devices import Device

LEFT_SERVO, RIGHT_SERVO = 13, 12
LEFT_LED, RIGHT_LED = 8, 2
LEFT_IR, RIGHT_IR = 9, 0
LEFT_WHISKER, RIGHT_WHISKER = 5, 7
PIEZO = 4

#: Relative sensitivity of the Boe-Bot's IR receiver vs carrier frequency (RBB p.296).
IR_SENSITIVITY: tuple[tuple[float, float], ...] = (
    (34000, 0.14),
    (35000, 0.30),
    (36000, 0.50),
    (37000, 0.76),
    (38000, 1.00),
    (39000, 0.80),
    (40000, 0.55),
    (41000, 0.35),
    (42000, 0.16),
)


# 4-point Gauss–Legendre nodes and weights on [0, 1] (exact for polynomials of degree 7)
_GL_A = math.sqrt(3.0 / 7.0 - 2.0 / 7.0 * math.sqrt(6.0 / 5.0))
_GL_B = math.sqrt(3.0 / 7.0 + 2.0 / 7.0 * math.sqrt(6.0 / 5.0))
_GL_WA = (18.0 + math.sqrt(30.0)) / 72.0
_GL_WB = (18.0 - math.sqrt(30.0)) / 72.0
_GL4 = (
    ((1.0 - _GL_B) / 2.0, _GL_WB),
    ((1.0 - _GL_A) / 2.0, _GL_WA),
    ((1.0 + _GL_A) / 2.0, _GL_WA),
    ((1.0 + _GL_B) / 2.0, _GL_WB),
)
_N4 = tuple(node for node, _ in _GL4)
# 2-point rule for short steps (h ≤ τ/16, the gaps between two pulses; see the module docstring)
_N2A, _N2B = 0.5 - 0.5 / math.sqrt(3.0), 0.5 + 0.5 / math.sqrt(3.0)


def ir_sensitivity(freq_hz: float) -> float:
    """Receiver sensitivity (0..1) for a FREQOUT frequency, including the 65536 − f harmonic."""

    def table(f: float) -> float:
        pts = IR_SENSITIVITY
        if f <= pts[0][0] or f >= pts[-1][0]:
            return 0.0
        for (f0, s0), (f1, s1) in zip(pts, pts[1:], strict=False):
            if f0 <= f <= f1:
                return s0 + (s1 - s0) * (f - f0) / (f1 - f0)
        return 0.0  # pragma: no cover - unreachable

    if freq_hz <= 0:
        return 0.0
    return max(table(freq_hz), table(65536.0 - freq_hz) if freq_hz < 65536 else 0.0)


@dataclass(frozen=True)
class RobotParams:
    """What the simulator adds to the design's Boe-Bot model (cm, s, degrees, PULSOUT units).

    The wheel geometry and the servo curves come from `stampgen.design.robot.Robot` (the same
    model, or calibration, the firmware was designed with); `trim_left`/`trim_right` move a
    servo's centre so the simulated robot can differ from the one the firmware assumes.
    """

    tau_s: float = 0.06
    hold_ms: float = 30.0
    body_radius_cm: float = 7.0
    trim_left: float = 0.0
    trim_right: float = 0.0
    ir_offset_cm: tuple[float, float] = (5.0, 3.0)
    ir_yaw_deg: float = 25.0
    ir_half_angle_deg: float = 20.0
    ir_range_cm: float = 25.0
    ir_window_us: float = 500.0
    whisker_base_cm: tuple[float, float] = (5.0, 3.0)
    whisker_yaw_deg: float = 25.0
    whisker_length_cm: float = 6.0
    seed: int | None = None
    speed_spread: float = 0.0
    ir_miss: float = 0.0
    ir_false: float = 0.0
    heading_walk_deg: float = 0.0
    jitter: float = 0.0
    sag_per_s: float = 0.0


class Sample(NamedTuple):
    """One trace row: the pose when the left servo got a pulse, and what the firmware sent/read.

    (A named tuple: one is made per servo loop, in the closed loop's hot path.)
    """

    t_s: float
    x: float
    y: float
    theta: float
    left_width: float
    right_width: float
    ir_left: int
    ir_right: int


#: a sensed shape's bounding box grown by the IR range (x0, y0, x1, y1), the range, the shape
_Reach = tuple[float, float, float, float, float, Shape]


@dataclass
class _Beam:
    until_us: float = -1.0
    start_us: float = 0.0
    seen: bool = False


@dataclass
class BoeBot(Device):
    """A Boe-Bot in a world, driven by the virtual BS2's pins."""

    world: World
    robot: Robot = DEFAULT_ROBOT
    params: RobotParams = field(default_factory=RobotParams)
    start: Pose | None = None

    def __post_init__(self) -> None:
        p = self.params
        pose = self.start or self.world.start
        self.t_us = 0.0
        self.x, self.y, self.theta = pose.x, pose.y, pose.theta
        self.v_left = self.v_right = 0.0
        self._cmd = [0.0, 0.0]  # target wheel speeds while driven (left, right)
        self._drive_until = [-1.0, -1.0]
        self._pending: list[tuple[float, int, float]] = []  # (effective µs, side, speed)
        self.widths = [0.0, 0.0]
        self._beams = {LEFT_IR: _Beam(), RIGHT_IR: _Beam()}
        self.ir_last = [1, 1]
        self.samples: list[Sample] = []
        self.tones: list[tuple[float, float, int, int]] = []
        self._rng = random.Random(p.seed)
        self._gain = [1.0, 1.0]
        if p.speed_spread > 0:
            self._gain = [max(0.0, self._rng.gauss(1.0, p.speed_spread)) for _ in range(2)]
        self._tau_us = p.tau_s * 1e6
        self._imperfect = bool(p.jitter or p.sag_per_s)
        self._half_l = self.robot.wheelbase_cm / 2.0
        self._speed_tables = [
            self._speed_table("left", p.trim_left),
            self._speed_table("right", p.trim_right),
        ]
        self._hold_us = p.hold_ms * 1000.0
        self._walk = math.radians(p.heading_walk_deg) / 1000.0  # per √µs
        self._last_left_pulse = -1e18
        self._ir_yaw = math.radians(p.ir_yaw_deg)
        self._ir_half = math.radians(p.ir_half_angle_deg)
        self._wh_yaw = math.radians(p.whisker_yaw_deg)
        #: per FREQOUT frequency pair: the receiver's sensitivity and the reach boxes (_in_reach)
        self._sens_cache: dict[tuple[int, int], tuple[float, tuple[_Reach, ...]]] = {}
        # what tone() needs per LED pin: its receiver's beam and the side (+1 left, -1 right)
        self._leds = {
            LEFT_LED: (self._beams[LEFT_IR], +1.0),
            RIGHT_LED: (self._beams[RIGHT_IR], -1.0),
        }
        self._ir_window_us = p.ir_window_us
        self._reach_cache: dict[float, tuple[_Reach, ...]] = {}
        self._solid = self.world.sensed  # obstacles, and the bounds when they are walls
        self._touching = False
        self.contacts = 0
        self.contact_points: list[tuple[float, float]] = []
        self.deepest_cm = 0.0
        # the IR apex's top speed per unit of wheel speed (see _surely_blind)
        self._ir_offset = p.ir_offset_cm  # read per IR burst: off the params dataclass
        self._ir_speed_factor = 1.0 + 2.0 * math.hypot(*p.ir_offset_cm) / self.robot.wheelbase_cm

    # ---- the device interface ----------------------------------------------------------------

    # The virtual BS2 stamps events with ints; the robot's clock is a float. Converting on the
    # way in keeps the hot arithmetic float-only (mixed int/float operations are slower).

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        t_us, width_us = float(t_us), float(width_us)
        width = width_us / 2.0
        if pin == LEFT_SERVO:
            side = 0
            # the trace row needs the pose at the pulse's start: the only reason to move now
            self.advance(t_us)
            self._last_left_pulse = t_us
            self.widths[0] = width
            self._record(t_us)
        elif pin == RIGHT_SERVO:
            side = 1
            self.widths[1] = width
            if t_us - self._last_left_pulse > 100_000.0:
                self.advance(t_us)  # a program that only drives the right wheel still leaves
                self._record(t_us)  # a trace
        else:
            return
        table = self._speed_tables[side]
        n = int(width)
        if n == width and 0 <= n < len(table):
            speed = table[n]
        else:  # beyond the table (a runaway width): ask the curve itself
            speed = self._speed_table_value("left" if side == 0 else "right", width)
        speed *= self._gain[side]
        if self._imperfect:
            p = self.params
            if p.sag_per_s:
                speed *= max(0.0, 1.0 - p.sag_per_s * t_us * 1e-6)
            if p.jitter:
                speed *= 1.0 + self._rng.gauss(0.0, p.jitter)
        event = (t_us + width_us, side, speed)
        pend = self._pending
        if pend and pend[-1] > event:  # never on a BS2 (PULSOUT blocks), but keep the order
            bisect.insort(pend, event)
        else:
            pend.append(event)

    def tone(self, t_us: float, pin: int, duration_us: float, freq1: int, freq2: int) -> None:
        if pin == PIEZO:
            self.tones.append((t_us / 1e6, duration_us / 1e6, freq1, freq2))
            return
        led = self._leds.get(pin)
        if led is None:
            return
        beam, side = led
        end = float(t_us + duration_us)
        key = (freq1, freq2)
        burst = self._sens_cache.get(key)
        if burst is None:  # once per pair of frequencies
            sens = max(ir_sensitivity(freq1), ir_sensitivity(freq2))
            burst = self._sens_cache[key] = (sens, self._in_reach(sens))
        sens, boxes = burst
        seen = False
        if sens > 0.0:
            if not self._surely_blind(end, side, boxes):
                self.advance(end)  # the pose at the end of the burst decides
                seen = self._ir_sees(side, boxes)
        p = self.params
        if p.ir_miss and seen and self._rng.random() < p.ir_miss:
            seen = False
        if p.ir_false and not seen and self._rng.random() < p.ir_false:
            seen = True
        beam.start_us, beam.until_us, beam.seen = end, end + self._ir_window_us, seen

    def sample(self, t_us: float, pin: int) -> int | None:
        if pin == LEFT_IR or pin == RIGHT_IR:
            beam = self._beams[pin]
            level = 0 if beam.seen and beam.start_us <= t_us <= beam.until_us else 1
            self.ir_last[0 if pin == LEFT_IR else 1] = level
            return level
        if pin == LEFT_WHISKER or pin == RIGHT_WHISKER:
            self.advance(t_us)
            return 0 if self.whisker_pressed(+1.0 if pin == LEFT_WHISKER else -1.0) else 1
        return None

    def finish(self, t_us: float) -> None:
        """The machine paused or stopped: catch up with its clock (it may run again)."""
        self.advance(t_us)

    def settle(self, t_us: float) -> None:
        """End of the run: move on to `t_us` and add the last trace row there."""
        self.advance(t_us)
        self._record(t_us)

    # ---- servos ----------------------------------------------------------------------------------

    def _servo_robot(self, side: str, trim: float) -> Robot:
        servo = self.robot.servo(side)
        moved = replace(servo, center=servo.center + trim)
        return replace(self.robot, **{side: moved})

    def _speed_table(self, side: str, trim: float) -> list[float]:
        """Forward wheel speed (cm/s) for every whole PULSOUT width 0..2047, looked up per pulse."""
        widths = np.arange(2048, dtype=np.float64)
        return [float(v) for v in self._servo_robot(side, trim).wheel_speed(side, widths)]

    def _speed_table_value(self, side: str, width: float) -> float:
        trim = self.params.trim_left if side == "left" else self.params.trim_right
        return float(self._servo_robot(side, trim).wheel_speed(side, [width])[0])

    # ---- sensors -------------------------------------------------------------------------------

    def _ir_apex(self, side: float) -> tuple[float, float]:
        """Where the left (+1) or right (−1) IR pair sits at the current pose."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        ox, oy = self._ir_offset[0], side * self._ir_offset[1]
        return self.x + c * ox - s * oy, self.y + s * ox + c * oy

    def _ir_sees(self, side: float, boxes: tuple[_Reach, ...]) -> bool:
        """Does the left (+1) or right (−1) sensor see one of `boxes`' shapes from this pose?"""
        ax, ay = self._ir_apex(side)
        heading = self.theta + side * self._ir_yaw
        for x0, y0, x1, y1, reach, shape in boxes:
            if x0 <= ax <= x1 and y0 <= ay <= y1:  # the sensor is near enough to look closer
                if cone_distance(ax, ay, heading, self._ir_half, shape) <= reach:
                    return True
        return False

    def _surely_blind(self, t_us: float, side: float, boxes: tuple[_Reach, ...]) -> bool:
        """Can no shape be in reach of this sensor at `t_us`, however the robot moved since the
        last integrated instant? Then the read needs no pose (and no integration up to it).

        No point of the robot within r of the axle midpoint moves faster than w (1 + 2 r / L),
        w the fastest wheel speed it can have meanwhile: the larger of the current speeds and
        the targets (the lag moves monotonically between them). A heading random walk has no
        such bound: then the read always integrates. `boxes`: `_in_reach` at the burst's
        sensitivity.
        """
        if not boxes:
            return True
        if self._walk:
            return False
        w = max(abs(self.v_left), abs(self.v_right), abs(self._cmd[0]), abs(self._cmd[1]))
        for _, _, speed in self._pending:
            if abs(speed) > w:
                w = abs(speed)
        dt = t_us - self.t_us
        travel = w * self._ir_speed_factor * dt * 1e-6 if dt > 0.0 else 0.0
        ax, ay = self._ir_apex(side)
        for x0, y0, x1, y1, _, _ in boxes:
            if x0 - travel <= ax <= x1 + travel and y0 - travel <= ay <= y1 + travel:
                return False
        return True

    def _in_reach(self, sensitivity: float) -> tuple[_Reach, ...]:
        """Per shape: its bounding box grown by the IR range at this sensitivity, the range, it.

        A sensor outside the grown box cannot see the shape; computed once per frequency.
        """
        boxes = self._reach_cache.get(sensitivity)
        if boxes is None:  # once per frequency
            grown = []
            for shape in self.world.sensed:
                reach = self.params.ir_range_cm * math.sqrt(sensitivity * shape.reflectance)
                if isinstance(shape, Circle):
                    x0, y0 = shape.cx - shape.r, shape.cy - shape.r
                    x1, y1 = shape.cx + shape.r, shape.cy + shape.r
                else:
                    x0, y0, x1, y1 = shape.bbox
                grown.append((x0 - reach, y0 - reach, x1 + reach, y1 + reach, reach, shape))
            boxes = self._reach_cache[sensitivity] = tuple(grown)
        return boxes

    def whisker_pressed(self, side: float) -> bool:
        """Does the left (+1) or right (−1) whisker touch anything at the current pose?"""
        p = self.params
        c, s = math.cos(self.theta), math.sin(self.theta)
        bx, by = p.whisker_base_cm[0], side * p.whisker_base_cm[1]
        a = (self.x + c * bx - s * by, self.y + s * bx + c * by)
        h = self.theta + side * self._wh_yaw
        b = (a[0] + p.whisker_length_cm * math.cos(h), a[1] + p.whisker_length_cm * math.sin(h))
        reach = p.whisker_length_cm
        return any(
            lower_bound_distance(a[0], a[1], shape) <= reach and segment_hits_shape(a, b, shape)
            for shape in self.world.sensed
        )

    # ---- motion ----------------------------------------------------------------------------------

    def _collide(self) -> None:
        """Push the body out of every obstacle and wall it overlaps (see the module docstring)."""
        r = self.params.body_radius_cm
        touching = False
        for shape in self._solid:
            x, y, pen = push_out(self.x, self.y, r, shape)
            if pen > 0.0:
                touching = True
                self.x, self.y = x, y
                if pen > self.deepest_cm:
                    self.deepest_cm = pen
        if touching and not self._touching:
            self.contacts += 1
            self.contact_points.append((self.x, self.y))  # where it began, for the plots
        self._touching = touching

    def _record(self, t_us: float) -> None:
        if self._solid:
            self._collide()
        self.samples.append(
            Sample(
                t_us / 1e6,
                self.x,
                self.y,
                self.theta,
                self.widths[0],
                self.widths[1],
                self.ir_last[0],
                self.ir_last[1],
            )
        )

    def advance(self, t_us: float) -> None:
        """Move the robot forward in virtual time to `t_us` (never backwards)."""
        t_us = float(t_us)
        t = self.t_us
        if t >= t_us:
            return
        pend, cmd, until, hold = self._pending, self._cmd, self._drive_until, self._hold_us
        # a pulse that repeats the running command only extends the drive: no breakpoint needed
        while pend:
            t_end, side, speed = pend[0]
            if speed != cmd[side] or until[side] < t_end:
                break
            until[side] = t_end + hold
            pend.pop(0)
        # the pose on locals: one segment per stretch of constant wheel targets
        x, y, th, vl, vr = self.x, self.y, self.theta, self.v_left, self.v_right
        tau, half_l, walk = self._tau_us, self._half_l, self._walk
        while t < t_us:
            while pend and pend[0][0] <= t:  # a pulse has ended: new wheel target
                _, side, speed = pend.pop(0)
                cmd[side] = speed
                until[side] = t + hold
            t_next = t_us
            if pend and pend[0][0] < t_next:
                t_next = pend[0][0]
            u0, u1 = until
            if t < u0 < t_next:
                t_next = u0
            if t < u1 < t_next:
                t_next = u1
            h = t_next - t
            target_l = cmd[0] if t < u0 else 0.0
            target_r = cmd[1] if t < u1 else 0.0
            x, y, th, vl, vr = _segment(x, y, th, vl, vr, h, target_l, target_r, tau, half_l)
            if walk:
                th += self._rng.gauss(0.0, walk * math.sqrt(h))
            t = t_next
        self.t_us = t
        self.x, self.y, self.theta, self.v_left, self.v_right = x, y, th, vl, vr


def _segment(
    x: float,
    y: float,
    th: float,
    vl: float,
    vr: float,
    h: float,
    target_l: float,
    target_r: float,
    tau: float,
    half_l: float,
) -> tuple[float, float, float, float, float]:
    """Pose and wheel speeds after h µs with both wheels relaxing towards constant targets.

    Speeds in cm/s, τ and h in µs. A pure function of the segment, called once per breakpoint
    interval (the closed loop's hot path: everything on locals, the common cases unrolled).
    """
    cv = (target_r + target_l) * 0.5e-6  # cm/µs
    cw = (target_r - target_l) / (2.0 * half_l) * 1e-6  # rad/µs
    dl, dr = vl - target_l, vr - target_r
    # settled: a speed gap under 1e-6 cm/s moves the robot < 1e-7 cm (1e-6 · τ) in all
    if (-1e-6 < dl < 1e-6 and -1e-6 < dr < 1e-6) or tau <= 0.0:
        return (*_arc(x, y, th, h, cv, cw), target_l, target_r)
    # v(s) = cv + dv e^(-s/τ), θ(s) = θ0 + cw s + dw τ (1 - e^(-s/τ))
    dv = (dr + dl) * 0.5e-6
    lag_w = (dr - dl) / (2.0 * half_l) * 1e-6 * tau
    lag_h = h if h < 30.0 * tau else 30.0 * tau  # after 30 τ the lag is below 1e-13 of its start
    exp, cos, sin = math.exp, math.cos, math.sin
    q = -lag_h / tau
    b = cw * lag_h
    if lag_h * 16.0 <= tau:  # the usual short step (between two pulses): 2 nodes
        e0, e1 = exp(_N2A * q), exp(_N2B * q)
        t0 = th + b * _N2A + lag_w * (1.0 - e0)
        t1 = th + b * _N2B + lag_w * (1.0 - e1)
        f0, f1 = cv + dv * e0, cv + dv * e1
        hw = 0.5 * lag_h
        x += hw * (f0 * cos(t0) + f1 * cos(t1))
        y += hw * (f0 * sin(t0) + f1 * sin(t1))
    elif lag_h * 2.0 <= tau:  # one 4-node step (a pause between loops)
        n0, n1, n2, n3 = _N4
        e0, e1, e2, e3 = exp(n0 * q), exp(n1 * q), exp(n2 * q), exp(n3 * q)
        t0 = th + b * n0 + lag_w * (1.0 - e0)
        t1 = th + b * n1 + lag_w * (1.0 - e1)
        t2 = th + b * n2 + lag_w * (1.0 - e2)
        t3 = th + b * n3 + lag_w * (1.0 - e3)
        f0, f3 = _GL_WB * (cv + dv * e0), _GL_WB * (cv + dv * e3)
        f1, f2 = _GL_WA * (cv + dv * e1), _GL_WA * (cv + dv * e2)
        x += lag_h * (f0 * cos(t0) + f1 * cos(t1) + f2 * cos(t2) + f3 * cos(t3))
        y += lag_h * (f0 * sin(t0) + f1 * sin(t1) + f2 * sin(t2) + f3 * sin(t3))
    else:  # a long step: the 4-node rule on sub-intervals of at most τ/2
        n = math.ceil(2.0 * lag_h / tau)
        step = lag_h / n
        for k in range(n):
            s0 = k * step
            for node, weight in _GL4:
                s = s0 + node * step
                e = exp(-s / tau)
                ds = weight * step * (cv + dv * e)
                a = th + cw * s + lag_w * (1.0 - e)
                x += ds * cos(a)
                y += ds * sin(a)
    e = exp(q)
    th = th + b + lag_w * (1.0 - e)
    if lag_h < h:
        return (*_arc(x, y, th, h - lag_h, cv, cw), target_l, target_r)
    return x, y, th, target_l + dl * e, target_r + dr * e


def _arc(x: float, y: float, th: float, h: float, v: float, w: float) -> tuple[float, float, float]:
    """Exact constant-speed motion: a circular arc (a straight line when ω ≈ 0)."""
    dth = w * h
    if -1e-7 < dth < 1e-7:
        mid = th + dth / 2.0
        return x + v * h * math.cos(mid), y + v * h * math.sin(mid), th + dth
    r = v / w
    return (
        x + r * (math.sin(th + dth) - math.sin(th)),
        y - r * (math.cos(th + dth) - math.cos(th)),
        th + dth,
    )

"""A simulated Boe-Bot on the virtual Stamp's pins (`virtual-stamp --robot`, bs2sim `robot=`).

The robot outlives the programs: every program start (a reset, a download) builds a fresh
virtual BS2 whose clock starts at 0, so each gets its own `BoeBot` placed where the last one
stopped. Besides the pose it keeps what a person watching it could read: each wheel's turns
(a wheel turns by its floor distance over its rolling circumference, the same air rpm
`calibrate --robot` counts) and each wheel's speed at the last servo pulse.

Choice: its battery does not sag. The population's sag (`--robot random:SEED`) is counted
from a program's start, and one program here may sit for an hour between a user's answers; a
fresh battery per step is what `calibrate --robot` assumes too (its floor steps start at 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from stampgen.sim.robot import LEFT_SERVO, BoeBot
from stampgen.sim.world import Pose, World
from stampgen.vm.devices import Device

#: `--world` default: an empty floor with the robot at the origin facing +x
FLOOR = World(name="floor", start=Pose(0.0, 0.0, 0.0), waypoints=((1000.0, 0.0),))


@dataclass
class SimulatedRobot:
    """One drawn (or ideal) robot, carried from program to program."""

    truth: Any  # stampgen.sim.population.Truth
    world: World = FLOOR
    name: str = "ideal"
    turns: list[float] = field(default_factory=lambda: [0.0, 0.0])  #: left, right wheel
    rpm: list[float] = field(default_factory=lambda: [0.0, 0.0])  #: at the last pulse
    bot: BoeBot | None = None

    def __post_init__(self) -> None:
        self._pose = self.world.start
        self._reported: tuple[float, ...] = (0.0, 0.0)
        self._circumference = [
            math.pi * s.diameter_cm * (1.0 - s.slip)
            for s in (self.truth.servo("left"), self.truth.servo("right"))
        ]

    @property
    def pose(self) -> Pose:
        """Where the robot is now (cm, cm, radians unwrapped: whole turns count)."""
        bot = self.bot
        return self._pose if bot is None else Pose(bot.x, bot.y, bot.theta)

    def report_if_settled(self) -> str | None:
        """One line once the robot has come to rest after moving (else None): its pose and
        wheel turns, what a user at `virtual-stamp` reads off instead of a ruler."""
        bot = self.bot
        if bot is None or abs(bot.v_left) > 1e-3 or abs(bot.v_right) > 1e-3:
            return None
        state = (round(self.turns[0], 3), round(self.turns[1], 3))  # it moved: wheels turned
        if state == self._reported:
            return None
        self._reported = state
        return (f"robot at rest: x {bot.x:.1f} cm, y {bot.y:.1f} cm, heading "
                f"{math.degrees(bot.theta):.1f} degrees (turns counted); wheel turns left "
                f"{self.turns[0]:.3f}, right {self.turns[1]:.3f}")

    def attach(self, machine: Any) -> None:
        """Put the robot on a new program's pins, where the previous program left it."""
        self._pose = self.pose
        params = replace(self.truth.params(), sag_per_s=0.0)  # see the module docstring
        self.bot = BoeBot(self.world, self.truth.robot(), params, start=self._pose)
        machine.attach(_Odometer(self))  # first: it walks the robot (see _Odometer)
        machine.attach(self.bot)


class _Odometer(Device):
    """Integrates each wheel's speed, moving the robot in short steps to sample it.

    Attached before the robot: at a servo pulse or a pause of the machine it walks the robot
    up to that time (the robot's own call then finds nothing left to do). The robot's motion
    is piecewise exact, so the steps change nothing but where its speed is read.
    """

    STEP_US = 2_000.0

    def __init__(self, robot: SimulatedRobot) -> None:
        self.robot = robot
        self._t = 0.0
        self._v = (0.0, 0.0)

    def _walk(self, t_us: float) -> None:
        bot = self.robot.bot
        assert bot is not None
        circ = self.robot._circumference
        while self._t < t_us:
            if abs(self._v[0]) < 1e-6 and abs(self._v[1]) < 1e-6 and not bot._pending:
                t = t_us  # standing still: nothing to integrate
            else:
                t = min(t_us, self._t + self.STEP_US)
            bot.advance(t)
            v = (bot.v_left, bot.v_right)
            dt = (t - self._t) * 1e-6
            for i in (0, 1):
                self.robot.turns[i] += (self._v[i] + v[i]) / 2.0 * dt / circ[i]
            self._t, self._v = t, v

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        if pin == LEFT_SERVO:
            self._walk(float(t_us))
            circ = self.robot._circumference
            self.robot.rpm = [self._v[0] * 60.0 / circ[0], self._v[1] * 60.0 / circ[1]]

    def finish(self, t_us: float) -> None:
        self._walk(float(t_us))


def parse_robot(spec: str, world_spec: str | None) -> SimulatedRobot:
    """`--robot ideal|random:SEED|FILE.toml [--world W]` (UsageError on a bad spec)."""
    from stampgen.sim.population import Truth, parse_robot_spec

    truth = parse_robot_spec(spec) or Truth()
    world = FLOOR
    if world_spec:
        from stampgen.sim.world import load_world

        world = load_world(world_spec)
    return SimulatedRobot(truth, world, spec)

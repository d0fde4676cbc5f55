"""The test bench under `stampgen test` and the pytest fixtures: a virtual BS2 on virtual time.

A `Bench` holds one `stampgen.vm.Machine` with a `Probe` attached first (it drives the inputs a
test sets, so a pressed whisker wins over the simulated one, and it records every PULSOUT and
DEBUG byte with its virtual time) and, with a world, the simulate command's `BoeBot` on the
same pins. Virtual time goes on after the program ends (the robot coasts, a `wait` still
waits); nothing here sleeps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from stampgen.design.robot import DEFAULT_ROBOT, Robot
from stampgen.errors import StampgenError
from stampgen.sim.robot import BoeBot, RobotParams
from stampgen.sim.world import World
from stampgen.vm.devices import Device
from stampgen.vm.machine import Machine, StopReason

#: virtual time between checks of a waiting condition (µs): one DEBUG byte takes 1.04 ms
CHECK_US = 1000.0


class Probe(Device):
    """Drives the inputs a test sets; records PULSOUTs and DEBUG bytes with their times."""

    def __init__(self) -> None:
        self.driven: dict[int, int] = {}
        self.pulses: dict[int, list[tuple[float, float]]] = {}
        self.debug_times: list[float] = []

    def sample(self, t_us: float, pin: int) -> int | None:
        return self.driven.get(pin)

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        self.pulses.setdefault(pin, []).append((float(t_us), float(width_us)))

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        if pin == 16:
            self.debug_times.append(float(t_us))


def robot_setup(robot: str) -> tuple[Robot, RobotParams]:
    """A scenario's `robot`: "ideal", "noisy" (as `simulate --noise --seed 1`) or a calibration
    file (the robot model, no noise)."""
    from stampgen.sim.commands import robot_model, robot_params

    if robot == "ideal":
        return DEFAULT_ROBOT, RobotParams()
    if robot == "noisy":
        return DEFAULT_ROBOT, robot_params(1, True, 0.0, 0.0, None)
    return robot_model(robot), RobotParams()


class Bench:
    """One program on a fresh virtual BS2, stepped through virtual time by a test."""

    def __init__(
        self,
        image: bytes,
        world: World | None = None,
        robot: Robot = DEFAULT_ROBOT,
        params: RobotParams | None = None,
    ) -> None:
        self.machine = Machine(image)
        self.probe = Probe()
        self.machine.attach(self.probe)
        self.world = world
        self.bot: BoeBot | None = None
        if world is not None:
            self.bot = BoeBot(world, robot, params or RobotParams())
            self.machine.attach(self.bot)
        self.now_us = 0.0  #: virtual time; goes on after the program has stopped
        self.cursor = 0  #: wait_debug searches the DEBUG output from here
        self.halted: StopReason | None = None  #: END, STOP or CRASH once the program stopped

    # ---- state ---------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self.now_us / 1e6

    @property
    def debug(self) -> bytes:
        return self.machine.debug_output

    def debug_time_s(self, index: int) -> float:
        """When DEBUG byte `index` was sent (s); the current time if it was not recorded."""
        times = self.probe.debug_times
        return times[index] / 1e6 if 0 <= index < len(times) else self.time_s

    def level(self, pin: int) -> tuple[int, str]:
        """(level, how): an output's latch, or what an input reads (driven by the test, by the
        robot, or 0 when nothing drives it)."""
        pins = self.machine.pins
        if pins.is_output(pin):
            return pins.outs >> pin & 1, "output"
        for dev in self.machine.devices:
            v = dev.sample(self.now_us, pin)
            if v is not None:
                who = "set by the test" if dev is self.probe else "from the robot"
                return v & 1, f"input, {who}"
        return 0, "input, not driven"

    def pulses(self, pin: int) -> list[float]:
        """The widths (µs) of every PULSOUT on `pin` so far."""
        return [w for _, w in self.probe.pulses.get(pin, [])]

    def distance_to_target(self) -> float:
        """How far the robot's axle midpoint is from the world's target (cm)."""
        if self.bot is None or self.world is None:
            raise StampgenError("no world: this bench has no robot")
        gx, gy = self.world.target
        return math.hypot(self.bot.x - gx, self.bot.y - gy)

    def stop_text(self) -> str:
        """How the program stopped, for a failure message."""
        if self.halted is StopReason.CRASH:
            return f"the program crashed ({self.machine.crash_message or 'bad code'})"
        if self.halted is StopReason.STOP:
            return "the program stopped (STOP)"
        return "the program ended (END)"

    # ---- driving -------------------------------------------------------------------------

    def send(self, data: bytes) -> None:
        """Bytes for DEBUGIN / SERIN 16, arriving now."""
        self.machine.feed_input(data, t_us=math.ceil(self.now_us))

    def set_pin(self, pin: int, level: int | None) -> None:
        """Drive input `pin` (0/1) from now on; None lets go of it."""
        if level is None:
            self.probe.driven.pop(pin, None)
        else:
            self.probe.driven[pin] = level & 1

    def advance(
        self, until_us: float, done: Callable[[], bool] | None = None, chunk_us: float = CHECK_US
    ) -> bool:
        """Run to virtual time `until_us`, or until `done()` is true (checked every `chunk_us`
        and at the start). True when `done` came true. A stopped program lets time pass."""
        if done is not None and done():
            return True
        step = chunk_us if done is not None else math.inf
        while self.now_us < until_us:
            target = min(until_us, self.now_us + step)
            if self.halted is None:
                reason = self.machine.run(until_us=target)
                if reason in (StopReason.END, StopReason.STOP, StopReason.CRASH):
                    self.halted = reason
                self.now_us = max(float(self.machine.time_us), target)
                if self.halted is not None:
                    self.now_us = max(float(self.machine.time_us), self.now_us)
            else:
                self.now_us = target
            if self.bot is not None:
                self.bot.advance(self.now_us)
            if done is not None and done():
                return True
            if self.halted is StopReason.CRASH:
                return False
        return False

    def find_debug(self, text: bytes) -> int:
        """Index just past the first `text` in the DEBUG output after the cursor, or -1."""
        out = self.machine.debug_output
        i = out.find(text, self.cursor)
        return -1 if i < 0 else i + len(text)


def load_image(program: str | Path | bytes, base: Path | None = None) -> bytes:
    """The image of a file name (relative to `base` when it is there), source text or image."""
    from stampgen.vm.emulate import image_of, load_program

    if isinstance(program, Path) or (
        isinstance(program, str) and "\n" not in program and len(program) < 1024
    ):
        path = Path(program)
        if base is not None and not path.is_absolute() and (base / path).is_file():
            return load_program(base / path)
        if path.is_file():
            return load_program(path)
        if isinstance(program, Path):
            raise StampgenError(f"{program}: no such file")
    return image_of(program)

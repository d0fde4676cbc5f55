"""The test bench under `stampgen test` and the pytest fixtures: a virtual BS2 on virtual time.

A `Bench` holds one `stampgen.vm.Machine` with a `Probe` attached first (it drives the inputs a
test sets, so a pressed whisker wins over the simulated one, and it records every PULSOUT and
DEBUG byte with its virtual time) and, with a world, the simulate command's `BoeBot` on the
same pins. Virtual time goes on after the program ends (the robot coasts, a `wait` still
waits); nothing here sleeps.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from pathlib import Path

from stampgen.design.robot import DEFAULT_ROBOT, Robot
from stampgen.errors import StampgenError
from stampgen.sim.robot import BoeBot, RobotParams
from stampgen.sim.world import World
from stampgen.vm.devices import Device
from stampgen.vm.machine import Machine, StopReason

#: how far (µs) the machine is run ahead of the clock while a step waits for an event
CHECK_US = 1000.0


class Probe(Device):
    """Drives the inputs a test sets; records PULSOUTs and DEBUG bytes with their times."""

    def __init__(self) -> None:
        self.driven: dict[int, int] = {}
        self.last_us = 0.0  #: time stamp of the latest event recorded
        self.pulses: dict[int, list[tuple[float, float]]] = {}
        self.debug_times: list[float] = []
        self.out = bytearray()  #: the DEBUG bytes (as Machine.debug_output, without copying)

    def sample(self, t_us: float, pin: int) -> int | None:
        return self.driven.get(pin)

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        self.pulses.setdefault(pin, []).append((float(t_us), float(width_us)))
        self.last_us = max(self.last_us, float(t_us))

    def serial(self, t_us: float, pin: int, byte: int, baud: int) -> None:
        if pin == 16:
            self.out.append(byte)
            self.debug_times.append(float(t_us))
            self.last_us = max(self.last_us, float(t_us))


def robot_setup(robot: str) -> tuple[Robot, RobotParams]:
    """A scenario's `robot`: "ideal", "noisy" (as `simulate --noise --seed 1`) or a calibration
    file (the robot model, no noise)."""
    if robot == "ideal":
        return DEFAULT_ROBOT, RobotParams()
    from stampgen.sim.commands import robot_model, robot_params  # numpy: only when needed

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
        self._fed = True  #: input was sent or a pin set since the machine last ran
        self._scanned: dict[tuple, int] = {}  #: find_debug, debug_when: searched up to here

    # ---- state ---------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self.now_us / 1e6

    def sent(self) -> int:
        """How many DEBUG bytes were sent by now (the machine may be ahead of the clock)."""
        times = self.probe.debug_times
        if not times or times[-1] <= self.now_us:
            return len(times)
        return bisect.bisect_right(times, self.now_us)

    @property
    def debug(self) -> bytes:
        """The DEBUG bytes sent by now."""
        return bytes(self.probe.out[: self.sent()])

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
        return [w for _, w in self.pulses_until_now(pin)]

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
        self._fed = True

    def set_pin(self, pin: int, level: int | None) -> None:
        """Drive input `pin` (0/1) from now on; None lets go of it."""
        self._fed = True
        if level is None:
            self.probe.driven.pop(pin, None)
        else:
            self.probe.driven[pin] = level & 1

    def advance(
        self, until_us: float, done: Callable[[], bool] | None = None, chunk_us: float = 10_000.0
    ) -> bool:
        """Move the clock to `until_us`, or until `done()` is true (checked at the start and
        every `chunk_us`: a condition on the robot, which moves on its own); True when `done`
        came true. Without `done` the machine runs to `until_us` in one go.

        The machine runs whole instructions, so it may be ahead of the clock (inside a
        PAUSE 1000); it is not run again until the clock catches up.
        """
        if done is not None and done():
            return True
        step = chunk_us if done is not None else math.inf
        m = self.machine
        while self.now_us < until_us:
            target = min(until_us, self.now_us + step)
            if self.halted is None and m.time_us < target:
                reason = m.run(until_us=target)
                self._fed = False
                if reason in (StopReason.END, StopReason.STOP, StopReason.CRASH):
                    self.halted = reason
            self._move(target)
            if done is not None and done():
                return True
            if self.halted is StopReason.CRASH:
                return False
        return False

    def advance_to_event(self, until_us: float, when: Callable[[], float]) -> bool:
        """Move the clock to `until_us`, or to the moment a condition on recorded events
        comes true; True then. `when()` is the earliest time at which it holds by what the
        machine did so far (inf if it does not): a DEBUG byte's or a pulse's time stamp, so
        the step ends exactly then.

        The machine runs `CHECK_US` at a time ahead of the clock (plus the rest of its last
        instruction); while it is blocked on input nobody can send before the next step, it
        is not run until its timeout.
        """
        m = self.machine
        while True:
            horizon = math.inf
            if self.halted is None:
                wake = None if self.bot is not None or self._fed else m.input_wait_until_us
                target = min(until_us, self.now_us + CHECK_US)
                if m.time_us <= self.now_us and (wake is None or wake <= target):
                    reason = m.run(until_us=target)
                    self._fed = False
                    if reason in (StopReason.END, StopReason.STOP, StopReason.CRASH):
                        self.halted = reason
                    wake = None if self.bot is not None else m.input_wait_until_us
                if self.halted is None:
                    horizon = float(m.time_us) if wake is None else max(float(m.time_us), wake)
            t = when()
            if t <= min(horizon, until_us):
                self._move(max(self.now_us, t))
                return True
            if horizon >= until_us or self.halted is StopReason.CRASH:
                self._move(max(self.now_us, until_us if horizon >= until_us else self.now_us))
                return False
            self._move(max(self.now_us, horizon))

    def _move(self, t_us: float) -> None:
        self.now_us = t_us
        if self.bot is not None:
            self.bot.advance(t_us)

    def debug_when(self, text: bytes, start: int) -> float:
        """When the first `text` from DEBUG byte `start` on was complete (its last byte's time
        stamp), among all the bytes the machine sent, also ahead of the clock; inf if none."""
        out = self.probe.out
        key = (b"\0all", text, start)
        i = out.find(text, max(start, self._scanned.get(key, start)))
        if i < 0:
            self._scanned[key] = max(start, len(out) - len(text) + 1)
            return math.inf
        return self.probe.debug_times[i + len(text) - 1]

    def pulses_until_now(self, pin: int) -> list[tuple[float, float]]:
        """(start µs, width µs) of the PULSOUTs on `pin` that started by now."""
        return [p for p in self.probe.pulses.get(pin, []) if p[0] <= self.now_us]

    def find_debug(self, text: bytes, start: int | None = None) -> int:
        """Index just past the first `text` in the DEBUG output sent by now from `start` (the
        cursor by default), or -1. Each byte is searched once per (text, start), however
        often a waiting step asks."""
        start = self.cursor if start is None else start
        end = self.sent()
        key = (text, start)
        i = self.probe.out.find(text, max(start, self._scanned.get(key, start)), end)
        if i < 0:
            self._scanned[key] = max(start, end - len(text) + 1)
            return -1
        return i + len(text)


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

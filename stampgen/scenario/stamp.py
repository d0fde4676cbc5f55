"""`VirtualStamp`: what the pytest fixtures `bs2` and `boebot` give a test.

It drives the scenario runner's own `Bench` and runs its waiting steps through `run_step`, so a
pytest test and a scenario file behave the same to the microsecond.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from stampgen.errors import StampgenError
from stampgen.scenario.engine import Bench, load_image, robot_setup
from stampgen.scenario.parse import Step
from stampgen.scenario.runner import Failure, Watch, run_step, show

if TYPE_CHECKING:  # pragma: no cover
    from stampgen.sim.metrics import Summary
    from stampgen.sim.robot import BoeBot


class Pin:
    """One I/O pin: `.level` is what it is at now, `.set(level)` drives it as an input."""

    def __init__(self, stamp: VirtualStamp, n: int) -> None:
        if not (isinstance(n, int) and 0 <= n <= 15):
            raise ValueError(f"pin must be 0..15, got {n!r}")
        self._stamp, self.n = stamp, n

    @property
    def level(self) -> int:
        """An output's latch, or what an input reads (set by the test, the robot, else 0)."""
        return self._stamp.bench.level(self.n)[0]

    @property
    def is_output(self) -> bool:
        return self._stamp.bench.machine.pins.is_output(self.n)

    def set(self, level: int | None) -> None:
        """Drive the pin (as an input of the Stamp) to 0 or 1 from now on; None lets go."""
        if level not in (0, 1, None):
            raise ValueError(f"level must be 0, 1 or None, got {level!r}")
        self._stamp.bench.set_pin(self.n, level)


class VirtualStamp:
    """A fresh virtual BS2 for one test; `load` a program, then drive it in virtual time."""

    def __init__(self, base: Path | None = None, world: str | None = None) -> None:
        self._base = base
        self._default_world = world
        self._bench: Bench | None = None
        self._steps = 0
        self._watch = Watch()

    # ---- setting up ----------------------------------------------------------------------

    def load(
        self, program: str | Path | bytes, world: str | None = None, robot: str = "ideal"
    ) -> VirtualStamp:
        """A file (relative to the test's folder, or the working directory), PBASIC source or
        a 2048-byte image; with `world` (boebot: "square" unless given) on a simulated robot."""
        __tracebackhide__ = True
        try:
            image = load_image(program, self._base)
        except StampgenError as exc:  # a broken program fails the test, in one line
            raise AssertionError(f"cannot load the program: {exc}") from None
        world_name = world or self._default_world
        w = None
        model, params = robot_setup("ideal")
        if world_name is not None:
            from stampgen.sim.world import load_world

            there = self._base / world_name if self._base is not None else None
            w = load_world(there if there is not None and there.is_file() else world_name)
            model, params = robot_setup(robot)
        self._bench = Bench(image, w, model, params)
        return self

    @property
    def bench(self) -> Bench:
        if self._bench is None:
            raise RuntimeError("no program: call bs2.load(path_or_source) first")
        return self._bench

    # ---- driving -------------------------------------------------------------------------

    def run(self, seconds: float) -> VirtualStamp:
        """Let `seconds` of virtual time pass."""
        self.bench.advance(self.bench.now_us + float(seconds) * 1e6)
        return self

    def send(self, data: str | bytes) -> None:
        """Bytes for DEBUGIN / SERIN 16 (a str is sent as Latin-1)."""
        self.bench.send(data.encode("latin-1") if isinstance(data, str) else bytes(data))

    def wait_debug(self, text: str | bytes, timeout: float = 5.0) -> str:
        """Wait until the DEBUG output since the last match contains `text`; return that output
        up to the end of the match. AssertionError, with what was seen, on timeout."""
        __tracebackhide__ = True
        want = text.encode("latin-1") if isinstance(text, str) else bytes(text)
        start = self.bench.cursor
        self._step("wait_debug", want, timeout)
        return self.bench.debug[start : self.bench.cursor].decode("latin-1")

    def wait_pulse(self, pin: int, timeout: float = 5.0) -> float:
        """Wait for the next PULSOUT on `pin`; its width (µs)."""
        __tracebackhide__ = True
        before = len(self.bench.pulses(pin))
        self._step("expect_pulse", {"pin": pin, "min_us": 0.0, "max_us": math.inf}, timeout)
        return self.bench.pulses(pin)[before]

    def wait_reached(self, timeout: float = 60.0, within_cm: float | None = None) -> float:
        """boebot: wait until the robot is within `within_cm` (default: the world's tolerance)
        of the target; the time (s) it got there."""
        __tracebackhide__ = True
        if self.bench.world is None:
            raise RuntimeError("no world: load the program with world=... (or use boebot)")
        self._step("expect_reached", {"within_cm": within_cm}, timeout)
        return self.time

    def _step(self, kind: str, value: object, timeout: float) -> None:
        __tracebackhide__ = True
        self._steps += 1
        failure: Failure | None = run_step(
            self.bench, Step(self._steps, kind, value, float(timeout), 0), self._watch
        )
        if failure is not None:
            raise AssertionError(
                f"expected {failure.expected}; seen {failure.seen} (t = {failure.t_s:.3f} s)"
            )

    # ---- what happened -------------------------------------------------------------------

    def pin(self, n: int) -> Pin:
        return Pin(self, n)

    def pulses(self, n: int) -> list[float]:
        """The widths (µs) of every PULSOUT seen on pin `n`."""
        return self.bench.pulses(n)

    @property
    def debug(self) -> bytes:
        """Every DEBUG byte so far."""
        return self.bench.debug

    @property
    def text(self) -> str:
        """The DEBUG output as text (Latin-1)."""
        return self.bench.debug.decode("latin-1")

    @property
    def time(self) -> float:
        """Virtual seconds since reset."""
        return self.bench.time_s

    @property
    def stopped(self) -> str | None:
        """"end", "stop" or "crash" once the program stopped, else None."""
        return self.bench.halted.value if self.bench.halted is not None else None

    # ---- the robot (boebot) ------------------------------------------------------------

    @property
    def robot(self) -> BoeBot | None:
        """The simulated Boe-Bot (x, y in cm, theta in rad, samples), or None without a world."""
        return self.bench.bot

    @property
    def distance_to_target(self) -> float:
        """cm from the robot to the world's target."""
        return self.bench.distance_to_target()

    def summary(self) -> Summary:
        """The run so far as `simulate` judges it: reached, collisions, clearance, path length."""
        from stampgen.sim.loop import sample_arrays
        from stampgen.sim.metrics import summarize

        bot, world = self.bench.bot, self.bench.world
        if bot is None or world is None:
            raise RuntimeError("no world: load the program with world=... (or use boebot)")
        t, x, y, _ = sample_arrays(bot.samples)
        return summarize(world, t, x, y, bot.params.body_radius_cm)

    def __repr__(self) -> str:
        if self._bench is None:
            return "<VirtualStamp: no program loaded>"
        return f"<VirtualStamp t={self.time:.3f} s, DEBUG {show(self.debug, 30)}>"

"""The closed loop: the exact EEPROM image on the virtual BS2, driving a simulated Boe-Bot.

`run_image` attaches a `BoeBot` (and a recorder of the DEBUG bytes) to a `stampgen.vm.Machine`
and runs it on the virtual clock. Nothing here steps time on its own: the firmware's
instructions advance the clock, the robot moves exactly between the pin events they cause.

A run ends at `max_time_s`, when the program ends (END, STOP, waiting for input that never
comes; the robot then coasts to rest on its own), or, with `stop_at_rest`, once the robot has
stood still within the target tolerance for `rest_s` (a firmware that parks at its goal would
otherwise idle through the time limit).
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass, field

import numpy as np

from stampgen.design.robot import DEFAULT_ROBOT, Robot
from stampgen.errors import StampgenError
from stampgen.sim.metrics import Summary, summarize
from stampgen.sim.robot import LEFT_SERVO, BoeBot, RobotParams, Sample
from stampgen.sim.telemetry import SerialLog
from stampgen.sim.world import World
from stampgen.vm.devices import Device
from stampgen.vm.machine import Machine, StopReason

#: virtual time between checks for the end of a run
_CHUNK_US = 500_000.0


def sample_arrays(
    samples: list[Sample],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, y, theta) columns of trace rows."""
    cols = np.array([(s.t_s, s.x, s.y, s.theta) for s in samples], dtype=float).reshape(-1, 4)
    return cols[:, 0], cols[:, 1], cols[:, 2], cols[:, 3]


@dataclass
class SimResult:
    """Everything one closed-loop run produced."""

    world: World
    summary: Summary
    samples: list[Sample]
    debug: bytes
    serial: SerialLog
    tones: list[tuple[float, float, int, int]]
    reason: str  #: "end", "stop", "input", "crash", "time" or "rest"
    virtual_s: float
    wall_s: float
    statements: int
    bot: BoeBot = field(repr=False)
    crash: str | None = None  #: with reason "crash": the decode error where the program crashed

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, x, y, theta) of the trace rows as numpy arrays."""
        return sample_arrays(self.samples)

    @property
    def speedup(self) -> float:
        """Virtual seconds per wall second."""
        return self.virtual_s / self.wall_s if self.wall_s > 0 else math.inf


def run_image(
    image: bytes,
    world: World,
    *,
    max_time_s: float = 60.0,
    robot: Robot = DEFAULT_ROBOT,
    params: RobotParams | None = None,
    stop_at_rest: bool = True,
    rest_s: float = 2.0,
) -> SimResult:
    """Run `image` (2048 bytes) with a simulated Boe-Bot in `world`; see the module docstring."""
    params = params or RobotParams()
    machine = Machine(image)
    bot = BoeBot(world, robot, params)
    serial = SerialLog()
    machine.attach(bot)
    machine.attach(serial)
    machine.close_input()  # nobody types on the DEBUG port: SERIN timeouts expire at once
    limit = max_time_s * 1e6
    gx, gy = world.target
    rest_since: float | None = None
    reason = "time"
    t0 = time.perf_counter()
    while machine.time_us < limit:
        stop = machine.run(until_us=min(limit, machine.time_us + _CHUNK_US))
        if stop is not StopReason.TIME:
            reason = stop.value
            break
        if stop_at_rest:
            at_rest = (
                abs(bot.v_left) < 1e-3
                and abs(bot.v_right) < 1e-3
                and math.hypot(bot.x - gx, bot.y - gy) <= world.tolerance_cm
            )
            if not at_rest:
                rest_since = None
            elif rest_since is None:
                rest_since = machine.time_us
            elif machine.time_us - rest_since >= rest_s * 1e6:
                reason = "rest"
                break
    end_us = float(machine.time_us)
    if reason in ("end", "stop", "input"):
        # the program is done but the robot is not: the wheels run out their last pulse's
        # drive time and the lag (20 τ leaves 2e-9 of the speed)
        end_us += params.hold_ms * 1000.0 + 20 * params.tau_s * 1e6
    bot.settle(end_us)
    wall = time.perf_counter() - t0
    t, x, y, _ = sample_arrays(bot.samples)
    summary = summarize(world, t, x, y, params.body_radius_cm, bot.contacts, bot.deepest_cm)
    return SimResult(
        world=world,
        summary=summary,
        samples=bot.samples,
        debug=machine.debug_output,
        serial=serial,
        tones=bot.tones,
        reason=reason,
        virtual_s=machine.time_us / 1e6,
        wall_s=wall,
        statements=machine.statements,
        bot=bot,
        crash=machine.crash_message if reason == "crash" else None,
    )


class _PulseClock(Device):
    """Remembers when each left-servo pulse started: one per pass of a servo loop."""

    def __init__(self) -> None:
        self.starts: list[float] = []

    def pulse(self, t_us: float, pin: int, width_us: float) -> None:
        if pin == LEFT_SERVO:
            self.starts.append(t_us)


@dataclass(frozen=True)
class LoopPeriod:
    """The servo loop's period as the virtual BS2 measured it (ms)."""

    median_ms: float
    mean_ms: float
    loops: int


def measure_loop_period(
    image: bytes,
    world: World,
    *,
    skip_s: float = 0.5,
    measure_s: float = 2.0,
    robot: Robot = DEFAULT_ROBOT,
) -> LoopPeriod:
    """Period of the firmware's servo loop (time between left-servo pulses) in closed loop.

    The first `skip_s` of virtual time are left out (start-up beep, initialisation), then the
    intervals between P13 pulses over `measure_s` are summarised: this is eq. (3)'s `temp`,
    with T_exe as the virtual BS2's timing model makes it.
    """
    machine = Machine(image)
    clock = _PulseClock()
    machine.attach(BoeBot(world, robot))
    machine.attach(clock)
    machine.run(until_us=(skip_s + measure_s) * 1e6)
    starts = [t for t in clock.starts if t >= skip_s * 1e6]
    gaps = [(b - a) / 1000.0 for a, b in zip(starts, starts[1:], strict=False)]
    if not gaps:
        raise StampgenError(
            f"cannot measure the loop period: fewer than two left-servo (P{LEFT_SERVO}) pulses "
            f"between {skip_s:g} s and {skip_s + measure_s:g} s of virtual time"
        )
    return LoopPeriod(
        median_ms=statistics.median(gaps),
        mean_ms=statistics.fmean(gaps),
        loops=len(gaps),
    )

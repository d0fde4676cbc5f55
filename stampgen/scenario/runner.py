"""Running scenarios: steps on a `Bench`, many files on a process pool, reports and JUnit XML."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from stampgen.errors import StampgenError
from stampgen.scenario.engine import Bench, load_image, robot_setup
from stampgen.scenario.parse import Scenario, ScenarioError, Step, load_scenario


@dataclass(frozen=True)
class Failure:
    """Why a scenario failed: at which step, what was expected, what was seen, and when."""

    step: int  #: 0: before the first step (the program did not load)
    kind: str
    expected: str
    seen: str
    t_s: float

    def line(self, origin: str) -> str:
        return (
            f"{origin}: step {self.step} ({self.kind}): expected {self.expected}; "
            f"seen {self.seen} (t = {self.t_s:.3f} s)"
        )


@dataclass(frozen=True)
class Result:
    """One scenario's outcome (picklable: it comes back from a worker process)."""

    origin: str
    name: str
    failure: Failure | None
    steps_passed: int
    steps: int
    virtual_s: float
    wall_s: float
    debug: bytes

    @property
    def passed(self) -> bool:
        return self.failure is None

    def line(self) -> str:
        """The report line: PASS/FAIL, the file, and how long it ran."""
        state = "PASS" if self.passed else "FAIL"
        return (
            f"{state} {self.origin}: {self.steps_passed}/{self.steps} steps, "
            f"{self.virtual_s:.3f} s virtual, {self.wall_s:.3f} s wall"
        )


def show(data: bytes, limit: int = 60) -> str:
    """Bytes as a short quoted text (the end of it when long), control bytes escaped."""
    text = "".join(
        {13: "\\r", 10: "\\n", 9: "\\t"}.get(b, chr(b) if 32 <= b < 127 else f"\\x{b:02X}")
        for b in data
    )
    if len(text) > limit:
        text = "..." + text[-limit:]
    return f"'{text}'"


class Watch:
    """fail_debug texts, each watched from the DEBUG position where it was set."""

    def __init__(self) -> None:
        self.texts: list[tuple[bytes, int, int]] = []  # (text, from index, step set at)

    def add(self, text: bytes, start: int, step: int) -> None:
        self.texts.append((text, start, step))

    def when(self, bench: Bench) -> float:
        """The earliest time a watched text was complete (inf if none was)."""
        return min((bench.debug_when(text, start) for text, start, _ in self.texts),
                   default=math.inf)

    def check(self, bench: Bench, step: Step | None) -> Failure | None:
        for text, start, _ in self.texts:
            end = bench.find_debug(text, start)
            if end >= 0:
                return Failure(
                    step.number if step else 0,
                    step.kind if step else "fail_debug",
                    f"no {show(text)} in the DEBUG output (fail_debug)",
                    show(bytes(bench.probe.out[max(start, end - 60) : end])),
                    bench.debug_time_s(end - 1),
                )
        return None


def run_steps(bench: Bench, steps: Sequence[Step], fail_debug: Sequence[bytes] = ()) -> tuple[
    Failure | None, int
]:
    """Run the steps on the bench: (the first failure or None, how many steps passed)."""
    watch = Watch()
    for text in fail_debug:
        watch.add(text, 0, 0)
    passed = 0
    for step in steps:
        failure = run_step(bench, step, watch)
        failure = watch.check(bench, step) or failure
        if failure is None and bench.halted is not None and bench.halted.value == "crash":
            failure = Failure(step.number, step.kind, "a running program", bench.stop_text(),
                              bench.time_s)
        if failure is not None:
            return failure, passed
        passed += 1
    return None, passed


def run_step(bench: Bench, step: Step, watch: Watch) -> Failure | None:
    """One step; a Failure when it did not go as expected."""
    v, n, kind = step.value, step.number, step.kind
    deadline = bench.now_us + step.timeout * 1e6

    def stopped_or(seen: str) -> str:
        return bench.stop_text() if bench.halted is not None else seen

    def interrupted() -> bool:
        return watch.check(bench, step) is not None

    def or_watched(t: float) -> float:
        return min(t, watch.when(bench))

    if kind == "send":
        bench.send(v)
    elif kind == "set_pin":
        bench.set_pin(v["pin"], None if v["level"] < 0 else v["level"])
    elif kind == "fail_debug":
        watch.add(v, bench.sent(), n)
    elif kind == "wait":
        bench.advance(bench.now_us + v * 1e6)
    elif kind == "wait_debug":
        start = bench.cursor
        found = bench.advance_to_event(
            deadline, lambda: or_watched(bench.debug_when(v, bench.cursor))
        )
        end = bench.find_debug(v)
        if found and end >= 0:
            bench.cursor = end
            return None
        if found:
            return None  # a fail_debug text came first: the watch reports it
        return Failure(n, kind, f"DEBUG output containing {show(v)} within {step.timeout:g} s",
                       stopped_or(show(bench.debug[start:]) if bench.debug[start:] else
                                  "no DEBUG output"), bench.time_s)
    elif kind == "expect_pin":
        level, how = bench.level(v["pin"])
        if level != v["level"]:
            return Failure(n, kind, f"P{v['pin']} = {v['level']}",
                           f"P{v['pin']} = {level} ({how})", bench.time_s)
    elif kind == "expect_pulse":
        pin = v["pin"]
        before = len(bench.pulses_until_now(pin))

        def next_pulse() -> float:
            pulses = bench.probe.pulses.get(pin, [])
            return or_watched(pulses[before][0] if len(pulses) > before else math.inf)

        found = bench.advance_to_event(deadline, next_pulse)
        lo, hi = v["min_us"], v["max_us"]
        want = f"a PULSOUT on P{pin} of {lo:g}..{hi:g} µs within {step.timeout:g} s"
        got = bench.pulses_until_now(pin)[before:]
        if not got:
            if found:
                return None
            return Failure(n, kind, want, stopped_or(f"no PULSOUT on P{pin}"), bench.time_s)
        t_us, width = got[0]
        if not lo <= width <= hi:
            return Failure(n, kind, want, f"{width:g} µs", t_us / 1e6)
    elif kind == "expect_reached":
        assert bench.world is not None and bench.bot is not None
        within = v["within_cm"] or bench.world.tolerance_cm
        found = bench.advance(
            deadline, lambda: bench.distance_to_target() <= within or interrupted()
        )
        if not found:
            gx, gy = bench.world.target
            return Failure(
                n, kind,
                f"the robot within {within:g} cm of the target ({gx:g}, {gy:g}) within "
                f"{step.timeout:g} s",
                f"{bench.distance_to_target():.1f} cm from it at ({bench.bot.x:.1f}, "
                f"{bench.bot.y:.1f})",
                bench.time_s,
            )  # fmt: skip
    return None


def bench_for(scenario: Scenario) -> Bench:
    """A fresh bench with the scenario's program (and world and robot)."""
    image = load_image(Path(scenario.program))
    world = None
    robot, params = robot_setup("ideal")
    if scenario.world is not None:
        from stampgen.sim.world import load_world

        world = load_world(scenario.world)
        robot, params = robot_setup(scenario.robot)
    return Bench(image, world, robot, params)


def run_scenario(scenario: Scenario) -> Result:
    """Run one scenario (a program that cannot be loaded fails it at step 0)."""
    t0 = time.perf_counter()
    try:
        bench = bench_for(scenario)
    except StampgenError as exc:
        fail = Failure(0, "program", "a program that loads", exc.message, 0.0)
        return Result(scenario.origin, scenario.name, fail, 0, len(scenario.steps), 0.0,
                      time.perf_counter() - t0, b"")
    failure, passed = run_steps(bench, scenario.steps, scenario.fail_debug)
    return Result(scenario.origin, scenario.name, failure, passed, len(scenario.steps),
                  bench.time_s, time.perf_counter() - t0, bench.debug)


def available_cores() -> int:
    """Cores this process may run on (the affinity mask, where there is one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def run_all(scenarios: Sequence[Scenario], jobs: int | None = None) -> list[Result]:
    """Run the scenarios, on a process pool when there are several; results in input order."""
    jobs = min(jobs or available_cores(), len(scenarios))
    if jobs <= 1:
        return [run_scenario(s) for s in scenarios]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(run_scenario, scenarios))


def junit_xml(results: Sequence[Result]) -> str:
    """JUnit XML: one testsuite, one testcase per scenario, its failure line and DEBUG output."""
    import xml.etree.ElementTree as ET

    fails = sum(not r.passed for r in results)
    total = f"{sum(r.wall_s for r in results):.3f}"
    suites = ET.Element("testsuites", name="stampgen test", tests=str(len(results)),
                        failures=str(fails), errors="0", time=total)
    suite = ET.SubElement(suites, "testsuite", name="stampgen scenarios",
                          tests=str(len(results)), failures=str(fails), errors="0",
                          skipped="0", time=total)
    for r in results:
        case = ET.SubElement(suite, "testcase", classname="stampgen.scenario", name=r.name,
                             file=r.origin, time=f"{r.wall_s:.3f}")
        if r.failure is not None:
            line = r.failure.line(r.origin)
            ET.SubElement(case, "failure", message=line, type="ScenarioFailure").text = line
        out = ET.SubElement(case, "system-out")
        out.text = _xml_text(r.debug) + f"\n[{r.virtual_s:.3f} s of virtual time]\n"
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, "unicode") + "\n"


#: the most DEBUG output a JUnit report keeps per scenario (its end)
JUNIT_DEBUG_BYTES = 64 * 1024


def _xml_text(data: bytes) -> str:
    """DEBUG bytes as XML-safe text: CR as a line end, other control bytes as \\xNN; only the
    last JUNIT_DEBUG_BYTES of a long run."""
    out = []
    if len(data) > JUNIT_DEBUG_BYTES:
        out.append(f"[... the first {len(data) - JUNIT_DEBUG_BYTES} bytes left out]\n")
        data = data[-JUNIT_DEBUG_BYTES:]
    for b in data.replace(b"\r\n", b"\n").replace(b"\r", b"\n"):
        out.append(chr(b) if b in (9, 10) or 32 <= b < 127 or b >= 160 else f"\\x{b:02X}")
    return "".join(out)


def scenario_command(
    files: Sequence[str],
    *,
    junit: str | None = None,
    jobs: int | None = None,
    echo: Callable[[str], None],
    echo_err: Callable[[str], None],
) -> int:
    """`stampgen test`: validate every file (exit 2 on any invalid one), run, report; 0 or 1."""
    scenarios, errors = [], []
    for f in files:
        try:
            scenarios.append(load_scenario(f))
        except ScenarioError as exc:
            errors.append(exc.message)
    if errors:
        for e in errors:
            echo_err(f"stampgen: error: {e}")
        return 2
    results = run_all(scenarios, jobs)
    for r in results:
        echo(r.line())
        if r.failure is not None:
            echo(r.failure.line(r.origin))
    if junit:
        from stampgen.files import write_atomic

        write_atomic(junit, junit_xml(results))
    failed = sum(not r.passed for r in results)
    echo(f"{len(results)} scenario{'s' if len(results) != 1 else ''}: "
         f"{len(results) - failed} passed, {failed} failed")
    return 1 if failed else 0

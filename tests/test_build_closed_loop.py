"""The built firmware, tokenized and run on the virtual BS2 driving the simulated Boe-Bot,
does what the float reference model says: it reaches the goal (also one behind it, driving
backwards thanks to the four-quadrant ATN) and follows the host model's path closely."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from stampgen.design.plan import BuildOptions, build
from stampgen.design.reference import simulate
from stampgen.design.robot import DEFAULT_ROBOT
from stampgen.pbasic import tokenize
from stampgen.sim.loop import run_image
from stampgen.sim.telemetry import TelemetryParser
from stampgen.sim.world import load_world


def _run(k1: float, k2: float, goal: tuple[float, float], telemetry: int = 0):  # type: ignore[no-untyped-def]
    world = replace(load_world("square"), waypoints=(goal,), bounds=None)
    b = build(BuildOptions(k1=k1, k2=k2, targets=(goal,), telemetry=telemetry))
    return b, run_image(tokenize(b.source).eeprom, world, max_time_s=40)


@pytest.mark.parametrize(
    ("k1", "k2", "goal", "max_dev_cm"),
    [
        (1, 10, (100, 50), 3.0),  # the paper's main case
        (10, 0, (100, 50), 3.0),  # k2 = 0: alpha held, saturation makes it arrive anyway
        (1, 10, (-60, 0), 8.0),  # straight behind: reverses (a 2-quadrant atan drives away)
        (2, 5, (30, 80), 3.0),
    ],
)
def test_firmware_reaches_the_goal_along_the_reference_path(k1: float, k2: float,
                                                          goal: tuple[float, float],
                                                          max_dev_cm: float) -> None:
    b, r = _run(k1, k2, goal)
    assert r.reason == "end"  # the firmware stopped itself within its stop radius
    assert r.summary.final_error_cm < 3.0 and r.summary.collisions == 0
    period = b.record["timing"]["control_period_ms"] / 1000
    ref = simulate(k1, k2, goals=[goal], duration=30, dt=period,
                   v_max=DEFAULT_ROBOT.v_max_cm_s, stop_radius=1.0)
    assert ref.stopped[0]
    t, x, y, _ = r.arrays()
    sim = np.stack([x, y], axis=1)
    host = np.stack([ref.x[:, 0], ref.y[:, 0]], axis=1)
    gaps = np.min(np.linalg.norm(sim[:, None, :] - host[None, :, :], axis=2), axis=1)
    assert gaps.max() < max_dev_cm


def test_goal_behind_is_approached_never_driven_away_from() -> None:
    # robot.md 2.2: alpha = 180 deg gives v = k1 d cos(alpha) < 0 (it backs up while k2 turns
    # it round); with a two-quadrant atan alpha would be 0 and it would drive off along +x
    _, r = _run(1, 10, (-60, 0))
    t, x, y, _ = r.arrays()
    moving = t > 2.5  # after the start beep
    d = np.hypot(x[moving] + 60, y[moving])
    assert d.max() <= 60.5 and x[moving].max() < 1.0
    assert x[moving][5] < 0  # its first motion is backwards, towards the goal


def test_telemetry_reports_the_dead_reckoned_pose() -> None:
    _, r = _run(1, 10, (100, 50), telemetry=5)
    rows = list(TelemetryParser(pos_per_cm=32).feed(r.debug, t_s=0.0))
    assert len(rows) > 10 and TelemetryParser(pos_per_cm=32).skipped == 0
    last = rows[-1]  # the line sent on arrival: within the stop radius of the goal
    assert np.hypot(last["x_cm"] - 100, last["y_cm"] - 50) <= 1.0
    assert (last["pulse_left"], last["pulse_right"]) == (750, 750)
    t, x, y, _ = r.arrays()
    assert np.hypot(last["x_cm"] - x[-1], last["y_cm"] - y[-1]) < 3.0  # estimate vs truth
    assert all(650 <= row["pulse_left"] <= 850 and 650 <= row["pulse_right"] <= 850
               for row in rows)


@pytest.mark.parametrize(("k1", "k2"), [(1, 10), (10, 0), (1, 3)])
def test_obstacle_avoidance_goes_round_the_can(k1: float, k2: float) -> None:
    # the paper's figure 8 set-up: a can on the straight line from the start to the target
    world = load_world("square_obstacle")
    b = build(BuildOptions(template="obstacle_avoidance", k1=k1, k2=k2,
                           targets=tuple(world.waypoints)))
    r = run_image(tokenize(b.source).eeprom, world, max_time_s=60)
    assert r.reason == "end" and r.summary.collisions == 0
    assert r.summary.min_clearance_cm is not None and r.summary.min_clearance_cm > 0
    assert r.summary.reached and r.summary.final_error_cm < 3.0  # dead reckoning held up


def test_host_model_with_ir_follows_the_avoiding_firmware() -> None:
    # figure 8 compares like with like: the float model sees the can with its own IR headlights
    # and swerves by eq. (5) too, instead of driving straight through it
    from stampgen.sim.commands import firmware_from_record, report

    world = load_world("square_obstacle")
    b = build(BuildOptions(template="obstacle_avoidance", targets=tuple(world.waypoints)))
    fw = firmware_from_record(tokenize(b.source).eeprom, "avoid.bs2", b.record)
    r = run_image(fw.image, world, max_time_s=60)
    out, host = report(fw, world, r, DEFAULT_ROBOT)
    assert host is not None and out["host_max_deviation_cm"] < 4.0  # 1.7 cm when written
    can = world.obstacles[0]
    gap = np.hypot(host[1] - can.cx, host[2] - can.cy) - can.r
    assert gap.min() > 7.0  # the model's body (7 cm radius) never touches the can either


def test_every_path_through_a_pass_takes_as_long() -> None:
    # the AvoidPad PAUSE evens out pass A's branches: measured on the VM
    # with nothing in front (goal seeking) and with an obstacle always seen (avoiding)
    from stampgen.design.vmtiming import measure_passes

    b = build(BuildOptions(template="obstacle_avoidance"))
    pauses = {n: p["pause_ms"] for n, p in b.record["timing"]["passes"].items()}
    image = tokenize(b.source).eeprom
    free = measure_passes(image, ["A", "B"], pauses, ir_level=1)
    seen = measure_passes(image, ["A", "B"], pauses, ir_level=0)
    assert free is not None and seen is not None
    assert abs(free["A"] - seen["A"]) < 0.6  # PAUSE comes in whole ms
    assert abs(free["B"] - seen["B"]) < 1.0


def test_straight_run_utility_drives_the_eq3_distance_and_turns_once() -> None:
    # eq. (3): 51 cm at the table's top speed 16.5 cm/s with 24.6 ms loops = 126 pulses; the
    # simulated robot (same servo model) must end the run 51 cm out, then spin ~360 degrees
    b = build(BuildOptions(template="straight_run", distance_cm=51))
    world = replace(load_world("square"), bounds=None)
    r = run_image(tokenize(b.source).eeprom, world, max_time_s=20, stop_at_rest=False)
    assert r.reason == "end"
    t, x, y, th = r.arrays()
    turning = int(np.argmax(np.abs(th) > 0.01))  # first sample of the spin
    assert x[turning] == pytest.approx(51, abs=1.0) and abs(y[turning]) < 1.0
    assert np.degrees(th[-1]) == pytest.approx(360, abs=8)  # 82 whole pulses, servo lag


def test_telemetry_lines_follow_the_documented_format() -> None:
    from stampgen.design import telemetry

    _, r = _run(1, 10, (100, 50), telemetry=3)
    lines = [ln for ln in r.debug.split(b"\r") if ln]
    assert lines and all(len(ln) + 1 == telemetry.LINE_BYTES for ln in lines)
    first = telemetry.decode(lines[0])
    assert first["x"] >= 0 and 650 <= first["pulse_left"] <= 850
    # hand-made line: x = -1 (FFFF) = -1/32 cm, y = 0x0320 = 800 = 25 cm, 64 brads = 90 deg
    row = telemetry.decode(b"TFFFF032040" + b"2EE" + b"29C" + b"2\r")
    assert (row["x_cm"], row["y_cm"], row["heading_deg"]) == (-1 / 32, 25.0, 90.0)
    assert (row["pulse_left"], row["pulse_right"], row["ir"]) == (750, 668, 2)
    with pytest.raises(ValueError):
        telemetry.decode(b"hello")


def test_a_calibration_file_corrects_for_off_centre_servos() -> None:
    # a robot whose servos stand still at 756 (left) and 746 (right) instead of 750: firmware
    # for the nominal robot veers off; firmware built with those centres reaches the target
    from stampgen.design.robot import robot_from_mapping
    from stampgen.sim.robot import RobotParams

    world = load_world("square")
    params = RobotParams(trim_left=6, trim_right=-4)
    measured = robot_from_mapping({"servo": {"left": {"center": 756},
                                             "right": {"center": 746}}}, source="bot.toml")
    errors = []
    for robot in (DEFAULT_ROBOT, measured):
        b = build(BuildOptions(robot=robot, targets=tuple(world.waypoints)))
        r = run_image(tokenize(b.source).eeprom, world, max_time_s=60, params=params,
                      robot=DEFAULT_ROBOT)
        errors.append(r.summary.final_error_cm)
    assert errors[0] > 10 and errors[1] < 3

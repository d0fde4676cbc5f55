"""Issue 11 section 3: dead reckoning that rounds, the DistCap law in the float model and sweep,
solid obstacles, and the 180-degree tie. Each test failed before its fix (numbers in comments).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from stampgen.cli import main
from stampgen.design.plan import gain_grid
from stampgen.design.reference import simulate
from stampgen.design.robot import DEFAULT_ROBOT
from stampgen.sim.firmware import build_firmware, control_period_s
from stampgen.sim.geometry import Circle, Polygon
from stampgen.sim.loop import run_image
from stampgen.sim.metrics import path_deviation
from stampgen.sim.sweep import host_trajectory, sweep
from stampgen.sim.world import Bounds, Pose, World, load_world
from stampgen.vm.emulate import load_program

CORPUS = Path(__file__).resolve().parents[1].parent / "shared" / "corpus"
FORWARD = str(CORPUS / "boebot_forward.json")  # RBB's 122-loop full-speed forward run


def _mission(*goals: tuple[float, float]) -> float:
    world = World(name="mission", start=Pose(0.0, 0.0, 0.0), waypoints=goals, tolerance_cm=5.0)
    fw = build_firmware(1.0, 10.0, world)
    return run_image(fw.image, world, max_time_s=120.0).summary.final_error_cm


@pytest.mark.parametrize(
    ("goals", "before_cm"),
    [
        (((250.0, 433.0),), 8.5),  # 5 m at 60 degrees
        (((303.1, 175.0), (128.1, 478.1)), 8.5),  # 7 m: 3.5 m at 30 degrees, then 3.5 m at 120
    ],
)
def test_ideal_robot_long_missions_end_within_5_cm(
    goals: tuple[tuple[float, float], ...], before_cm: float
) -> None:
    """Byte dead-reckoning tables (0.13 cm/s), truncation and a fixed pass length missed these
    by `before_cm`; the firmware now ends within 5 cm of the goal on the ideal robot."""
    assert _mission(*goals) < 5.0


def test_dead_reckoning_tables_resolve_the_servo_curve() -> None:
    """The speed tables are words of peak / 2032 cm/s: each within half a unit of the model."""
    fw = build_firmware(1.0, 10.0, load_world("square"))
    tables = fw.record["tables"]
    unit = tables["dead_reckoning_unit_cm_s"]
    assert unit == pytest.approx(DEFAULT_ROBOT.v_max_cm_s / 2032, rel=0.02)
    assert max(abs(u) for u in tables["left_speed_units"]) == 2032
    for side in ("left", "right"):
        model = DEFAULT_ROBOT.wheel_speed(side, tables[f"{side}_pulse"])
        units = tables[f"{side}_speed_units"]
        assert len(units) == len(model) > 100
        for u, m in zip(units, model, strict=True):
            assert abs(u * unit - m) <= unit / 2 + 1e-12  # 0.004 cm/s (bytes: 0.065)


def test_goal_straight_behind_both_turn_clockwise() -> None:
    """Alpha = 180 degrees exactly: the firmware's signed byte says -128 brads (clockwise); the
    float model's atan2 said +pi and turned the other way (theta > 0 after 0.2 s)."""
    tr = simulate(1.0, 10.0, start=(0, 0, 0), goals=[(-100.0, 0.0)], duration=0.5, dt=0.0456,
                  wheelbase=10.6, v_max=DEFAULT_ROBOT.v_max_cm_s)
    assert tr.theta[5, 0] < -0.2
    world = World(name="behind", start=Pose(0.0, 0.0, 0.0), waypoints=((-100.0, 0.0),))
    fw = build_firmware(1.0, 10.0, world)
    result = run_image(fw.image, world, max_time_s=3.0)  # 2 s of start-up beep first
    assert result.samples[-1].theta < -0.2


def test_float_model_caps_d_like_the_firmware() -> None:
    """k1 = 100: the firmware's DistCap is 20.5 cm, so v = k1 min(d, 20.5) cos(alpha) bends the
    path. The uncapped float model was 135 cm from the firmware's path; the capped one < 5."""
    caps, refused = gain_grid([1.0, 10.0, 100.0], [0.0])
    assert caps.tolist() == pytest.approx([65528 / 32, 6552 / 32, 655 / 32])
    assert not refused.any()
    world = World(name="cap", start=Pose(0.0, 0.0, math.radians(60)), waypoints=((300.0, 0.0),))
    fw = build_firmware(100.0, 0.0, world)
    result = run_image(fw.image, world, max_time_s=60.0)
    _, x, y, _ = result.arrays()
    period = control_period_s(fw.record)
    assert period is not None
    capped = host_trajectory(100.0, 0.0, world, duration_s=result.virtual_s, period_s=period)
    free = host_trajectory(100.0, 0.0, world, duration_s=result.virtual_s, period_s=period,
                           dist_cap_cm=1e9)
    assert path_deviation(x, y, capped[1], capped[2]) < 5.0
    assert path_deviation(x, y, free[1], free[2]) > 50.0


def test_sweep_does_not_rank_gains_build_refuses() -> None:
    """(k1, k2) = (100, 100): the turning term overflows 16 bits and build refuses it."""
    code = CliRunner().invoke(main, ["build", "--k1", "100", "--k2", "100", "-o", "/nonexistent"])
    assert code.exit_code == 2 and "overflow 16 bits" in code.stderr
    result = sweep([1.0, 100.0], [10.0, 100.0], load_world("square"), duration_s=20.0,
                   period_s=0.0456)
    assert result.refused is not None
    assert result.refused.tolist() == [[False, False], [False, True]]
    assert (100.0, 100.0) not in [(a, b) for a, b, _ in result.ranked()]
    assert bool(result.reached[1, 1])  # the float model alone gets there: it used to rank


def test_sweep_json_counts_refused_pairs() -> None:
    out = CliRunner().invoke(main, ["sweep", "--k1", "100", "--k2", "90:100:2", "--json",
                                    "--max-time", "10"])
    assert out.exit_code == 0, out.stderr
    assert json.loads(out.stdout)["refused_by_build"] == 1


@pytest.mark.parametrize(
    ("shape", "stop_x"),
    [(Circle(40.0, 0.0, 8.0), 25.0), (Polygon(((30, -20), (40, -20), (40, 20), (30, 20))), 23.0)],
)
def test_obstacles_are_solid(shape: Circle | Polygon, stop_x: float) -> None:
    """Full speed into a can / a box: the body (radius 7 cm) stops against it (it used to drive
    through to x = 50 cm); one collision, and the overlap reported."""
    world = World(name="wall", start=Pose(0.0, 0.0, 0.0), waypoints=((100.0, 0.0),),
                  obstacles=(shape,))
    result = run_image(load_program(FORWARD), world, max_time_s=10.0)
    assert result.bot.x == pytest.approx(stop_x, abs=0.05)
    from stampgen.sim.geometry import distance_to_shape

    assert min(distance_to_shape(s.x, s.y, shape) for s in result.samples) >= 7.0 - 1e-6
    assert result.summary.collisions == 1 and result.summary.min_clearance_cm < 0


def test_walls_are_solid_and_reached_means_no_collision() -> None:
    """A target just in front of a wall: the robot gets within tolerance but hits the wall, so
    it did not reach it (the same rule as sweep's success)."""
    world = World(name="walled", start=Pose(0.0, 0.0, 0.0), waypoints=((20.0, 0.0),),
                  tolerance_cm=5.0, bounds=Bounds(-30.0, -30.0, 30.0, 30.0, walls=True))
    result = run_image(load_program(FORWARD), world, max_time_s=10.0)
    assert result.bot.x == pytest.approx(23.0, abs=0.05)
    s = result.summary
    assert s.final_error_cm <= 5.0 and s.collisions == 1 and s.reached is False

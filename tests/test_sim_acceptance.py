"""Acceptance: the paper's figures 6-8 reproduced by the generated firmware in closed loop.

Each case builds the firmware with `stampgen build`'s code for the bundled world's target (as
seen from its start pose), tokenizes it, and runs the exact EEPROM image on the virtual BS2
driving the simulated Boe-Bot. The host float model (design.reference) is the yardstick.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stampgen.sim.commands import build_firmware, control_period_s
from stampgen.sim.loop import SimResult, run_image
from stampgen.sim.metrics import path_deviation
from stampgen.sim.sweep import host_trajectory
from stampgen.sim.world import World, load_world


def closed_loop(k1: float, k2: float, world: World) -> tuple[SimResult, float]:
    """Run the built firmware; return the result and the firmware's control period (s)."""
    fw = build_firmware(k1, k2, world)
    period = control_period_s(fw.record)
    assert period is not None
    return run_image(fw.image, world, max_time_s=60.0), period


def bearing_deg(world: World, result: SimResult) -> tuple[np.ndarray, np.ndarray]:
    """α = bearing of the target seen from the robot (deg, wrapped) and the distance d, per row."""
    _, x, y, th = result.arrays()
    gx, gy = world.target
    alpha = np.degrees(np.arctan2(gy - y, gx - x) - th)
    return (alpha + 180.0) % 360.0 - 180.0, np.hypot(gx - x, gy - y)


def test_figure6_reaches_target_on_the_float_models_path() -> None:
    """k1 = 1, k2 = 10: within 3 cm of the target, within 5 cm of the float model's path."""
    world = load_world("square")
    result, period = closed_loop(1.0, 10.0, world)
    s = result.summary
    assert s.reached and s.final_error_cm <= 3.0
    assert s.collisions == 0
    _, hx, hy = host_trajectory(1.0, 10.0, world, period_s=period, stop_radius_cm=2.0)
    _, x, y, _ = result.arrays()
    assert path_deviation(x, y, hx, hy) <= 5.0
    # k2 = 10 turns the bearing error away in ~0.1 s (robot.md §2.2): once moving, the robot
    # points at the target (saturation and the 1.4° brad make "0" a few degrees)
    alpha, d = bearing_deg(world, result)
    moving = np.nonzero(d < 0.9 * math.hypot(*world.to_robot_frame(world.target)))[0]
    assert np.abs(alpha[moving[0] : moving[0] + 100]).max() < 8.0


def test_figure7_k2_zero_keeps_the_bearing_and_spirals_in() -> None:
    """k1 = 10, k2 = 0: α̇ = -k2 α = 0, so α stays at α0 and the path is a logarithmic spiral.

    robot.md §2.2: with the paper's law v = k1 d cos α, ω = k2 α + k1 sin α cos α, the closed
    loop gives α̇ = -k2 α exactly; with k2 = 0 the bearing of the target never changes. Seen
    from a constant bearing α0 the target is approached on a log spiral, whose length from
    distance d0 down to d is (d0 - d) / cos α0. Here α0 = atan2(50, 100) = 26.57°, so the path
    is 1/cos α0 = 1.118 times the straight distance, and the robot still arrives (cos α0 ≠ 0).
    Saturation scales v and ω together, so it changes the speed along the spiral, not its shape.
    """
    world = load_world("square")
    result, _ = closed_loop(10.0, 0.0, world)
    alpha0 = math.degrees(math.atan2(50.0, 100.0))
    alpha, d = bearing_deg(world, result)
    # α drifts by a few degrees on the way in: brads are 1.4°, SIN·COS is quantized, and the
    # dead reckoning runs one control period ahead of the wheels it describes. Within 30 cm of
    # the goal those offsets grow as 1/d, so the check stops there.
    far = d > 30.0
    assert far.sum() > 100
    assert np.abs(alpha[far] - alpha0).max() < 6.0
    s = result.summary
    assert s.reached
    d0 = math.hypot(100.0, 50.0)
    spiral = (d0 - s.final_error_cm) / math.cos(math.radians(alpha0))
    assert s.path_length_cm == pytest.approx(spiral, rel=0.03)
    # the straight-line firmware (k2 = 10) covers the distance on a much shorter path
    straight, _ = closed_loop(1.0, 10.0, world)
    assert straight.summary.path_length_cm < s.path_length_cm - 8.0


def test_figure8_goes_around_the_obstacle() -> None:
    """Obstacle avoidance (eq. 5, f_r = 100 cm, d = 5 cm): reaches the target, never touches.

    This needs dead reckoning that stays right through the swerves: every branch of a pass
    must take the time the firmware's constants assume (a first version whose IR branch ran
    5 ms short drifted 18° off and grazed the can; the simulator's telemetry track showed it).
    """
    world = load_world("square_obstacle")
    result, _ = closed_loop(1.0, 10.0, world)
    s = result.summary
    assert any(row.ir_left == 0 or row.ir_right == 0 for row in result.samples)  # it saw the can
    assert s.collisions == 0 and s.min_clearance_cm is not None and s.min_clearance_cm > 0
    assert s.reached


def test_waypoint_tour_in_the_walled_box() -> None:
    """Three waypoints around a box: every corner passed in order, the last one reached."""
    world = load_world("waypoints_box")
    fw = build_firmware(1.0, 10.0, world, template="path_following")
    result = run_image(fw.image, world, max_time_s=60.0)
    s = result.summary
    assert s.reached and s.collisions == 0
    _, x, y, _ = result.arrays()
    # passing a waypoint means coming within the firmware's 5 cm waypoint radius of it
    passed = [int(np.argmin(np.hypot(x - wx, y - wy))) for wx, wy in world.waypoints]
    assert passed == sorted(passed)
    for (wx, wy), k in zip(world.waypoints, passed, strict=True):
        assert math.hypot(x[k] - wx, y[k] - wy) < 6.0

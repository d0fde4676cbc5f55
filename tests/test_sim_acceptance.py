"""Acceptance: the paper's figures 6-8 reproduced by the generated firmware in closed loop.

Each case builds the firmware with `stampgen build`'s code for the bundled world's target (as
seen from its start pose), tokenizes it, and runs the exact EEPROM image on the virtual BS2
driving the simulated Boe-Bot. The host float model (design.reference) is the yardstick.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stampgen.design.reference import simulate
from stampgen.design.robot import DEFAULT_ROBOT
from stampgen.sim.firmware import build_firmware, control_period_s
from stampgen.sim.loop import SimResult, run_image
from stampgen.sim.metrics import path_deviation
from stampgen.sim.robot import RobotParams
from stampgen.sim.sweep import host_trajectory, model_args
from stampgen.sim.world import Pose, World, load_world

#: the wheel lag the firmware knows nothing about, over robot.md §4.2's range (30-150 ms):
#: the figures must not depend on the simulator's default 60 ms
LAGS = (0.03, 0.06, 0.15)


def closed_loop(
    k1: float, k2: float, world: World, tau_s: float = 0.06, template: str | None = None
) -> tuple[SimResult, float]:
    """Run the built firmware; return the result and the firmware's control period (s)."""
    fw = build_firmware(k1, k2, world, template=template)
    period = control_period_s(fw.record)
    assert period is not None
    return run_image(fw.image, world, max_time_s=60.0, params=RobotParams(tau_s=tau_s)), period


def bearing_deg(world: World, result: SimResult) -> tuple[np.ndarray, np.ndarray]:
    """α = bearing of the target seen from the robot (deg, wrapped) and the distance d, per row."""
    _, x, y, th = result.arrays()
    gx, gy = world.target
    alpha = np.degrees(np.arctan2(gy - y, gx - x) - th)
    return (alpha + 180.0) % 360.0 - 180.0, np.hypot(gx - x, gy - y)


@pytest.mark.parametrize("tau_s", LAGS)
def test_figure6_reaches_target_on_the_float_models_path(tau_s: float) -> None:
    """k1 = 1, k2 = 10: within 3 cm of the target, within 5 cm of the float model's path.

    (Measured: 1.4 cm from the target and 1.1-1.2 cm from the float model's path over the
    whole lag range.)
    """
    world = load_world("square")
    result, period = closed_loop(1.0, 10.0, world, tau_s)
    s = result.summary
    assert s.reached and s.final_error_cm <= 3.0
    assert s.collisions == 0
    _, hx, hy = host_trajectory(1.0, 10.0, world, period_s=period, stop_radius_cm=2.0)
    _, x, y, _ = result.arrays()
    assert path_deviation(x, y, hx, hy) <= 5.0
    # The bearing: not e^(-k2 t) here, because the wheels saturate at once (v = k1 d is 112
    # cm/s at the start) and the firmware scales v and ω by one factor s < 1 (robot.md §2.3).
    # Then α̇ = -s k2 α and ḋ = -s k1 d cos²α, so s drops out against the distance:
    # d ln α / d ln d = k2 / (k1 cos²α). From α0 = 26.57° at d0 = 111.8 cm this predicts 7.9° at
    # 100 cm, 2.7° at 90 cm, 0.8° at 80 cm. The firmware follows it to within 2 brads (2.8°: its
    # bearing and heading are whole brads; measured 1.5-1.7°), the float model to 0.5°.
    alpha, d = bearing_deg(world, result)
    d0 = math.hypot(100.0, 50.0)
    span = (d < d0 - 0.5) & (d > 30.0)
    assert span.sum() > 100
    law = bearing_law_deg(d[span], math.atan2(50.0, 100.0), d0, k1=1.0, k2=10.0)
    assert np.abs(alpha[span] - law).max() < 2.8
    host = simulate(1.0, 10.0, **model_args(world, 60.0, period, DEFAULT_ROBOT, 1.0))
    hx, hy, hth = host.x[:, 0], host.y[:, 0], host.theta[:, 0]
    h_alpha = np.degrees(np.arctan2(50.0 - hy, 100.0 - hx) - hth)
    h_d = np.hypot(100.0 - hx, 50.0 - hy)
    h_span = (h_d < d0 - 0.5) & (h_d > 30.0)
    law = bearing_law_deg(h_d[h_span], math.atan2(50.0, 100.0), d0, k1=1.0, k2=10.0)
    assert np.abs(h_alpha[h_span] - law).max() < 0.5


def bearing_law_deg(
    d: np.ndarray, alpha0: float, d0: float, *, k1: float, k2: float, steps: int = 4000
) -> np.ndarray:
    """α (deg) at each distance d by d ln α / d ln d = k2 / (k1 cos²α), from α0 (rad) at d0.

    (α̇ = -k2 α and ḋ = -k1 d cos²α of robot.md §2.2, both times the same saturation factor,
    divided.) Integrated in ln d with small explicit steps, all distances at once.
    """
    a = np.full(d.shape, alpha0)
    h = (np.log(d) - math.log(d0)) / steps
    for _ in range(steps):
        a = a * np.exp(k2 / (k1 * np.cos(a) ** 2) * h)
    return np.degrees(a)


def test_figure7_k2_zero_keeps_the_bearing_and_spirals_in() -> None:
    """k1 = 10, k2 = 0: α̇ = -k2 α = 0, so α stays at α0 and the path is a logarithmic spiral.

    robot.md §2.2: with the paper's law v = k1 d cos α, ω = k2 α + k1 sin α cos α, the closed
    loop gives α̇ = -k2 α exactly; with k2 = 0 the bearing of the target never changes (§4.4:
    "a sharp check that the firmware computes ω = k2 α + k1 sin α cos α"). Seen from a constant
    bearing α0 the target is approached on a log spiral, whose length from distance d0 down to
    d is (d0 - d) / cos α0. Here α0 = atan2(50, 100) = 26.57°, so the path is 1/cos α0 = 1.118
    times the straight distance, and the robot still arrives (cos α0 ≠ 0). Saturation scales v
    and ω together, so it changes the speed along the spiral, not its shape.
    """
    world = load_world("square")
    result, period = closed_loop(10.0, 0.0, world)
    alpha0 = math.degrees(math.atan2(50.0, 100.0))
    # the float model (same saturation, same control period) holds α to a fraction of a degree
    # until the last 30 cm: k1 T = 0.46 is not small, but saturation makes the step k1 s T tiny
    host = simulate(10.0, 0.0, **model_args(world, 60.0, period, DEFAULT_ROBOT, 1.0))
    hx, hy, hth = host.x[:, 0], host.y[:, 0], host.theta[:, 0]
    gx, gy = world.target
    host_alpha = np.degrees(np.arctan2(gy - hy, gx - hx) - hth)
    host_far = np.hypot(gx - hx, gy - hy) > 30.0
    assert np.abs(host_alpha[host_far] - alpha0).max() < 0.5
    # The firmware holds α too: its wheel scaling (v ± w times VMax / the faster wheel) rounds
    # the slower wheel's speed level to nearest. (With a truncating division it rounded it
    # down, always turning a little more than the law asks: α drifted down steadily, 4.5° by
    # 30 cm, and the path came out 1.6 % shorter than the spiral.) Measured now: within 0.6°
    # of α0 down to 40 cm, 1.4-1.5° at 30 cm. That rest is dead reckoning, not the law: the
    # firmware's own estimate of α stays within 1.3° of α0 down to 10 cm, but its estimate
    # of the position is 1-2 cm off by then (even without wheel lag), which seen from the
    # target turns the true bearing by about that error / d. It grows as 1/d, so the check
    # stops at 30 cm.
    alpha, d = bearing_deg(world, result)
    far = d > 30.0
    assert far.sum() > 100
    assert np.abs(alpha[far] - alpha0).max() < 2.0
    s = result.summary
    assert s.reached
    d0 = math.hypot(100.0, 50.0)
    # the path length down to 30 cm is the spiral's (measured: 0.25 % short)
    at30 = int(np.argmax(~far))  # the first row within 30 cm
    _, x, y, _ = result.arrays()
    travelled = np.hypot(np.diff(x[: at30 + 1]), np.diff(y[: at30 + 1])).sum()
    spiral = (d0 - d[at30]) / math.cos(math.radians(alpha0))
    assert travelled == pytest.approx(spiral, rel=0.01)
    # and all the way in: it passes within 0.5-0.7 cm of the target, then stops where its own
    # estimate is within 1 cm, 1.4 cm off in truth (measured: 1.5 % longer than the spiral to
    # that final distance)
    spiral = (d0 - s.final_error_cm) / math.cos(math.radians(alpha0))
    assert s.path_length_cm == pytest.approx(spiral, rel=0.03)
    # the straight-line firmware (k2 = 10) covers the distance on a much shorter path
    straight, _ = closed_loop(1.0, 10.0, world)
    assert straight.summary.path_length_cm < s.path_length_cm - 8.0


def test_figure7_k2_zero_goal_abeam_never_moves_goal_behind_backs_in() -> None:
    """The same analysis at the two bearings it singles out (robot.md §2.2):

    * α0 = ±90°: cos α0 = 0 makes v = k1 d cos α = 0 and ω = k1 sin α cos α = 0, and k2 = 0
      adds nothing: the robot never moves ("α0 = ±90° never arrives");
    * α0 = 180° (goal straight behind): v < 0 and sin α = 0, so it backs straight in; a
      2-quadrant arctangent would see α = 0 and drive away.
    """
    for goal in ((0.0, 60.0), (0.0, -60.0)):
        world = World(name="abeam", start=Pose(0.0, 0.0, 0.0), waypoints=(goal,))
        fw = build_firmware(10.0, 0.0, world)
        result = run_image(fw.image, world, max_time_s=20.0)
        assert result.summary.path_length_cm == 0.0 and not result.summary.reached
        assert {(r.left_width, r.right_width) for r in result.samples[1:]} == {(750.0, 750.0)}
    world = World(name="behind", start=Pose(0.0, 0.0, 0.0), waypoints=((-100.0, 0.0),))
    result = run_image(build_firmware(10.0, 0.0, world).image, world, max_time_s=20.0)
    _, x, y, th = result.arrays()
    assert result.summary.reached
    assert np.all(np.diff(x) <= 1e-9)  # only ever backwards along -x...
    assert np.abs(y).max() < 1.0 and np.degrees(np.abs(th)).max() < 1.0  # ...facing +x


@pytest.mark.parametrize("tau_s", LAGS)
def test_figure8_goes_around_the_obstacle(tau_s: float) -> None:
    """Obstacle avoidance (eq. 5, f_r = 100 cm, d = 5 cm): reaches the target, never touches.

    This needs dead reckoning that stays right through the swerves: every branch of a pass
    must take the time the firmware's constants assume (a first version whose IR branch ran
    5 ms short drifted 18° off and grazed the can; the simulator's telemetry track showed it).
    (Measured: the body passes the can 2.2-3.4 cm clear and ends 1.1-1.8 cm from the target
    over the lag range.)
    """
    world = load_world("square_obstacle")
    result, _ = closed_loop(1.0, 10.0, world, tau_s)
    s = result.summary
    assert any(row.ir_left == 0 or row.ir_right == 0 for row in result.samples)  # it saw the can
    assert s.collisions == 0 and s.min_clearance_cm is not None and s.min_clearance_cm > 1.0
    assert s.reached


def test_figure8_the_can_is_really_in_the_way() -> None:
    """The control experiment: the same gains without avoidance drive into the can."""
    world = load_world("square_obstacle")
    result, _ = closed_loop(1.0, 10.0, world, template="path_following")
    assert result.summary.collisions >= 1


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

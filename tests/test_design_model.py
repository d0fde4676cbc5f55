"""The Boe-Bot model, the float control laws and the host reference model (stampgen.design)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from stampgen.design import control
from stampgen.design.reference import Avoidance, IrHeadlights, ir_sees, simulate
from stampgen.design.robot import DEFAULT_ROBOT, CalibrationError, load_calibration
from stampgen.errors import UsageError

CM_PER_REV = math.pi * 6.7  # 21.049 cm per wheel turn with the default 6.7 cm wheel


# ---- robot model ---------------------------------------------------------------------------

def test_default_top_speed_from_the_servo_fit() -> None:
    # 850 is 100 units forward of 750 for the left servo; the dead band (2) comes off first:
    # 48 rpm * tanh(98 / 35) = 47.646 rpm; * 21.049 cm / 60 s = 16.715 cm/s.
    expected = 48 * math.tanh(98 / 35) * CM_PER_REV / 60
    assert DEFAULT_ROBOT.v_max_cm_s == pytest.approx(expected, rel=1e-9)
    assert expected == pytest.approx(16.715, abs=1e-3)
    # spinning in place, both wheels opposite: w = 2 v / L = 2 * 16.715 / 10.6 = 3.154 rad/s
    assert DEFAULT_ROBOT.w_max_rad_s == pytest.approx(2 * expected / 10.6)


def test_servos_are_mirrored_and_stop_at_750() -> None:
    r = DEFAULT_ROBOT
    assert r.wheel_speed("left", 750) == 0 and r.wheel_speed("right", 750) == 0
    # RBB "forward": PULSOUT 13, 850 (left) with PULSOUT 12, 650 (right): both wheels forward
    assert r.wheel_speed("left", 850) == pytest.approx(r.wheel_speed("right", 650))
    assert r.wheel_speed("left", 850) > 0 and r.wheel_speed("left", 650) < 0
    # inside the +-2 unit dead band the wheel does not turn
    assert r.wheel_speed("left", [748, 752]).tolist() == [0.0, 0.0]
    # one unit past the dead band: 48 * tanh(1/35) rpm = 1.3710 rpm = 0.4810 cm/s
    assert r.wheel_speed("left", 753) == pytest.approx(48 * math.tanh(1 / 35) * CM_PER_REV / 60)


def test_speed_to_pulse_is_the_inverse_monotone_and_clipped() -> None:
    r = DEFAULT_ROBOT
    speeds = np.linspace(-16.5, 16.5, 67)
    for side in ("left", "right"):
        p = r.pulse_for_speed(side, speeds)
        assert np.allclose(r.wheel_speed(side, p), speeds, atol=0.02)
        steps = np.diff(p) if side == "left" else -np.diff(p)
        assert np.all(steps > 0)  # strictly monotone outside the dead band
    # beyond what the servo can do the width sits at the window edge
    assert r.pulse_for_speed("left", [50, -50]).tolist() == [850, 650]
    assert r.pulse_for_speed("right", [50, -50]).tolist() == [650, 850]
    # 10 cm/s forward on the left servo: tanh^-1(10*60/(21.049*48)) * 35 + 2 above 750
    want = 750 + 2 + 35 * math.atanh(10 * 60 / (CM_PER_REV * 48))
    assert float(r.pulse_for_speed("left", 10.0)) == pytest.approx(want, abs=0.01)


def test_calibration_toml_overrides_and_measured_points(tmp_path: Path) -> None:
    f = tmp_path / "bot.toml"
    f.write_text(
        "[robot]\nwheelbase_cm = 10.0\n"
        "[servo.left]\ncenter = 745\nrpm_max = 50\n"
        "[servo.right]\npoints = [[650, 40.0], [750, 0.0], [850, -40.0]]\n"
        "[timing]\nt_exe_ms = 9.5\n"
    )
    r = load_calibration(f)
    assert r.wheelbase_cm == 10.0 and r.t_exe_ms == 9.5
    assert r.left.center == 745 and r.wheel_speed("left", 745) == 0
    # measured right servo: linear between the points, 700 -> 20 rpm forward
    assert float(r.wheel_speed("right", 700)) == pytest.approx(20 * CM_PER_REV / 60)
    assert float(r.pulse_for_speed("right", 20 * CM_PER_REV / 60)) == pytest.approx(700, abs=0.2)


def test_calibration_json_is_accepted(tmp_path: Path) -> None:
    f = tmp_path / "bot.json"
    f.write_text(json.dumps({"robot": {"wheel_diameter_cm": 6.5}}))
    assert load_calibration(f).wheel_diameter_cm == 6.5


@pytest.mark.parametrize(
    ("name", "text", "needle"),
    [
        ("bad.toml", "[robot\n", "not valid TOML"),
        ("bad.json", '{"robot": {"wheelbase_cm": }}', "bad.json:1:"),
        ("u.toml", "[robot]\nwheel_base = 10\n", "unknown key 'wheel_base'"),
        ("r.toml", "[robot]\nwheelbase_cm = -3\n",
         "robot.wheelbase_cm: must be a number in [5, 30]"),
        ("n.json", '{"robot": {"wheelbase_cm": NaN}}', "wheelbase_cm: must be a number"),
        ("s.toml", '[servo.left]\nrpm_max = "fast"\n', "servo.left.rpm_max"),
        ("m.toml", "[servo.left]\npoints = [[650, -40.0], [750, 10.0], [850, 5.0]]\n",
         "monotone"),
        ("o.toml", "[servo.left]\npoints = [[650, 1.0], [750, 2.0], [850, 5.0]]\n",
         "both directions"),
    ],
)
def test_calibration_errors_name_file_key_and_range(tmp_path: Path, name: str, text: str,
                                                    needle: str) -> None:
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(CalibrationError) as info:
        load_calibration(f)
    assert needle in info.value.message
    assert str(f) in info.value.message


def test_missing_calibration_file(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="nope.toml: no such file$"):
        load_calibration(tmp_path / "nope.toml")


# ---- control laws --------------------------------------------------------------------------

def test_goal_behind_needs_the_four_quadrant_arctangent() -> None:
    # goal 100 cm straight behind a robot facing +x
    d, a4 = control.polar_errors(0, 0, 0, -100, 0)
    _, a2 = control.polar_errors(0, 0, 0, -100, 0, quadrants=2)
    assert d == 100 and abs(a4) == pytest.approx(math.pi) and a2 == 0
    v4, _ = control.path_following(d, a4, 1, 10)
    v2, _ = control.path_following(d, a2, 1, 10)
    assert v4 == pytest.approx(-100)  # drives backwards towards the goal
    assert v2 == pytest.approx(100)  # drives away


def test_path_following_values() -> None:
    # alpha = 30 deg, d = 50: v = 1*50*cos30 = 43.30, w = 10*0.5236 + 1*0.5*0.8660 = 5.669
    v, w = control.path_following(50, math.radians(30), 1, 10)
    assert v == pytest.approx(43.3013, abs=1e-4)
    assert w == pytest.approx(10 * math.radians(30) + 0.5 * math.sqrt(3) / 2, abs=1e-9)


def test_avoidance_paper_numbers() -> None:
    # robot.md 2.3: f_r = 100, d = 5 -> d_r = sqrt(10025) = 100.125, beta = atan(100/100.125)
    # = 44.964 deg; k1=1, k2=10: v = 100.125 cos(beta) = 70.8, w = 10 beta + sin cos = 8.35
    beta = control.avoidance_angle(100, 5)
    assert math.degrees(beta) == pytest.approx(44.964, abs=1e-3)
    v, w = control.avoidance(100, 5, 1, 10)
    assert v == pytest.approx(70.8, abs=0.05) and w == pytest.approx(8.35, abs=0.01)
    _, w_right = control.avoidance(100, 5, 1, 10, side=-1)
    assert w_right == pytest.approx(-w)
    v10, w10 = control.avoidance(100, 5, 10, 0)
    assert v10 == pytest.approx(708, abs=0.5) and w10 == pytest.approx(5.0, abs=0.01)


def test_wheel_speeds_and_saturation_keep_the_curvature() -> None:
    vl, vr = control.wheel_speeds(70.8, 8.35, 10.6)
    assert (vl, vr) == (pytest.approx(70.8 - 8.35 * 5.3), pytest.approx(70.8 + 8.35 * 5.3))
    v, w = control.unicycle(vl, vr, 10.6)
    assert (v, w) == (pytest.approx(70.8), pytest.approx(8.35))
    sl, sr = control.saturate(vl, vr, 16.7)
    assert max(abs(sl), abs(sr)) == pytest.approx(16.7)
    assert sl / sr == pytest.approx(vl / vr)  # same curvature, now feasible
    assert control.saturate(3.0, -4.0, 16.7) == (3.0, -4.0)  # within limits: untouched


# ---- host reference model ------------------------------------------------------------------

def test_k1_1_k2_10_reaches_the_target_within_1cm() -> None:
    ideal = simulate(1, 10, goals=[(100, 50)], duration=20)
    assert ideal.distance[0] < 1.0 and ideal.arrived[0]
    # with the Boe-Bot's saturation it is slower (16.7 cm/s top speed) but still arrives
    sat = simulate(1, 10, goals=[(100, 50)], duration=30, v_max=DEFAULT_ROBOT.v_max_cm_s)
    assert sat.distance[0] < 1.0
    assert sat.t_arrive[0] > 111.8 / DEFAULT_ROBOT.v_max_cm_s  # cannot beat the straight line


def test_bearing_decays_as_exp_minus_k2_t() -> None:
    tr = simulate(1, 10, goals=[(100, 50)], duration=0.3, dt=0.001)
    _, alpha = control.polar_errors(tr.x[:, 0], tr.y[:, 0], tr.theta[:, 0], 100, 50)
    a0 = math.atan2(50, 100)
    assert np.allclose(alpha, a0 * np.exp(-10 * tr.t), atol=2e-3 * a0)


def test_k2_zero_keeps_the_bearing_and_spirals_in() -> None:
    # robot.md 2.2: alpha' = -k2 alpha = 0 so alpha stays alpha0; d' = -k1 d cos^2(alpha0)
    a0 = math.radians(60)
    start = (0.0, 0.0, -a0)  # goal on the x axis, seen 60 degrees to the left
    tr = simulate(1, 0, start=start, goals=[(100, 0)], duration=3, dt=0.001)
    _, alpha = control.polar_errors(tr.x[:, 0], tr.y[:, 0], tr.theta[:, 0], 100, 0)
    assert np.allclose(alpha, a0, atol=1e-3)
    d = np.hypot(100 - tr.x[:, 0], tr.y[:, 0])
    assert np.allclose(d, 100 * np.exp(-math.cos(a0) ** 2 * tr.t), rtol=2e-3)
    # alpha0 = 90 degrees: v = k1 d cos(alpha) = 0 and w = 0: the robot never moves
    still = simulate(10, 0, start=(0.0, 0.0, -math.pi / 2), goals=[(100, 0)], duration=5)
    assert still.distance[0] == pytest.approx(100) and not still.arrived[0]


def test_goal_behind_two_quadrant_drives_away() -> None:
    four = simulate(1, 10, goals=[(-100, 0)], duration=20)
    two = simulate(1, 10, goals=[(-100, 0)], duration=5, quadrants=2)
    assert four.distance[0] < 1.0
    assert two.distance[0] > 1000  # robot.md: 100 -> 1.4e4 cm in 5 s


def test_vectorised_runs_equal_single_runs() -> None:
    k1 = np.array([1.0, 10.0, 0.5])
    k2 = np.array([10.0, 0.0, 3.0])
    starts = np.array([[0, 0, 0], [10, -20, 1.0], [0, 0, math.pi]])
    batch = simulate(k1, k2, start=starts, goals=[(100, 50)], duration=5, v_max=16.7)
    for i in range(3):
        one = simulate(k1[i], k2[i], start=starts[i], goals=[(100, 50)], duration=5, v_max=16.7)
        assert np.allclose(batch.x[:, i], one.x[:, 0]) and np.allclose(batch.final[i], one.final[0])
    assert batch.x.shape == (int(round(5 / 0.0246)) + 1, 3)


def test_waypoints_stop_radius_and_final_only_recording() -> None:
    tr = simulate([1.0, 2.0], 10, goals=[(50, 0), (50, 50)], duration=40, v_max=16.7,
                  stop_radius=2.0, record_every=None)
    assert tr.x.shape == (1, 2)
    assert tr.goal_index.tolist() == [1, 1] and tr.stopped.all()
    assert np.all(tr.distance <= 2.0) and np.all(tr.distance > 1.0)  # stopped at the radius


# ---- the float model of the IR headlights and eq. (5) ------------------------------------------

# The default detectors: apexes at (5, +-3) cm from the axle midpoint, axes yawed +-25 deg,
# cones of +-20 deg, white objects seen up to 25 sqrt(0.9) = 23.72 cm.
LEFT_AXIS = math.radians(25)


def test_ir_headlights_hand_computed() -> None:
    # a 2 cm disk 15 cm out along the left axis: centre (5 + 15 cos 25, 3 + 15 sin 25) =
    # (18.59, 9.34); from the right apex (5, -3) it lies at atan2(12.34, 13.59) = 42 deg, 67 deg
    # off the right axis and 13 cm from its nearest boundary ray (-5 deg): left only
    cx, cy = 5 + 15 * math.cos(LEFT_AXIS), 3 + 15 * math.sin(LEFT_AXIS)
    left, right = ir_sees(0, 0, 0, [(cx, cy, 2.0)])
    assert left.tolist() == [True] and right.tolist() == [False]
    # 30 cm out: 28 cm to its surface, beyond 23.72 cm, unless the range is longer
    far = [(5 + 30 * math.cos(LEFT_AXIS), 3 + 30 * math.sin(LEFT_AXIS), 2.0)]
    assert not ir_sees(0, 0, 0, far)[0][0]
    assert ir_sees(0, 0, 0, far, IrHeadlights(range_cm=30.0))[0][0]
    # the same pose turned by 180 deg looks away from it; mirrored in y the right one sees it
    assert not ir_sees(0, 0, math.pi, [(cx, cy, 2.0)])[0][0]
    assert ir_sees(0, 0, 0, [(cx, -cy, 2.0)])[1].tolist() == [True]
    # a box across the path, 15..25 cm ahead: the left cone's right-hand ray (5 deg) meets
    # x = 15 at y = 3 + 10 tan 5 = 3.87, 10.04 cm away: both see it
    box = [(15, -5), (25, -5), (25, 5), (15, 5)]
    assert [s.tolist() for s in ir_sees(0, 0, 0, [box])] == [[True], [True]]
    # a dark box (reflectance 0.25: range 23.72 / 2 = 11.86 cm) 5 cm further (15.06 cm): unseen
    class Dark:
        points = [(20, -5), (30, -5), (30, 5), (20, 5)]
        reflectance = 0.25

    assert [s.tolist() for s in ir_sees(0, 0, 0, [Dark()])] == [[False], [False]]
    assert ir_sees(0, 0, 0, [Dark.points])[0][0]  # white: 15.06 < 23.72
    with pytest.raises(ValueError, match="obstacle 1: expected a circle"):
        ir_sees(0, 0, 0, [(1, 2)])


def test_ir_headlights_agree_with_the_simulators_geometry() -> None:
    # two independent implementations of the same cone model (the simulator's is scalar, per
    # read): they must agree on every one of many random poses around a disk, a rotated box and
    # a dark triangle
    from stampgen.sim.geometry import Circle, Polygon, cone_distance

    shapes = [Circle(20, 5, 6), Polygon(((30, -20), (42, -26), (48, -14), (36, -8))),
              Polygon(((0, 30), (12, 38), (4, 50)), reflectance=0.3)]
    rng = np.random.default_rng(7)
    x, y, th = rng.uniform(-30, 60, 3000), rng.uniform(-40, 60, 3000), rng.uniform(-4, 4, 3000)
    left, right = ir_sees(x, y, th, shapes)
    ir = IrHeadlights()
    for i in range(len(x)):
        for side, got in ((1, left[i]), (-1, right[i])):
            c, s = math.cos(th[i]), math.sin(th[i])
            ax, ay = x[i] + 5 * c - side * 3 * s, y[i] + 5 * s + side * 3 * c
            want = any(cone_distance(ax, ay, th[i] + side * LEFT_AXIS, math.radians(20), sh)
                       <= ir.range_cm * math.sqrt(sh.reflectance) for sh in shapes)
            assert got == want, (x[i], y[i], th[i], side)
    assert 300 < left.sum() < 2700  # the poses do test both answers


def test_a_sighting_switches_to_eq5() -> None:
    # one 10 ms step, no saturation: the heading changes by w dt with eq. (5)'s
    # w = k2 beta + k1 sin(beta) cos(beta), beta = atan(100 / sqrt(100^2 + 5^2)) = 0.7847739 rad
    # (k1 = 1, k2 = 10: w = 7.847739 + 0.5 sin(1.569548) = 8.347739 rad/s), turning away from
    # the side that sees it; both sides: alpha = pi - beta, w = 23.568187 - 0.5 = 23.068187
    # rad/s, and v = k1 d_r cos(alpha) = -100.125 * 0.70755 = -70.84 cm/s: it backs away
    beta = math.atan2(100, math.hypot(100, 5))
    cx, cy = 5 + 15 * math.cos(LEFT_AXIS), 3 + 15 * math.sin(LEFT_AXIS)
    cases = [((cx, -cy, 2.0), 10 * beta + 0.5 * math.sin(2 * beta)),  # right sees: left turn
             ((cx, cy, 2.0), -(10 * beta + 0.5 * math.sin(2 * beta))),  # left sees: right turn
             ([(15, -5), (25, -5), (25, 5), (15, 5)],
              10 * (math.pi - beta) + 0.5 * math.sin(2 * (math.pi - beta)))]
    for obstacle, w in cases:
        tr = simulate(1, 10, goals=[(100, 0)], duration=0.01, dt=0.01, obstacles=[obstacle])
        assert tr.theta[-1, 0] == pytest.approx(w * 0.01, rel=1e-9)
        assert tr.avoid_steps.tolist() == [1]
    tr = simulate(1, 10, goals=[(100, 0)], duration=0.01, dt=0.01,
                  obstacles=[[(15, -5), (25, -5), (25, 5), (15, 5)]])
    assert tr.x[-1, 0] < 0  # backing away
    assert math.isclose(w, 23.068187, abs_tol=1e-6)
    assert math.isclose(cases[0][1], 8.347739, abs_tol=1e-6)
    # midpoint rule: x = v dt cos(w dt / 2) = -0.708432 cos(0.115341) = -0.703725 cm
    assert tr.x[-1, 0] == pytest.approx(-0.703725, abs=1e-6)


def test_avoidance_goes_round_the_can_and_arrives() -> None:
    # figure 8's world: a can (r = 8 cm) at (50, 25), right on the line to (100, 50); the firmware's
    # saturation (16.71 cm/s) and control period (~46.6 ms)
    can = (50.0, 25.0, 8.0)
    common = {"goals": [(100, 50)], "dt": 0.0466, "v_max": 16.71, "stop_radius": 1.0}
    blind = simulate(1, 10, **common)
    assert (np.hypot(blind.x - 50, blind.y - 25) - 8).min() < 0  # straight through it
    seeing = simulate(1, 10, obstacles=[can], **common)
    assert (np.hypot(seeing.x - 50, seeing.y - 25) - 8).min() > 7  # clear of its 7 cm body
    assert seeing.stopped[0] and seeing.distance[0] < 1.0 and seeing.avoid_steps[0] > 10
    assert blind.avoid_steps.tolist() == [0]
    # a longer hold swerves for longer
    longer = simulate(1, 10, obstacles=[can], avoidance=Avoidance(hold=8), **common)
    assert longer.avoid_steps[0] > seeing.avoid_steps[0]
    # vectorised: three (k1, k2) pairs at once give each pair's single run
    k1, k2 = np.array([1.0, 2.0, 1.0]), np.array([10.0, 5.0, 3.0])
    many = simulate(k1, k2, obstacles=[can], **common)
    for i in range(3):
        one = simulate(k1[i], k2[i], obstacles=[can], **common)
        np.testing.assert_allclose(many.final[i], one.final[0], atol=1e-9)
        assert many.avoid_steps[i] == one.avoid_steps[0]


def test_obstacles_never_seen_change_nothing() -> None:
    # backwards compatible: an obstacle out of the IR's reach leaves the run bit for bit as it was
    common = {"goals": [(100, 50)], "dt": 0.0246, "v_max": 16.71, "stop_radius": 1.0}
    plain = simulate([1, 10], [10, 0], **common)
    far = simulate([1, 10], [10, 0], obstacles=[(0, 300, 5), [(-300, 0), (-290, 0), (-295, 9)]],
                   **common)
    assert np.array_equal(plain.x, far.x) and np.array_equal(plain.theta, far.theta)
    assert far.avoid_steps.tolist() == [0, 0]

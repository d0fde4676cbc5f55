"""Run summaries and the (k1, k2) sweep, on paths and gains whose outcome is known by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stampgen.cli_errors import message
from stampgen.design.reference import Avoidance
from stampgen.sim.errors import SimValueError
from stampgen.sim.geometry import Circle
from stampgen.sim.metrics import summarize
from stampgen.sim.sweep import PROGRESS_PAIRS, host_trajectory, parse_range, sweep
from stampgen.sim.world import Bounds, Pose, World, load_world


def line(x0: float, x1: float, n: int, y: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n samples of a 10 cm/s straight run from x0 to x1."""
    x = np.linspace(x0, x1, n)
    t = (x - x0) / 10.0
    return t, x, np.full(n, y)


def test_summary_of_a_straight_run() -> None:
    world = World(
        name="w",
        start=Pose(0, 0, 0),
        waypoints=((100.0, 0.0),),
        obstacles=(Circle(50.0, 20.0, 5.0),),
    )
    t, x, y = line(0.0, 99.0, 991)  # samples every 0.1 cm
    s = summarize(world, t, x, y, body_radius=7.0)
    assert s.reached and s.final_error_cm == pytest.approx(1.0)
    assert s.time_s == pytest.approx(9.7)  # first within 3 cm at x = 97
    # closest approach: (50, 0) to the can's edge 20 - 5 = 15, minus the 7 cm body
    assert s.min_clearance_cm == pytest.approx(8.0)
    assert s.collisions == 0 and s.path_length_cm == pytest.approx(99.0)


def test_collisions_count_contacts_not_samples() -> None:
    world = World(
        name="w",
        start=Pose(0, 0, 0),
        waypoints=((100.0, 0.0),),
        obstacles=(Circle(30.0, 10.0, 5.0), Circle(70.0, -10.0, 5.0)),
    )
    t, x, y = line(0.0, 100.0, 1001)
    s = summarize(world, t, x, y, body_radius=7.0)
    # each can's edge is 5 cm from the path, inside the 7 cm body: two contacts of many samples
    assert s.collisions == 2
    assert s.min_clearance_cm == pytest.approx(-2.0)


def test_leaving_the_bounds_is_a_collision() -> None:
    world = World(
        name="w", start=Pose(0, 0, 0), waypoints=((50.0, 0.0),), bounds=Bounds(-10, -10, 60, 10)
    )
    t, x, y = line(0.0, 80.0, 81)
    s = summarize(world, t, x, y, body_radius=7.0)
    assert s.collisions == 1 and not s.reached
    assert s.min_clearance_cm is None  # no obstacles and no walls: nothing to keep clear of


def test_target_counts_only_after_the_waypoints() -> None:
    world = World(name="w", start=Pose(0, 0, 0), waypoints=((0.0, 50.0), (10.0, 0.0)))
    t, x, y = line(0.0, 10.0, 11)  # straight to the last waypoint, skipping the first
    s = summarize(world, t, x, y, body_radius=7.0)
    assert not s.reached and s.time_s is None


# ---- sweep -------------------------------------------------------------------------------


def test_parse_range() -> None:
    np.testing.assert_allclose(parse_range("0:10:3", "k1"), [0.0, 5.0, 10.0])
    np.testing.assert_allclose(parse_range("2.5", "k2"), [2.5])
    for bad in ("1:2", "a:b:3", "1:2:0", "-1:2:3", "nan"):
        with pytest.raises(SimValueError, match=f"^k1 {bad!r}: ") as err:
            parse_range(bad, "k1")
        assert err.value.name == "k1" and message(err.value).startswith(f"--k1 {bad!r}: ")


def test_sweep_grid_orientation_and_k1_zero() -> None:
    """k1 = 0 gives v = k1 d cos α = 0: that column never gets anywhere."""
    world = load_world("square")
    r = sweep(np.array([0.0, 1.0, 3.0]), np.array([5.0, 10.0]), world, duration_s=30.0)
    assert r.reached.shape == (2, 3)
    assert not r.reached[:, 0].any() and r.reached[:, 1:].all()
    assert np.isnan(r.time_s[:, 0]).all()
    assert r.min_clearance_cm is None  # square has no obstacles and no walls
    times = [row[2] for row in r.ranked()]
    assert times == sorted(times) and len(times) == 4


def test_sweep_k2_zero_with_the_goal_abeam() -> None:
    """robot.md §2.2: with k2 = 0, α stays at α0; at α0 = 90° v = w = 0 and it never arrives."""
    world = World(name="abeam", start=Pose(0, 0, 0), waypoints=((0.0, 60.0),))
    r = sweep(np.array([1.0]), np.array([0.0, 2.0]), world, duration_s=30.0)
    assert not r.reached[0, 0] and r.final_error_cm[0, 0] == pytest.approx(60.0)
    assert r.reached[1, 0]


def test_sweep_sees_the_can_in_the_way() -> None:
    """In square_obstacle the can sits on the start-target line: fast-turning gains hit it."""
    world = load_world("square_obstacle")
    r = sweep(np.array([1.0]), np.array([10.0]), world, duration_s=30.0)
    assert r.reached[0, 0] and r.collided[0, 0] and not r.success[0, 0]
    assert r.min_clearance_cm is not None and r.min_clearance_cm[0, 0] < 0


def test_sweep_with_avoidance_goes_round_the_can() -> None:
    """The same pair with eq. (5), as the obstacle_avoidance firmware: round the can, no touch."""
    world = load_world("square_obstacle")
    r = sweep(np.array([1.0]), np.array([10.0]), world, duration_s=30.0, avoidance=Avoidance())
    assert r.success[0, 0] and r.min_clearance_cm is not None and r.min_clearance_cm[0, 0] > 0


def test_sweep_reports_progress_per_chunk() -> None:
    """Chunks of at most PROGRESS_PAIRS pairs; the counts add up to the grid, same results."""
    world = load_world("square")
    k1, k2 = np.linspace(0.5, 5.0, 150), np.linspace(0.0, 20.0, 150)  # 22,500 pairs
    done: list[int] = []
    r = sweep(k1, k2, world, duration_s=2.0, progress=done.append)
    assert done == [PROGRESS_PAIRS, 22_500 - PROGRESS_PAIRS]
    whole = sweep(k1, k2, world, duration_s=2.0)
    assert np.array_equal(r.final_error_cm, whole.final_error_cm)


def test_host_trajectory_ends_at_the_target() -> None:
    world = load_world("square")
    t, x, y = host_trajectory(1.0, 10.0, world, duration_s=30.0)
    assert math.hypot(x[-1] - 100.0, y[-1] - 50.0) < 1.5
    assert t[0] == 0.0 and (x[0], y[0]) == (0.0, 0.0)


def test_mission_failure_names_every_reason() -> None:
    """The verdict behind `simulate`'s exit code: only reached + no collision + no crash pass."""
    from stampgen.sim.metrics import Summary, mission_failure

    ok = Summary(True, 4.0, 1.2, 6.0, 0, 5.0, 112.0)
    assert mission_failure(ok, 3.0, "end", 5.0) is None
    assert mission_failure(ok, 3.0, "rest", 7.5) is None
    hit = Summary(True, 4.0, 1.2, -2.5, 2, 5.0, 112.0)
    assert mission_failure(hit, 3.0, "end", 5.0) == (
        "2 collisions (the body touched an obstacle or left the platform)"
    )
    missed = Summary(False, None, 42.04, None, 0, 60.0, 80.0)
    assert mission_failure(missed, 3.0, "time", 60.0) == (
        "did not reach the target: final error 42.0 cm (tolerance 3 cm); the time limit ran "
        "out at 60.00 s"
    )
    assert mission_failure(ok, 3.0, "crash", 0.25, "bad opcode at 123") == (
        "the program crashed at 0.25 s: bad opcode at 123"
    )

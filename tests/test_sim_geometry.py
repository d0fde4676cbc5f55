"""Geometry of the simulated world, checked against distances worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stampgen.sim.geometry import (
    Circle,
    Polygon,
    clearance,
    cone_distance,
    distance_to_shape,
    point_in_polygon,
    polygon_area,
    polygon_self_intersects,
    segment_hits_shape,
)

SQUARE = Polygon(((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)))
# a "C" shape opening to the right: concave, the notch is x in (2, 10), y in (3, 7)
NOTCHED = Polygon(
    (
        (0.0, 0.0),
        (10.0, 0.0),
        (10.0, 3.0),
        (2.0, 3.0),
        (2.0, 7.0),
        (10.0, 7.0),
        (10.0, 10.0),
        (0.0, 10.0),
    )
)


def test_distance_to_circle_and_polygon() -> None:
    c = Circle(3.0, 4.0, 2.0)
    assert distance_to_shape(0.0, 0.0, c) == pytest.approx(5.0 - 2.0)  # 3-4-5 triangle
    assert distance_to_shape(3.0, 4.0, c) == pytest.approx(-2.0)  # centre: 2 cm inside
    assert distance_to_shape(13.0, 14.0, SQUARE) == pytest.approx(math.hypot(3, 4))  # corner
    assert distance_to_shape(5.0, -2.0, SQUARE) == pytest.approx(2.0)  # below an edge
    assert distance_to_shape(5.0, 9.0, SQUARE) == pytest.approx(-1.0)  # inside, 1 from top


def test_point_in_concave_polygon() -> None:
    assert point_in_polygon(1.0, 5.0, NOTCHED.points)
    assert not point_in_polygon(6.0, 5.0, NOTCHED.points)  # in the notch
    assert point_in_polygon(6.0, 1.0, NOTCHED.points)


def test_cone_towards_circle() -> None:
    c = Circle(20.0, 0.0, 5.0)
    # straight ahead: nearest point of the disk is 20 - 5 = 15 away
    assert cone_distance(0.0, 0.0, 0.0, math.radians(20), c) == pytest.approx(15.0)
    # looking 90° away the cone (±20°) misses the disk: the disk spans atan(5/20) = 14° only
    assert cone_distance(0.0, 0.0, math.pi / 2, math.radians(20), c) == math.inf
    # looking 40° away: the centre is outside the cone, the nearer boundary ray (20°) passes the
    # centre at 20 sin 20° = 6.84 > 5, a miss; looking 25° away, the 5° ray passes it at
    # 20 sin 5° = 1.743 and enters the disk at 20 cos 5° - sqrt(25 - 1.743²)
    assert cone_distance(0.0, 0.0, math.radians(40), math.radians(20), c) == math.inf
    expected = 20 * math.cos(math.radians(5)) - math.sqrt(
        25 - (20 * math.sin(math.radians(5))) ** 2
    )
    assert cone_distance(0.0, 0.0, math.radians(25), math.radians(20), c) == pytest.approx(expected)


def test_cone_towards_polygon() -> None:
    # from (-5, 5) looking +x: the square's left edge is 5 away
    assert cone_distance(-5.0, 5.0, 0.0, math.radians(15), SQUARE) == pytest.approx(5.0)
    # from (-5, 15) looking +x with ±15°: the cone's lower edge is at y = 15 - 15 tan 15° = 10.98
    # above the square's far corner (10, 10), so it misses; the corner (0, 10) is 45° below +x
    assert cone_distance(-5.0, 15.0, 0.0, math.radians(15), SQUARE) == math.inf
    # with ±50° the cone reaches the corner (0, 10) at 45°: distance 5√2
    assert cone_distance(-5.0, 15.0, 0.0, math.radians(50), SQUARE) == pytest.approx(
        5 * math.sqrt(2)
    )
    # apex inside the polygon: distance 0
    assert cone_distance(5.0, 5.0, 0.0, math.radians(15), SQUARE) == 0.0
    # into the notch of the concave shape from the right. ±5°: at the notch's back wall (x = 2,
    # 18 away) the cone spans y = 5 ± 18 tan 5° = 5 ± 1.57, inside the notch: distance 18.
    assert cone_distance(20.0, 5.0, math.pi, math.radians(5), NOTCHED) == pytest.approx(18.0)
    # ±10°: the cone's edge meets the notch's lower wall y = 3 at 2 / tan 10° = 11.34 cm along x
    d = 2 / math.tan(math.radians(10))
    assert cone_distance(20.0, 5.0, math.pi, math.radians(10), NOTCHED) == pytest.approx(
        math.hypot(d, 2.0)
    )


def test_whisker_segment() -> None:
    assert segment_hits_shape((-5.0, 5.0), (1.0, 5.0), SQUARE)
    assert not segment_hits_shape((-5.0, 5.0), (-0.5, 5.0), SQUARE)
    assert segment_hits_shape((0.0, 0.0), (10.0, 0.0), Circle(5.0, 2.0, 2.0))  # tangent touches
    assert not segment_hits_shape((0.0, 0.0), (10.0, 0.0), Circle(5.0, 2.1, 2.0))
    assert segment_hits_shape((5.0, 5.0), (6.0, 5.0), SQUARE)  # wholly inside


def test_vectorised_clearance_matches_scalar() -> None:
    rng = np.random.default_rng(1)
    xs, ys = rng.uniform(-5, 15, 200), rng.uniform(-5, 15, 200)
    for shape in (SQUARE, NOTCHED, Circle(4.0, 6.0, 3.0)):
        vec = clearance(xs, ys, shape)
        scalar = [distance_to_shape(x, y, shape) for x, y in zip(xs, ys, strict=True)]
        np.testing.assert_allclose(vec, scalar, atol=1e-12)


def test_polygon_checks() -> None:
    assert polygon_area(SQUARE.points) == pytest.approx(100.0)
    assert polygon_area(NOTCHED.points) == pytest.approx(100.0 - 8 * 4)
    bow_tie = ((0.0, 0.0), (10.0, 10.0), (10.0, 0.0), (0.0, 10.0))
    assert polygon_self_intersects(bow_tie)
    assert not polygon_self_intersects(NOTCHED.points)

"""Plane geometry for the simulated world: obstacles, sensor cones, whiskers, clearances.

Two kinds of functions live here:

* scalar ones (plain `math`), called once per sensor read inside the closed loop, where numpy's
  per-call overhead would cost more than the arithmetic;
* vectorised ones (numpy), called once per run over a whole recorded trajectory (clearance).

Units are centimetres and radians; angles count counter-clockwise from the +x axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Point = tuple[float, float]


@dataclass(frozen=True)
class Circle:
    """A round obstacle (a can, a post)."""

    cx: float
    cy: float
    r: float
    name: str = ""
    reflectance: float = 1.0


@dataclass(frozen=True)
class Polygon:
    """A polygonal obstacle (a box, a wall segment with thickness); rectangles become polygons."""

    points: tuple[Point, ...]
    name: str = ""
    reflectance: float = 1.0
    bbox: tuple[float, float, float, float] = field(init=False, compare=False, repr=False)
    #: (ax, ay, bx, by) per edge, closing edge included: what the per-read sensor loops walk
    edges: tuple[tuple[float, float, float, float], ...] = field(
        init=False, compare=False, repr=False
    )

    def __post_init__(self) -> None:
        xs = [p[0] for p in self.points]
        ys = [p[1] for p in self.points]
        object.__setattr__(self, "bbox", (min(xs), min(ys), max(xs), max(ys)))
        pts = self.points
        edges = tuple((*pts[i], *pts[(i + 1) % len(pts)]) for i in range(len(pts)))
        object.__setattr__(self, "edges", edges)


Shape = Circle | Polygon


def lower_bound_distance(px: float, py: float, shape: Shape) -> float:
    """A cheap lower bound on the distance from a point to the shape (bounding box or circle).

    Sensors use it to skip shapes that are out of reach before doing the exact geometry.
    """
    if isinstance(shape, Circle):
        return math.hypot(px - shape.cx, py - shape.cy) - shape.r
    x0, y0, x1, y1 = shape.bbox
    dx = x0 - px if px < x0 else (px - x1 if px > x1 else 0.0)
    dy = y0 - py if py < y0 else (py - y1 if py > y1 else 0.0)
    return math.hypot(dx, dy)


# ---- scalar helpers ---------------------------------------------------------------------------


def _point_segment_distance(
    px: float, py: float, ax: float, ay: float, bx: float, by: float
) -> float:
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    t = 0.0 if den == 0.0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / den))
    return math.hypot(ax + t * dx - px, ay + t * dy - py)


def point_in_polygon(px: float, py: float, points: tuple[Point, ...]) -> bool:
    """Even-odd rule (works for concave polygons too)."""
    inside = False
    n = len(points)
    for i in range(n):
        ax, ay = points[i]
        bx, by = points[(i + 1) % n]
        if (ay > py) != (by > py):
            xc = ax + (py - ay) * (bx - ax) / (by - ay)
            if xc > px:
                inside = not inside
    return inside


def distance_to_shape(px: float, py: float, shape: Shape) -> float:
    """Distance from a point to the shape's boundary, negative inside (signed clearance)."""
    if isinstance(shape, Circle):
        return math.hypot(px - shape.cx, py - shape.cy) - shape.r
    pts = shape.points
    n = len(pts)
    d = min(_point_segment_distance(px, py, *pts[i], *pts[(i + 1) % n]) for i in range(n))
    return -d if point_in_polygon(px, py, pts) else d


def push_out(px: float, py: float, radius: float, shape: Shape) -> tuple[float, float, float]:
    """A disk of `radius` at (px, py) moved the shortest way out of `shape`, and how deep it was.

    Returns (x, y, penetration); penetration <= 0 (and the point unchanged) when the disk does
    not overlap the shape. The solid-obstacle rule of the simulated robot: the body cannot
    enter an obstacle; pushing against one leaves it touching the surface.
    """
    if isinstance(shape, Circle):
        dx, dy = px - shape.cx, py - shape.cy
        dist = math.hypot(dx, dy)
        pen = shape.r + radius - dist
        if pen <= 0.0:
            return px, py, pen
        if dist == 0.0:
            dx, dy, dist = 1.0, 0.0, 1.0
        k = (shape.r + radius + _MARGIN) / dist
        return shape.cx + dx * k, shape.cy + dy * k, pen
    if lower_bound_distance(px, py, shape) >= radius:
        return px, py, -radius
    best, qx, qy = math.inf, px, py
    for ax, ay, bx, by in shape.edges:
        ex, ey = bx - ax, by - ay
        den = ex * ex + ey * ey
        t = 0.0 if den == 0.0 else max(0.0, min(1.0, ((px - ax) * ex + (py - ay) * ey) / den))
        cx, cy = ax + t * ex, ay + t * ey
        d = math.hypot(px - cx, py - cy)
        if d < best:
            best, qx, qy = d, cx, cy
    inside = point_in_polygon(px, py, shape.points)
    pen = radius + best if inside else radius - best
    if pen <= 0.0:
        return px, py, pen
    if best == 0.0:  # on the boundary: out along the edge's outward normal is not known; stay
        return px, py, pen
    ux, uy = (px - qx) / best, (py - qy) / best
    if inside:
        ux, uy = -ux, -uy
    return qx + ux * (radius + _MARGIN), qy + uy * (radius + _MARGIN), pen


#: how far beyond touching `push_out` leaves a body (cm): a recorded pose after a push has a
#: clearance >= 0 despite float rounding, so a contact is counted once, by the robot
_MARGIN = 1e-9


def _segments_intersect(a: Point, b: Point, c: Point, d: Point) -> bool:
    """Closed segments ab and cd share a point (collinear overlaps included)."""

    def orient(p: Point, q: Point, r: Point) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    def on_segment(p: Point, q: Point, r: Point) -> bool:
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(
            p[1], q[1]
        )

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if ((o1 > 0 and o2 < 0) or (o1 < 0 and o2 > 0)) and (
        (o3 > 0 and o4 < 0) or (o3 < 0 and o4 > 0)
    ):
        return True
    return (
        (o1 == 0 and on_segment(a, b, c))
        or (o2 == 0 and on_segment(a, b, d))
        or (o3 == 0 and on_segment(c, d, a))
        or (o4 == 0 and on_segment(c, d, b))
    )


def segment_hits_shape(a: Point, b: Point, shape: Shape) -> bool:
    """Does the segment ab touch the shape (a whisker wire against an obstacle)?"""
    if isinstance(shape, Circle):
        return _point_segment_distance(shape.cx, shape.cy, *a, *b) <= shape.r
    pts = shape.points
    if point_in_polygon(a[0], a[1], pts):
        return True
    n = len(pts)
    return any(_segments_intersect(a, b, pts[i], pts[(i + 1) % n]) for i in range(n))


def _ray_entry(px: float, py: float, ux: float, uy: float, c: Circle) -> float:
    """Distance along the unit ray p + t·u (t ≥ 0) to the first point of the disk, inf if none."""
    t = (c.cx - px) * ux + (c.cy - py) * uy
    t = max(0.0, t)
    qx, qy = px + t * ux - c.cx, py + t * uy - c.cy
    d2 = qx * qx + qy * qy
    r2 = c.r * c.r
    if d2 > r2:
        return math.inf
    if (px - c.cx) ** 2 + (py - c.cy) ** 2 <= r2:
        return 0.0
    return t - math.sqrt(r2 - d2)


def cone_distance(px: float, py: float, heading: float, half_angle: float, shape: Shape) -> float:
    """Distance from apex p to the nearest point of `shape` inside the cone, inf if none.

    The cone is every direction within `half_angle` (< 90°) of `heading`. Because the cone and
    a disk are both convex, the nearest point of their intersection is either straight towards
    the centre (when that direction is inside the cone) or on one of the two boundary rays. A
    polygon's edges are clipped to the cone (the intersection of two half-planes) and the
    nearest clipped edge point is taken; an apex inside the polygon is at distance 0.
    """
    if isinstance(shape, Circle):
        dx, dy = shape.cx - px, shape.cy - py
        dist = math.hypot(dx, dy)
        if dist <= shape.r:
            return 0.0
        off = math.atan2(dy, dx) - heading
        off = (off + math.pi) % (2.0 * math.pi) - math.pi
        if abs(off) <= half_angle:
            return dist - shape.r
        return min(
            _ray_entry(
                px,
                py,
                math.cos(heading + s * half_angle),
                math.sin(heading + s * half_angle),
                shape,
            )
            for s in (-1.0, 1.0)
        )
    x0, y0, x1, y1 = shape.bbox
    if x0 <= px <= x1 and y0 <= py <= y1 and point_in_polygon(px, py, shape.points):
        return 0.0
    # half-plane normals: inside the cone means n1·(q−p) ≥ 0 and n2·(q−p) ≥ 0
    a1, a2 = heading - half_angle, heading + half_angle
    n1x, n1y = -math.sin(a1), math.cos(a1)  # left of the right-hand boundary ray
    n2x, n2y = math.sin(a2), -math.cos(a2)  # right of the left-hand boundary ray
    best2 = math.inf  # squared distance of the nearest edge point inside the cone
    for ex0, ey0, ex1, ey1 in shape.edges:
        ax, ay, bx, by = ex0 - px, ey0 - py, ex1 - px, ey1 - py
        # clip the edge a + t (b - a), t in [t0, t1], to both half-planes
        t0, t1 = 0.0, 1.0
        fa, fb = n1x * ax + n1y * ay, n1x * bx + n1y * by
        if fa < 0.0:
            if fb < 0.0:
                continue
            t0 = fa / (fa - fb)
        elif fb < 0.0:
            t1 = fa / (fa - fb)
        fa, fb = n2x * ax + n2y * ay, n2x * bx + n2y * by
        if fa < 0.0:
            if fb < 0.0:
                continue
            t0 = max(t0, fa / (fa - fb))
        elif fb < 0.0:
            t1 = min(t1, fa / (fa - fb))
        if t0 > t1:
            continue
        # nearest point of the clipped piece to the apex (the origin here)
        dx, dy = bx - ax, by - ay
        den = dx * dx + dy * dy
        t = -(ax * dx + ay * dy) / den if den > 0.0 else t0
        t = t0 if t < t0 else (t1 if t > t1 else t)
        qx, qy = ax + t * dx, ay + t * dy
        d2 = qx * qx + qy * qy
        if d2 < best2:
            best2 = d2
    return math.sqrt(best2)


# ---- vectorised clearance ---------------------------------------------------------------------


def clearance(
    xs: NDArray[np.float64], ys: NDArray[np.float64], shape: Shape
) -> NDArray[np.float64]:
    """Signed distance from each point (xs[i], ys[i]) to the shape (negative inside)."""
    if isinstance(shape, Circle):
        return np.hypot(xs - shape.cx, ys - shape.cy) - shape.r
    pts = np.asarray(shape.points, dtype=float)
    a = pts
    b = np.roll(pts, -1, axis=0)
    d = b - a  # (E, 2)
    den = np.einsum("ij,ij->i", d, d)
    den = np.where(den == 0.0, 1.0, den)
    rx = xs[:, None] - a[None, :, 0]
    ry = ys[:, None] - a[None, :, 1]
    t = np.clip((rx * d[None, :, 0] + ry * d[None, :, 1]) / den[None, :], 0.0, 1.0)
    dist = np.hypot(rx - t * d[None, :, 0], ry - t * d[None, :, 1]).min(axis=1)
    # even-odd inside test, vectorised over points and edges
    ay, by = a[None, :, 1], b[None, :, 1]
    crosses = (ay > ys[:, None]) != (by > ys[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = a[None, :, 0] + (ys[:, None] - ay) * (b[None, :, 0] - a[None, :, 0]) / (by - ay)
    inside = (np.count_nonzero(crosses & (xc > xs[:, None]), axis=1) % 2) == 1
    return np.where(inside, -dist, dist)


def polygon_area(points: tuple[Point, ...]) -> float:
    """Signed area (shoelace): positive when the points run counter-clockwise."""
    s = 0.0
    n = len(points)
    for i in range(n):
        x0, y0 = points[i]
        x1, y1 = points[(i + 1) % n]
        s += x0 * y1 - x1 * y0
    return 0.5 * s


def polygon_self_intersects(points: tuple[Point, ...]) -> bool:
    """True when two non-adjacent edges cross (a bow-tie is not a usable obstacle)."""
    n = len(points)
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if _segments_intersect(points[i], points[(i + 1) % n], points[j], points[(j + 1) % n]):
                return True
    return False

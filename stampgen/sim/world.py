"""Worlds the simulated Boe-Bot drives in: bounds, obstacles, start pose, target or waypoints.

A world is a TOML or JSON file (or the name of one bundled in `stampgen/sim/worlds/`). Lengths
are in centimetres, angles in degrees; x to the right, y up, headings counter-clockwise from +x.

    name = "square"
    description = "The paper's square platform"
    [bounds]                 # optional: leaving them counts as a collision
    x = [-50, 150]
    y = [-50, 150]
    walls = false            # true: IR sensors and whiskers see the bounds as walls
    [start]
    x = 0
    y = 0
    theta_deg = 0
    [target]                 # or: waypoints = [[50, 0], [100, 50]]
    x = 100
    y = 50
    tolerance_cm = 3         # "reached" means within this distance at the end
    [[obstacles]]
    type = "circle"          # circle: center, radius
    center = [50, 25]
    radius = 8
    [[obstacles]]
    type = "rectangle"       # rectangle: min + max, or center + size (+ angle_deg)
    min = [10, 60]
    max = [30, 80]
    [[obstacles]]
    type = "polygon"         # polygon: points (3 or more, not self-intersecting)
    points = [[0, 100], [20, 120], [-10, 120]]

Every obstacle may also have a `name` and a `reflectance` (0 < r ≤ 1, white paper = 1: dark
objects shorten the IR range).

Validation errors name the file and the offending key (or the line and column for a syntax
error), so a typo never turns into a silently different world.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from stampgen.errors import InvalidValue, StampgenError
from stampgen.sim.geometry import (
    Circle,
    Point,
    Polygon,
    Shape,
    distance_to_shape,
    polygon_area,
    polygon_self_intersects,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib


class WorldError(StampgenError):
    """A world file that cannot be read or does not describe a usable world."""


class MissingWorld(InvalidValue, WorldError):
    """A world that is neither a file nor a bundled world: a bad argument, as a missing file is
    for every command."""


@dataclass(frozen=True)
class Pose:
    """Robot pose: axle midpoint (cm) and heading (rad)."""

    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class Bounds:
    """The platform: an axis-aligned rectangle; `walls` makes its edges visible to the sensors."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float
    walls: bool = False

    def contains(self, x: float, y: float) -> bool:
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max

    def wall_shapes(self, thickness: float = 10.0) -> tuple[Polygon, ...]:
        """Four slabs just outside the rectangle, so walls reuse the obstacle geometry."""
        a, b, c, d, t = self.x_min, self.y_min, self.x_max, self.y_max, thickness

        def box(x0: float, y0: float, x1: float, y1: float, name: str) -> Polygon:
            return Polygon(((x0, y0), (x1, y0), (x1, y1), (x0, y1)), name=name)

        return (
            box(a - t, b - t, c + t, b, "wall south"),
            box(a - t, d, c + t, d + t, "wall north"),
            box(a - t, b, a, d, "wall west"),
            box(c, b, c + t, d, "wall east"),
        )


@dataclass(frozen=True)
class World:
    """Everything the closed loop needs to know about the robot's surroundings."""

    name: str
    start: Pose
    waypoints: tuple[Point, ...]
    obstacles: tuple[Shape, ...] = ()
    bounds: Bounds | None = None
    tolerance_cm: float = 3.0
    description: str = ""
    source: str = ""
    sensed: tuple[Shape, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        walls = self.bounds.wall_shapes() if self.bounds is not None and self.bounds.walls else ()
        object.__setattr__(self, "sensed", tuple(self.obstacles) + walls)

    @property
    def target(self) -> Point:
        """The final goal: the last waypoint."""
        return self.waypoints[-1]

    def to_robot_frame(self, p: Point) -> Point:
        """A world point in the firmware's dead-reckoning frame (start = origin, heading +x)."""
        dx, dy = p[0] - self.start.x, p[1] - self.start.y
        c, s = math.cos(self.start.theta), math.sin(self.start.theta)
        return (c * dx + s * dy, -s * dx + c * dy)

    def from_robot_frame(self, p: Point) -> Point:
        """Inverse of `to_robot_frame`."""
        c, s = math.cos(self.start.theta), math.sin(self.start.theta)
        return (self.start.x + c * p[0] - s * p[1], self.start.y + s * p[0] + c * p[1])


# ---- loading ----------------------------------------------------------------------------------


def bundled_worlds() -> list[str]:
    """Names of the worlds shipped inside the package."""
    folder = resources.files("stampgen.sim") / "worlds"
    return sorted(
        p.name.rsplit(".", 1)[0] for p in folder.iterdir() if p.name.endswith((".toml", ".json"))
    )


def load_world(spec: str | Path) -> World:
    """Load a world from a file path, or by the name of a bundled world ("square_obstacle")."""
    path = Path(spec)
    if path.is_file():
        try:
            data = path.read_bytes()
        except OSError as exc:  # unreadable (permissions, an I/O error): one line
            why = exc.strerror or exc
            raise WorldError(f"{path}: cannot read the world file ({why})") from None
        return parse_world(data, str(path), json_format=path.suffix.lower() == ".json")
    name = str(spec)
    folder = resources.files("stampgen.sim") / "worlds"
    for ext in (".toml", ".json"):
        candidate = folder / f"{name}{ext}"
        if candidate.is_file():
            return parse_world(candidate.read_bytes(), f"{name}{ext}", json_format=ext == ".json")
    raise MissingWorld(  # a missing input file: exit 2, as for every command
        f"{spec}: no such file, and not a bundled world "
        f"(bundled: {', '.join(bundled_worlds())})"
    )


def parse_world(data: bytes, origin: str, *, json_format: bool) -> World:
    """Parse and validate a world document; `origin` names it in error messages."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise WorldError(f"{origin}: not UTF-8 text (byte {exc.start})") from None
    if json_format:
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise WorldError(
                f"{origin}:{exc.lineno}:{exc.colno}: invalid JSON: {exc.msg}"
            ) from None
    else:
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise WorldError(f"{origin}: invalid TOML: {exc}") from None
    return _Validator(origin).build(doc)


class _Validator:
    """Validator: turns a parsed document into a World, naming the key of every problem."""

    def __init__(self, origin: str) -> None:
        self.origin = origin

    def fail(self, key: str, problem: str) -> WorldError:
        return WorldError(f"{self.origin}: {key}: {problem}")

    def table(self, doc: Any, key: str) -> dict[str, Any]:
        if not isinstance(doc, dict):
            raise self.fail(key, f"must be a table, got {_kind(doc)}")
        return doc

    def known(self, doc: dict[str, Any], key: str, allowed: set[str]) -> None:
        extra = sorted(set(doc) - allowed)
        if extra:
            raise self.fail(
                f"{key}.{extra[0]}" if key else extra[0],
                f"unknown key (allowed: {', '.join(sorted(allowed))})",
            )

    def number(self, value: Any, key: str, *, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"must be a number, got {_kind(value)}")
        v = float(value)
        if not math.isfinite(v):
            raise self.fail(key, f"must be finite, got {value}")
        if positive and v <= 0:
            raise self.fail(key, f"must be > 0, got {value}")
        return v

    def point(self, value: Any, key: str) -> Point:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(key, f"must be a pair [x, y] in cm, got {_short(value)}")
        return (self.number(value[0], f"{key}[0]"), self.number(value[1], f"{key}[1]"))

    def range_(self, value: Any, key: str) -> tuple[float, float]:
        lo, hi = self.point(value, key)
        if not lo < hi:
            raise self.fail(key, f"must be [low, high] with low < high, got [{lo:g}, {hi:g}]")
        return lo, hi

    def build(self, doc: Any) -> World:
        doc = self.table(doc, "document")
        self.known(
            doc,
            "",
            {
                "name",
                "description",
                "bounds",
                "start",
                "target",
                "waypoints",
                "obstacles",
                "tolerance_cm",
            },
        )
        name = doc.get("name", Path(self.origin).stem)
        if not isinstance(name, str) or not name:
            raise self.fail("name", "must be a non-empty string")
        description = doc.get("description", "")
        if not isinstance(description, str):
            raise self.fail("description", "must be a string")

        bounds = self.bounds(doc["bounds"]) if "bounds" in doc else None
        if "start" not in doc:
            raise self.fail("start", "missing (a table with x, y and theta_deg)")
        start_doc = self.table(doc["start"], "start")
        self.known(start_doc, "start", {"x", "y", "theta_deg"})
        start = Pose(
            self.number(start_doc.get("x", 0.0), "start.x"),
            self.number(start_doc.get("y", 0.0), "start.y"),
            math.radians(self.number(start_doc.get("theta_deg", 0.0), "start.theta_deg")),
        )

        tolerance = 3.0
        if "tolerance_cm" in doc:
            tolerance = self.number(doc["tolerance_cm"], "tolerance_cm", positive=True)
        if ("target" in doc) == ("waypoints" in doc):
            raise self.fail("target", "give exactly one of [target] or waypoints")
        if "target" in doc:
            t = self.table(doc["target"], "target")
            self.known(t, "target", {"x", "y", "tolerance_cm"})
            for k in ("x", "y"):
                if k not in t:
                    raise self.fail(f"target.{k}", "missing")
            waypoints: tuple[Point, ...] = (
                (self.number(t["x"], "target.x"), self.number(t["y"], "target.y")),
            )
            if "tolerance_cm" in t:
                tolerance = self.number(t["tolerance_cm"], "target.tolerance_cm", positive=True)
        else:
            wps = doc["waypoints"]
            if not isinstance(wps, list) or not wps:
                raise self.fail("waypoints", "must be a non-empty list of [x, y] pairs")
            waypoints = tuple(self.point(p, f"waypoints[{i}]") for i, p in enumerate(wps))

        obstacles_doc = doc.get("obstacles", [])
        if not isinstance(obstacles_doc, list):
            raise self.fail("obstacles", f"must be a list of tables, got {_kind(obstacles_doc)}")
        obstacles = tuple(self.obstacle(o, f"obstacles[{i}]") for i, o in enumerate(obstacles_doc))

        if bounds is not None:
            if not bounds.contains(start.x, start.y):
                raise self.fail("start", f"({start.x:g}, {start.y:g}) is outside the bounds")
            for i, (x, y) in enumerate(waypoints):
                if not bounds.contains(x, y):
                    key = "target" if "target" in doc else f"waypoints[{i}]"
                    raise self.fail(key, f"({x:g}, {y:g}) is outside the bounds")
        for i, shape in enumerate(obstacles):
            if distance_to_shape(start.x, start.y, shape) <= 0.0:
                raise self.fail(f"obstacles[{i}]", "covers the start position")
            for j, (x, y) in enumerate(waypoints):
                if distance_to_shape(x, y, shape) <= 0.0:
                    what = "the target" if len(waypoints) == 1 else f"waypoints[{j}]"
                    raise self.fail(f"obstacles[{i}]", f"covers {what} ({x:g}, {y:g})")
        return World(
            name=name,
            start=start,
            waypoints=waypoints,
            obstacles=obstacles,
            bounds=bounds,
            tolerance_cm=tolerance,
            description=description,
            source=self.origin,
        )

    def bounds(self, doc: Any) -> Bounds:
        b = self.table(doc, "bounds")
        self.known(b, "bounds", {"x", "y", "walls"})
        for k in ("x", "y"):
            if k not in b:
                raise self.fail(f"bounds.{k}", "missing ([low, high] in cm)")
        x0, x1 = self.range_(b["x"], "bounds.x")
        y0, y1 = self.range_(b["y"], "bounds.y")
        walls = b.get("walls", False)
        if not isinstance(walls, bool):
            raise self.fail("bounds.walls", f"must be true or false, got {_short(walls)}")
        return Bounds(x0, y0, x1, y1, walls)

    def obstacle(self, doc: Any, key: str) -> Shape:
        o = self.table(doc, key)
        kind = o.get("type")
        common = {"type", "name", "reflectance"}
        name = o.get("name", "")
        if not isinstance(name, str):
            raise self.fail(f"{key}.name", "must be a string")
        refl = 1.0
        if "reflectance" in o:
            refl = self.number(o["reflectance"], f"{key}.reflectance", positive=True)
            if refl > 1.0:
                raise self.fail(f"{key}.reflectance", f"must be in (0, 1], got {refl:g}")
        if kind == "circle":
            self.known(o, key, common | {"center", "radius"})
            if "center" not in o or "radius" not in o:
                raise self.fail(key, "a circle needs center = [x, y] and radius")
            cx, cy = self.point(o["center"], f"{key}.center")
            r = self.number(o["radius"], f"{key}.radius", positive=True)
            return Circle(cx, cy, r, name, refl)
        if kind == "rectangle":
            self.known(o, key, common | {"min", "max", "center", "size", "angle_deg"})
            if "min" in o or "max" in o:
                if "min" not in o or "max" not in o or "center" in o or "size" in o:
                    raise self.fail(key, "a rectangle needs either min + max or center + size")
                (x0, y0), (x1, y1) = (
                    self.point(o["min"], f"{key}.min"),
                    self.point(o["max"], f"{key}.max"),
                )
                if not (x0 < x1 and y0 < y1):
                    raise self.fail(f"{key}.max", "must be above and to the right of min")
                if "angle_deg" in o:
                    raise self.fail(f"{key}.angle_deg", "only with center + size")
                pts: tuple[Point, ...] = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
                return Polygon(pts, name, refl)
            if "center" not in o or "size" not in o:
                raise self.fail(key, "a rectangle needs either min + max or center + size")
            cx, cy = self.point(o["center"], f"{key}.center")
            w, h = self.point(o["size"], f"{key}.size")
            if w <= 0 or h <= 0:
                raise self.fail(f"{key}.size", f"must be positive, got [{w:g}, {h:g}]")
            a = math.radians(self.number(o.get("angle_deg", 0.0), f"{key}.angle_deg"))
            c, s = math.cos(a), math.sin(a)
            corners = ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2))
            pts = tuple((cx + c * u - s * v, cy + s * u + c * v) for u, v in corners)
            return Polygon(pts, name, refl)
        if kind == "polygon":
            self.known(o, key, common | {"points"})
            raw = o.get("points")
            if not isinstance(raw, list) or len(raw) < 3:
                raise self.fail(f"{key}.points", "must be a list of 3 or more [x, y] pairs")
            pts = tuple(self.point(p, f"{key}.points[{i}]") for i, p in enumerate(raw))
            if polygon_self_intersects(pts):
                raise self.fail(f"{key}.points", "the polygon's edges cross each other")
            if abs(polygon_area(pts)) < 1e-9:
                raise self.fail(f"{key}.points", "the polygon has no area")
            return Polygon(pts, name, refl)
        raise self.fail(f"{key}.type", f"must be circle, rectangle or polygon, got {_short(kind)}")


def _kind(value: Any) -> str:
    return {dict: "a table", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), type(value).__name__ if value is not None else "nothing"
    )


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."

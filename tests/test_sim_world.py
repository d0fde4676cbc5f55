"""World files: the bundled worlds load, and every kind of bad input gets one clear message."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from stampgen.sim.geometry import Circle, Polygon
from stampgen.sim.world import WorldError, bundled_worlds, load_world, parse_world

BASE = """
name = "t"
[start]
x = 0
y = 0
theta_deg = 90
[target]
x = 100
y = 50
"""


def parse(text: str) -> object:
    return parse_world(text.encode(), "w.toml", json_format=False)


def test_bundled_worlds_load() -> None:
    names = bundled_worlds()
    assert {"square", "square_obstacle", "waypoints_box"} <= set(names)
    for name in names:
        world = load_world(name)
        assert world.name == name
    w = load_world("square_obstacle")
    assert w.target == (100.0, 50.0)
    (can,) = w.obstacles
    assert isinstance(can, Circle)
    # the can sits on the straight line from the start to the target (y = x / 2)
    assert can.cy == pytest.approx(can.cx / 2)


def test_shapes_and_frames(tmp_path: Path) -> None:
    path = tmp_path / "w.toml"
    path.write_text(
        BASE
        + """
[[obstacles]]
type = "rectangle"
center = [50, 0]
size = [20, 10]
angle_deg = 90
[[obstacles]]
type = "rectangle"
min = [10, 60]
max = [30, 80]
reflectance = 0.3
"""
    )
    w = load_world(path)
    rotated, box = w.obstacles
    assert isinstance(rotated, Polygon) and isinstance(box, Polygon)
    # 20 x 10 turned by 90° becomes 10 wide and 20 tall around (50, 0)
    xs = [p[0] for p in rotated.points]
    ys = [p[1] for p in rotated.points]
    assert (min(xs), max(xs), min(ys), max(ys)) == pytest.approx((45, 55, -10, 10))
    assert box.reflectance == 0.3
    # start faces +y: the target (100, 50) is 50 ahead and 100 to the right (y = -100)
    assert w.to_robot_frame((100.0, 50.0)) == pytest.approx((50.0, -100.0))
    assert w.from_robot_frame((50.0, -100.0)) == pytest.approx((100.0, 50.0))
    assert w.start.theta == pytest.approx(math.pi / 2)


def test_json_world_and_waypoints(tmp_path: Path) -> None:
    path = tmp_path / "w.json"
    path.write_text('{"start": {"x": 1, "y": 2}, "waypoints": [[10, 0], [20, 5]]}')
    w = load_world(path)
    assert w.waypoints == ((10.0, 0.0), (20.0, 5.0)) and w.target == (20.0, 5.0)
    assert w.name == "w" and w.start.theta == 0.0


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            '[[obstacles]]\ntype = "circle"\ncenter = [5, 5]\nradius = -3\n',
            "obstacles[0].radius: must be > 0",
        ),
        (
            '[[obstacles]]\ntype = "blob"\n',
            "obstacles[0].type: must be circle, rectangle or polygon",
        ),
        (
            '[[obstacles]]\ntype = "circle"\ncentre = [5, 5]\nradius = 3\n',
            "obstacles[0].centre: unknown key",
        ),
        (
            '[[obstacles]]\ntype = "polygon"\npoints = [[0, 10], [10, 20], [10, 10], [0, 20]]\n',
            "obstacles[0].points: the polygon's edges cross each other",
        ),
        ('[[obstacles]]\ntype = "polygon"\npoints = [[0, 10], [10, 20]]\n', "3 or more"),
        (
            '[[obstacles]]\ntype = "circle"\ncenter = [0, 1]\nradius = 5\n',
            "covers the start position",
        ),
        (
            '[[obstacles]]\ntype = "rectangle"\nmin = [90, 40]\nmax = [110, 60]\n',
            "obstacles[0]: covers the target (100, 50)",
        ),
        (
            '[[obstacles]]\ntype = "circle"\ncenter = ["a", 1]\nradius = 5\n',
            "center[0]: must be a number",
        ),
        (
            '[[obstacles]]\ntype = "rectangle"\nmin = [5, 5]\nmax = [1, 9]\n',
            "must be above and to the right",
        ),
        ("[bounds]\nx = [0, 50]\ny = [-10, 60]\n", "target: (100, 50) is outside the bounds"),
        ("[bounds]\nx = [10, 0]\ny = [-10, 60]\n", "bounds.x: must be [low, high] with low < high"),
        (
            "[bounds]\nx = [-10, 150]\ny = [-10, 60]\nwalls = 1\n",
            "bounds.walls: must be true or false",
        ),
        ("tolerance = 3\n", "unknown key"),
    ],
)
def test_bad_worlds(extra: str, message: str) -> None:
    # keys before the first table header must stay top-level, so put plain keys first
    text = extra + BASE if not extra.startswith("[") else BASE + extra
    with pytest.raises(WorldError) as info:
        parse(text)
    assert message in info.value.message
    assert info.value.message.startswith("w.toml: ")


def test_structural_errors() -> None:
    with pytest.raises(WorldError, match="start: missing"):
        parse("[target]\nx = 1\ny = 2\n")
    with pytest.raises(WorldError, match="give exactly one of"):  # neither
        parse(BASE.replace("[target]\nx = 100\ny = 50\n", ""))
    with pytest.raises(WorldError, match="give exactly one of"):  # both
        parse("waypoints = [[1, 2]]\n" + BASE)
    with pytest.raises(WorldError, match=r"target.y: missing"):
        parse(BASE.replace("y = 50\n", ""))


def test_syntax_errors_name_line_and_column() -> None:
    with pytest.raises(WorldError) as info:
        parse_world(b'name = "x"\n[start\n', "bad.toml", json_format=False)
    assert "bad.toml: invalid TOML" in info.value.message and "line 2" in info.value.message
    with pytest.raises(WorldError) as info:
        parse_world(b'{"start": {"x": 1,,}}', "bad.json", json_format=True)
    assert info.value.message.startswith("bad.json:1:19: invalid JSON")


def test_unknown_world_lists_bundled() -> None:
    with pytest.raises(WorldError) as info:
        load_world("no_such_world")
    assert "not a bundled world" in info.value.message and "square_obstacle" in info.value.message

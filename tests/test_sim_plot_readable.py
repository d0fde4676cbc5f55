"""Plots people read (issue 14 s4): units, a key for success, --verify, collisions, seconds."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from click.testing import CliRunner  # noqa: E402

from stampgen.cli import main  # noqa: E402
from stampgen.sim.metrics import collision_points, summarize  # noqa: E402
from stampgen.sim.plot import label_step, second_ticks  # noqa: E402
from stampgen.sim.world import load_world  # noqa: E402


def svg_text(args: list[str], path: Path, exit_code: int = 0) -> str:
    """Run a command that plots to an SVG with real <text> elements, and return the words."""
    import matplotlib

    with matplotlib.rc_context({"svg.fonttype": "none"}):
        result = CliRunner().invoke(main, [*args, "--plot", str(path)],
                                    env={"STAMPGEN_PROJECT": "none"})
    assert result.exit_code == exit_code, result.stderr
    return " ".join(re.findall(r"<text[^>]*>([^<]*)</text>", path.read_text()))


def test_second_ticks_interpolate_whole_seconds() -> None:
    t = np.array([0.5, 1.5, 2.5])
    x = np.array([0.0, 10.0, 30.0])
    y = np.array([0.0, 0.0, 10.0])
    # 1 s is half way from 0.5 to 1.5 (x 5); 2 s half way from 1.5 to 2.5 (x 20, y 5)
    assert second_ticks(t, x, y) == [(1, 5.0, 0.0), (2, 20.0, 5.0)]
    assert second_ticks(np.array([0.0]), np.array([0.0]), np.array([0.0])) == []
    assert [label_step(n) for n in (5, 8, 12, 40, 60, 600)] == [1, 1, 2, 5, 10, 120]


def test_collision_points_are_the_collisions_summarize_counts() -> None:
    world = load_world("square_obstacle")  # a can of radius 8 cm at (50, 25)
    xs = np.linspace(0.0, 100.0, 201)
    ys = np.full_like(xs, 25.0)  # straight through the disc: one contact
    points = collision_points(world, xs, ys, 7.0)
    s = summarize(world, xs / 10.0, xs, ys, 7.0)
    assert len(points) == s.collisions == 1
    # 8 + 7 (body) = 15 cm from x 50: at x 35 the body just touches (gap 0), at 35.5 it overlaps
    assert points == [(35.5, 25.0)]


def test_path_plot_marks_collision_seconds_and_keeps_the_legend_off_the_target(
        tmp_path: Path) -> None:
    words = svg_text(["simulate", "--k1", "1", "--k2", "10", "--world", "square_obstacle",
                      "--template", "path_following"], tmp_path / "hit.svg",
                     exit_code=1)  # without avoidance it hits the can: the mission fails
    assert "collision (body touches)" in words
    assert "one dot a second" in words
    assert "4 s" in words and "8 s" in words  # reached at 8.00 s: labels every 2 s


def test_the_path_legend_sits_below_the_axes(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    from stampgen.sim import plot

    plt = plot.pyplot()
    kept: list[object] = []
    monkeypatch.setattr(plt, "close", kept.append)  # keep the figure to measure it
    world = load_world("square")
    x = np.linspace(0.0, 100.0, 50)
    track = plot.Track("run", x, x / 2, t=np.linspace(0.0, 10.0, 50))
    plot.plot_tracks(tmp_path / "p.png", world, [track], title="t")
    (fig,) = kept
    fig.canvas.draw()  # type: ignore[attr-defined]
    ax = fig.axes[0]  # type: ignore[attr-defined]
    legend = ax.get_legend().get_window_extent()
    assert legend.y1 < ax.get_window_extent().y0  # nothing inside the axes is covered
    monkeypatch.undo()
    plt.close(fig)


def test_sweep_plot_has_units_a_success_key_and_the_verified_pairs(tmp_path: Path) -> None:
    words = svg_text(["sweep", "--k1", "1:3:3", "--k2", "5:15:3", "--max-time", "30",
                      "--verify", "2"], tmp_path / "sweep.svg")
    assert words.count("k1 (1/s)") == 2 and words.count("k2 (1/s)") == 2
    assert "reaches the target" in words and "misses, collides or leaves the platform" in words
    assert "--verify: reached on the virtual BS2" in words
    words = svg_text(["sweep", "--k1", "1:3:3", "--k2", "5:15:3", "--max-time", "30"],
                     tmp_path / "plain.svg")
    assert "--verify" not in words

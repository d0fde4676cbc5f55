"""Pictures of runs and sweeps (matplotlib, from the optional `plot` extra).

Plots are written with the non-interactive Agg backend and `write_atomic`, so they work on a
headless CI machine and a reader never sees half a PNG.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stampgen.errors import StampgenError, UsageError
from stampgen.files import write_atomic
from stampgen.sim.geometry import Circle
from stampgen.sim.sweep import SweepResult
from stampgen.sim.world import World


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, or a clear error naming the extra to install."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise StampgenError(
            "plotting needs matplotlib, which is not installed: pip install 'stampgen[plot]'"
        ) from None
    return plt


#: what --plot can write, chosen by the file's extension
PLOT_FORMATS = ("png", "svg", "pdf")


def plot_format(path: str | Path) -> str:
    """The image format a plot path asks for by its extension, or a UsageError listing them."""
    ext = Path(path).suffix.lower().lstrip(".")
    if ext not in PLOT_FORMATS:
        shown = f".{ext}" if ext else "no extension"
        raise UsageError(f"--plot {path}: {shown} is not a format stampgen writes; end the name "
                         f"in {', '.join('.' + f for f in PLOT_FORMATS)}")
    return ext


@dataclass(frozen=True)
class Track:
    """One path to draw: its label, points and line style."""

    label: str
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    style: str = "-"
    color: str = "tab:blue"
    t: NDArray[np.float64] | None = None  #: time of each point (s), for ticks along the path


def second_ticks(t: NDArray[np.float64], x: NDArray[np.float64],
                 y: NDArray[np.float64]) -> list[tuple[int, float, float]]:
    """(second, x, y) where the path is at each whole second of its time (interpolated)."""
    if len(t) < 2:
        return []
    out = []
    for s in range(int(math.ceil(float(t[0]))), int(math.floor(float(t[-1]))) + 1):
        out.append((s, float(np.interp(s, t, x)), float(np.interp(s, t, y))))
    return out


def label_step(seconds: int) -> int:
    """Label every second tick for a short run, fewer for long ones (about 8 labels at most)."""
    for step in (1, 2, 5, 10, 20, 30, 60):
        if seconds / step <= 8:
            return step
    return 120


def draw_world(ax: Any, world: World, body_radius: float) -> None:
    """Platform, obstacles, start pose and target(s) on a matplotlib Axes."""
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Polygon as PolygonPatch
    from matplotlib.patches import Rectangle

    b = world.bounds
    if b is not None:
        ax.add_patch(
            Rectangle(
                (b.x_min, b.y_min),
                b.x_max - b.x_min,
                b.y_max - b.y_min,
                facecolor="#f4f1ea",
                edgecolor="#444" if b.walls else "#bbb",
                linewidth=3 if b.walls else 1,
                zorder=0,
            )
        )
    for i, shape in enumerate(world.obstacles):
        if isinstance(shape, Circle):
            patch = CirclePatch((shape.cx, shape.cy), shape.r)
        else:
            patch = PolygonPatch(np.asarray(shape.points), closed=True)
        patch.set(
            facecolor="#777", edgecolor="#333", zorder=2, label="obstacle" if i == 0 else None
        )
        ax.add_patch(patch)
    s = world.start
    ax.add_patch(
        CirclePatch(
            (s.x, s.y),
            body_radius,
            fill=False,
            edgecolor="#2a7",
            zorder=3,
            label="start: robot body and heading",
        )
    )
    ax.annotate(
        "",
        xy=(
            s.x + 1.6 * body_radius * math.cos(s.theta),
            s.y + 1.6 * body_radius * math.sin(s.theta),
        ),
        xytext=(s.x, s.y),
        arrowprops={"arrowstyle": "->", "color": "#2a7"},
        zorder=3,
    )
    for i, (wx, wy) in enumerate(world.waypoints):
        last = i == len(world.waypoints) - 1
        ax.add_patch(
            CirclePatch(
                (wx, wy),
                world.tolerance_cm,
                fill=False,
                edgecolor="#c33" if last else "#e90",
                zorder=3,
            )
        )
        label = None
        if last:
            label = f"target (circle: {world.tolerance_cm:g} cm tolerance)"
        elif i == 0:
            label = "waypoint"
        ax.plot(
            [wx],
            [wy],
            "x" if last else "+",
            color="#c33" if last else "#e90",
            zorder=3,
            linestyle="none",
            label=label,
        )


def plot_tracks(
    path: str | Path,
    world: World,
    tracks: Sequence[Track],
    *,
    title: str,
    body_radius: float = 7.0,
    marks: Sequence[tuple[float, float]] = (),
    note: str = "",
    collisions: Sequence[tuple[float, float]] = (),
) -> Path:
    """World + paths (+ optional marks, e.g. where the IR saw something) as a PNG, SVG or PDF.

    A track with times gets a tick at every second (labelled sparsely); `collisions` are
    where the body began to touch something. The legend goes below the axes, so it never
    hides the target or a path.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 6.0), dpi=110)
    try:
        draw_world(ax, world, body_radius)
        for tr in tracks:
            ax.plot(tr.x, tr.y, tr.style, color=tr.color, label=tr.label, linewidth=1.6, zorder=4)
            if len(tr.x):
                ax.plot([tr.x[-1]], [tr.y[-1]], "o", color=tr.color, markersize=4, zorder=5)
            ticks = second_ticks(tr.t, tr.x, tr.y) if tr.t is not None else []
            if ticks:
                step = label_step(ticks[-1][0])
                _, tx, ty = zip(*ticks, strict=True)
                ax.plot(tx, ty, "o", markerfacecolor="white", markeredgecolor=tr.color,
                        markersize=3.5, markeredgewidth=1.0, linestyle="none", zorder=5,
                        label=f"{tr.label}: one dot a second")
                # no label on top of the last one (the robot slows down near the goal)
                room = 0.06 * max(float(np.ptp(tr.x)), float(np.ptp(tr.y)), 1.0)
                last: tuple[float, float] | None = None
                for s, sx, sy in ticks:
                    if s % step or s == 0:
                        continue
                    if last is not None and math.hypot(sx - last[0], sy - last[1]) < room:
                        continue
                    ax.annotate(f"{s} s", (sx, sy), textcoords="offset points",
                                xytext=(4, -9), fontsize=6, color=tr.color, zorder=6)
                    last = (sx, sy)
        if marks:
            mx, my = zip(*marks, strict=True)
            ax.plot(mx, my, ".", color="#d22", markersize=3, label="IR sees an obstacle", zorder=5)
        if collisions:
            cx, cy = zip(*collisions, strict=True)
            ax.plot(cx, cy, "X", color="#d00", markeredgecolor="black", markersize=9,
                    linestyle="none", zorder=7, label="collision (body touches)")
        ax.set_aspect("equal")
        ax.set_xlabel("x (cm)")
        ax.set_ylabel("y (cm)")
        ax.set_title(title, fontsize=10, pad=18 if note else 6)
        if note:  # the outcome, as a subtitle
            ax.text(0.5, 1.01, note, transform=ax.transAxes, fontsize=8, ha="center", va="bottom")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=7,
                  framealpha=0.9)
        ax.grid(True, alpha=0.3)
        if world.bounds is not None:
            b = world.bounds
            ax.set_xlim(b.x_min - 5, b.x_max + 5)
            ax.set_ylim(b.y_min - 5, b.y_max + 5)
        return _save(fig, path)
    finally:
        plt.close(fig)


def plot_sweep(path: str | Path, result: SweepResult, *, title: str,
               verified: Sequence[tuple[float, float, bool]] = ()) -> Path:
    """Two maps over the (k1, k2) grid: success, and time to target where successful.

    `verified` are the (k1, k2, reached) pairs re-run on the virtual BS2 (`sweep --verify`),
    marked on both maps.
    """
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10.0, 4.2), dpi=110)
    try:
        extent = _extent(result.k1, result.k2)
        ax1.imshow(
            result.success.astype(float),
            origin="lower",
            extent=extent,
            aspect="auto",
            cmap="RdYlGn",
            vmin=0,
            vmax=1,
            interpolation="nearest",
        )
        ax1.set_title(f"success: {int(result.success.sum())} of {result.success.size}", fontsize=10)
        from matplotlib.patches import Patch

        cmap = plt.get_cmap("RdYlGn")
        handles = [Patch(facecolor=cmap(1.0), edgecolor="#555", label="reaches the target"),
                   Patch(facecolor=cmap(0.0), edgecolor="#555",
                         label="misses, collides or leaves the platform")]
        t = np.where(result.success, result.time_s, np.nan)
        # a few very slow pairs (k1 near 0) would stretch the scale over everything else:
        # colour the fastest 95 % and show the slower ones at the scale's end
        ok = t[np.isfinite(t)]
        top = float(np.percentile(ok, 95)) if ok.size else None
        im = ax2.imshow(
            t,
            origin="lower",
            extent=extent,
            aspect="auto",
            cmap="viridis_r",
            interpolation="nearest",
            vmax=top,
        )
        slower = ok.size and top is not None and float(ok.max()) > top
        fig.colorbar(im, ax=ax2, label="time to target (s)", extend="max" if slower else "neither")
        ax2.set_title("time to target (successful pairs)", fontsize=10)
        for ax in (ax1, ax2):  # units: the gains of eq. (4) are rates
            ax.set_xlabel("k1 (1/s)")
            ax.set_ylabel("k2 (1/s)")
        if verified:
            for ax in (ax1, ax2):
                for k1, k2, reached in verified:
                    ax.plot([k1], [k2], "o" if reached else "X", markersize=8,
                            markerfacecolor="white" if reached else "#d00",
                            markeredgecolor="black", markeredgewidth=1.2, linestyle="none",
                            zorder=5)
            from matplotlib.lines import Line2D

            kinds = {reached for _, _, reached in verified}
            if True in kinds:
                handles.append(Line2D([], [], marker="o", linestyle="none",
                                      markerfacecolor="white", markeredgecolor="black",
                                      label="--verify: reached on the virtual BS2"))
            if False in kinds:
                handles.append(Line2D([], [], marker="X", linestyle="none",
                                      markerfacecolor="#d00", markeredgecolor="black",
                                      label="--verify: missed on the virtual BS2"))
        ax1.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
                   fontsize=7, framealpha=0.9)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        return _save(fig, path)
    finally:
        plt.close(fig)


def _extent(k1: NDArray[np.float64], k2: NDArray[np.float64]) -> tuple[float, float, float, float]:
    def edges(v: NDArray[np.float64]) -> tuple[float, float]:
        if len(v) == 1:
            return float(v[0]) - 0.5, float(v[0]) + 0.5
        step = (float(v[-1]) - float(v[0])) / (len(v) - 1)
        return float(v[0]) - step / 2, float(v[-1]) + step / 2

    return (*edges(k1), *edges(k2))


#: no creation date in the file, so the same run gives the same bytes
_FIXED_METADATA: dict[str, dict[str, Any]] = {
    "png": {}, "svg": {"Date": None}, "pdf": {"CreationDate": None}}


def _save(fig: Any, path: str | Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format=plot_format(path), bbox_inches="tight", pad_inches=0.1,
                metadata=_FIXED_METADATA[plot_format(path)])
    return write_atomic(path, buf.getvalue())


def plot_population(
    path: str | Path,
    world: World,
    panels: Sequence[tuple[Sequence[Any], str]],
    *,
    title: str,
    body_radius: float = 7.0,
) -> Path:
    """One panel per population: every robot's path, green if it succeeded, red if not.

    `panels`: (runs, caption) pairs; a run has `.x`, `.y` and `.success` (montecarlo.RobotRun).
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(6.0 * len(panels), 5.6), dpi=110,
                             squeeze=False)
    try:
        for ax, (runs, caption) in zip(axes[0], panels, strict=True):
            draw_world(ax, world, body_radius)
            good = sum(1 for r in runs if r.success)
            for r in runs:
                color = "tab:green" if r.success else "tab:red"
                ax.plot(r.x, r.y, "-", color=color, linewidth=0.7, alpha=0.6, zorder=4)
                if len(r.x):
                    ax.plot([r.x[-1]], [r.y[-1]], ".", color=color, markersize=3, zorder=5)
            ax.plot([], [], "-", color="tab:green", label="reached, no collision")
            ax.plot([], [], "-", color="tab:red", label="missed or collided")
            ax.set_aspect("equal")
            ax.set_xlabel("x (cm)")
            ax.set_ylabel("y (cm)")
            ax.set_title(f"{caption}\n{good} of {len(runs)} succeed", fontsize=9)
            ax.legend(loc="upper left", fontsize=7, framealpha=0.9)
            ax.grid(True, alpha=0.3)
            if world.bounds is not None:
                b = world.bounds
                ax.set_xlim(b.x_min - 5, b.x_max + 5)
                ax.set_ylim(b.y_min - 5, b.y_max + 5)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        return _save(fig, path)
    finally:
        plt.close(fig)

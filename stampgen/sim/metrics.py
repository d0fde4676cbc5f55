"""How well a run went: the summary `simulate` prints and `sweep` ranks by.

The fields are the ones the issue names: `reached` (ended within the world's tolerance of the
target without any collision on the way: a robot that hit the can did not complete the
mission, in `simulate` as in `sweep`), `time_s` (first time within that tolerance, None if
never, counted from the first trace row: for the firmware that is its first servo pulse,
after the start-up beep),
`final_error_cm`, `min_clearance_cm` (closest approach of the robot's body to an obstacle or
wall, None in an empty world) and `collisions` (how many times the body came into contact with
an obstacle or left the bounds; each contact counts once however long it lasts).

`mission_failure` is the verdict `simulate`'s exit code follows: a mission succeeds only when
the target was reached with no collision and the program did not crash.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stampgen.sim.geometry import clearance
from stampgen.sim.world import World


@dataclass(frozen=True)
class Summary:
    """One run's outcome (all lengths in cm, times in s)."""

    reached: bool
    time_s: float | None
    final_error_cm: float
    min_clearance_cm: float | None
    collisions: int
    duration_s: float
    path_length_cm: float

    def as_dict(self) -> dict[str, Any]:
        return {k: _round(v) for k, v in asdict(self).items()}


def _round(v: Any) -> Any:
    return round(v, 3) if isinstance(v, float) else v


def body_clearance(
    world: World, xs: NDArray[np.float64], ys: NDArray[np.float64], body_radius: float
) -> NDArray[np.float64]:
    """Per sample: gap between the body and the nearest obstacle or wall (negative = overlap).

    Bounds count as walls here whether or not the sensors can see them: leaving the platform
    is a collision either way.
    """
    gap = np.full(xs.shape, np.inf)
    for shape in world.obstacles:
        gap = np.minimum(gap, clearance(xs, ys, shape) - body_radius)
    b = world.bounds
    if b is not None:
        inner = np.minimum.reduce([xs - b.x_min, b.x_max - xs, ys - b.y_min, b.y_max - ys])
        gap = (
            np.minimum(gap, inner - body_radius)
            if b.walls
            else np.minimum(gap, np.where(inner < 0, inner, np.inf))
        )
    return gap


def summarize(
    world: World,
    t: NDArray[np.float64],
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    body_radius: float,
    contacts: int = 0,
    deepest_cm: float = 0.0,
) -> Summary:
    """Summary of one trajectory sampled at times t (the samples must be in time order).

    `contacts`, `deepest_cm`: what the simulated robot counted against solid obstacles (the
    trace never shows those: the body was pushed back out before each row was recorded).
    """
    gx, gy = world.target
    dist = np.hypot(xs - gx, ys - gy)
    # waypoints: the target only counts once every earlier waypoint was passed within tolerance
    first = 0
    for wx, wy in world.waypoints[:-1]:
        near = np.nonzero(
            np.hypot(xs[first:] - wx, ys[first:] - wy) <= max(world.tolerance_cm, 5.0)
        )[0]
        if near.size == 0:
            first = len(xs)
            break
        first += int(near[0])
    inside = np.nonzero(dist[first:] <= world.tolerance_cm)[0]
    time_s = float(t[first + inside[0]] - t[0]) if inside.size else None
    gap = body_clearance(world, xs, ys, body_radius)
    has_obstacles = bool(world.obstacles) or (world.bounds is not None and world.bounds.walls)
    touching = gap < 0.0
    contacts += int(
        np.count_nonzero(touching[1:] & ~touching[:-1]) + (touching[0] if touching.size else 0)
    )
    min_gap = float(gap.min()) if gap.size and has_obstacles else None
    if deepest_cm > 0.0 and min_gap is not None:
        min_gap = min(min_gap, -deepest_cm)
    length = float(np.sum(np.hypot(np.diff(xs), np.diff(ys)))) if xs.size > 1 else 0.0
    final_error = float(dist[-1]) if dist.size else math.inf
    return Summary(
        reached=final_error <= world.tolerance_cm and first < len(xs) and contacts == 0,
        time_s=time_s,
        final_error_cm=final_error,
        min_clearance_cm=min_gap,
        collisions=contacts,
        duration_s=float(t[-1]) if t.size else 0.0,
        path_length_cm=length,
    )


def collision_points(
    world: World, xs: NDArray[np.float64], ys: NDArray[np.float64], body_radius: float
) -> list[tuple[float, float]]:
    """Where each contact began (the samples `summarize` counts as its collisions)."""
    touching = body_clearance(world, xs, ys, body_radius) < 0.0
    if not touching.size:
        return []
    starts = np.nonzero(touching & ~np.concatenate(([False], touching[:-1])))[0]
    return [(float(xs[i]), float(ys[i])) for i in starts]


def path_deviation(
    xa: NDArray[np.float64],
    ya: NDArray[np.float64],
    xb: NDArray[np.float64],
    yb: NDArray[np.float64],
) -> float:
    """Largest distance from a point of path A to the polyline of path B (cm).

    "Stays within 5 cm of the float model's path" means this is at most 5 with A the emulated
    run and B the host model.
    """
    if len(xb) == 1:
        return float(np.hypot(xa - xb[0], ya - yb[0]).max())
    ax, ay = xb[:-1][None, :], yb[:-1][None, :]
    dx, dy = np.diff(xb)[None, :], np.diff(yb)[None, :]
    den = dx * dx + dy * dy
    den = np.where(den == 0.0, 1.0, den)
    px, py = xa[:, None], ya[:, None]
    t = np.clip(((px - ax) * dx + (py - ay) * dy) / den, 0.0, 1.0)
    d = np.hypot(ax + t * dx - px, ay + t * dy - py).min(axis=1)
    return float(d.max())


#: how a run's end reads in a failure message (SimResult.reason)
_ENDINGS = {
    "end": "the program ended (END)",
    "stop": "the program stopped (STOP)",
    "input": "the program stopped waiting for serial input that never came",
    "time": "the time limit ran out",
    "rest": "the robot came to rest",
}


def mission_failure(
    summary: Summary,
    tolerance_cm: float,
    ended: str,
    virtual_s: float,
    crash: str | None = None,
) -> str | None:
    """Why the mission failed, in one line, or None when it succeeded.

    Success is the target reached (within `tolerance_cm` at the end) with no collision, by a
    program that did not crash: a CI job must fail on anything less.
    """
    reasons = []
    if ended == "crash":
        detail = f": {crash}" if crash else ""
        reasons.append(f"the program crashed at {virtual_s:.2f} s{detail}")
    if summary.collisions:
        n = summary.collisions
        reasons.append(
            f"{n} collision{'s' if n != 1 else ''} (the body touched an obstacle or left the "
            "platform)"
        )
    if not summary.reached:
        how = _ENDINGS.get(ended)
        reasons.append(
            f"did not reach the target: final error {summary.final_error_cm:.1f} cm "
            f"(tolerance {tolerance_cm:g} cm)" + (f"; {how} at {virtual_s:.2f} s" if how else "")
        )
    return "; ".join(reasons) if reasons else None

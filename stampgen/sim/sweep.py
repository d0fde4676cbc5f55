"""`stampgen sweep`: the host float model over a whole (k1, k2) grid at once.

Every pair runs the design package's reference model (`stampgen.design.reference.simulate`,
eq. 4 with the firmware's wheel-speed saturation, sampled at the firmware's loop period) from
the world's start pose to its target or waypoints, all pairs in one vectorised numpy run. With
`avoidance` (the firmware `--verify` builds for a world with obstacles avoids them) the model's
IR headlights see the obstacles and walls and it swerves by eq. (5) as that firmware does. The
result says, per pair, whether it ended within the world's tolerance, when it first got there,
how far off it ended and, in a world with obstacles, how close the body came to them, sampled
every few loops. Success = reached without touching anything or leaving the bounds, for a
pair `stampgen build` accepts (`refused` marks the others; the model caps d at the firmware's
DistCap in v = k1 d cos(alpha), as the firmware does).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stampgen.design.reference import Avoidance, simulate
from stampgen.design.robot import DEFAULT_ROBOT, Robot
from stampgen.sim.errors import SimValueError
from stampgen.sim.geometry import clearance
from stampgen.sim.world import World

#: sweeps larger than this many pairs are refused (memory and time stay bounded)
MAX_PAIRS = 1_000_000
#: pairs per chunk when progress is reported (a million-pair sweep reports 50 times)
PROGRESS_PAIRS = 20_000
#: bytes of recorded trajectory per chunk when clearances are needed
_CHUNK_BYTES = 150e6
#: clearances to obstacles are measured every this many control periods (about 0.2 s, 3 cm of
#: travel); a world with bounds only is checked every 8 (a path that leaves the platform and
#: comes back between two checks would go less than ~1.5 cm beyond the edge). Copying every
#: step's state would cost four times the model itself.
_RECORD_EVERY = 4
_RECORD_EVERY_BOUNDS = 8


def parse_range(text: str, name: str) -> NDArray[np.float64]:
    """'A:B:N' → N evenly spaced values from A to B; 'A' → just A. Gains must be finite and ≥ 0.

    `name` is the gain's (`k1`), for the error's message."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            values = np.array([float(parts[0])])
        elif len(parts) == 3:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 1:
                raise ValueError
            values = np.linspace(a, b, n)
        else:
            raise ValueError
    except ValueError:
        raise SimValueError(
            f"{name} {text!r}: expected A:B:N (N ≥ 1 values from A to B) or a single value",
            name=name, value=text) from None
    if not np.all(np.isfinite(values)) or np.any(values < 0):
        raise SimValueError(f"{name} {text!r}: gains must be finite and ≥ 0", name=name,
                            value=text)
    return values


@dataclass(frozen=True)
class SweepResult:
    """Per-pair outcomes on the grid; arrays are (len(k2), len(k1)), row = k2, column = k1."""

    k1: NDArray[np.float64]
    k2: NDArray[np.float64]
    reached: NDArray[np.bool_]
    collided: NDArray[np.bool_]  #: touched an obstacle or left the bounds on the way
    time_s: NDArray[np.float64]  #: NaN where the target was never reached
    final_error_cm: NDArray[np.float64]
    min_clearance_cm: NDArray[np.float64] | None
    duration_s: float
    period_s: float
    #: pairs `stampgen build` refuses (a multiplier or the turning term does not fit 16 bits)
    refused: NDArray[np.bool_] | None = None

    @property
    def success(self) -> NDArray[np.bool_]:
        """Reached the target without a collision, with gains `build` accepts."""
        ok = self.reached & ~self.collided
        return ok if self.refused is None else ok & ~self.refused

    def ranked(self) -> list[tuple[float, float, float]]:
        """(k1, k2, time_s) of the successful pairs, fastest first (ties: smaller gains first)."""
        rows = []
        for j, k2 in enumerate(self.k2):
            for i, k1 in enumerate(self.k1):
                if self.success[j, i]:
                    rows.append((float(k1), float(k2), float(self.time_s[j, i])))
        rows.sort(key=lambda r: (r[2], r[0] + r[1]))
        return rows


def sweep(
    k1s: NDArray[np.float64],
    k2s: NDArray[np.float64],
    world: World,
    *,
    duration_s: float = 60.0,
    period_s: float = 0.0246,
    robot: Robot = DEFAULT_ROBOT,
    stop_radius_cm: float = 1.0,
    body_radius_cm: float = 7.0,
    avoidance: Avoidance | None = None,
    progress: Callable[[int], None] | None = None,
) -> SweepResult:
    """Run the host model for every (k1, k2) on the grid; see the module docstring.

    `progress`, if given, is called with the number of pairs finished after each chunk of at
    most `PROGRESS_PAIRS` (a sweep is otherwise one or a few numpy runs that report nothing).
    """
    n = len(k1s) * len(k2s)
    if n > MAX_PAIRS:
        raise SimValueError(f"the sweep has {n} pairs; at most {MAX_PAIRS} are allowed",
                            value=n)
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise SimValueError(f"duration_s must be a positive number of seconds, got "
                            f"{duration_s:g}", name="duration_s", value=duration_s)
    k1g, k2g = np.meshgrid(k1s, k2s)  # (len(k2), len(k1))
    from stampgen.design.plan import gain_grid

    caps, refused = gain_grid(k1s, k2s, robot)
    capg = np.broadcast_to(np.where(np.isnan(caps), np.inf, caps)[None, :], k1g.shape).ravel()
    common = model_args(world, duration_s, period_s, robot, stop_radius_cm)
    if avoidance is not None and world.sensed:
        common.update(obstacles=world.sensed, avoidance=avoidance)
    flat1, flat2 = k1g.ravel(), k2g.ravel()
    needs_paths = bool(world.obstacles) or world.bounds is not None
    # clearances need the paths: record every few loops, in chunks that fit in memory
    every = _RECORD_EVERY if world.obstacles else _RECORD_EVERY_BOUNDS
    steps = int(round(duration_s / period_s)) // every + 2
    chunk = max(1, int(_CHUNK_BYTES // (steps * 3 * 8))) if needs_paths else n
    if progress is not None:
        chunk = min(chunk, PROGRESS_PAIRS)
    dists, arrivals, gaps = [], [], []
    for lo in range(0, n, chunk):
        part1, part2 = flat1[lo : lo + chunk], flat2[lo : lo + chunk]
        tr = simulate(part1, part2, record_every=every if needs_paths else None,
                      dist_cap=capg[lo : lo + chunk], **common)
        gaps.append(
            _min_gap(world, tr.x, tr.y, body_radius_cm)
            if needs_paths
            else np.full(len(part1), np.inf)
        )
        dists.append(tr.distance)
        arrivals.append(tr.t_arrive)
        if progress is not None:
            progress(len(part1))
    distance, t_arrive, gap = map(np.concatenate, (dists, arrivals, gaps))
    sees_obstacles = bool(world.obstacles) or (world.bounds is not None and world.bounds.walls)
    shape = k1g.shape
    return SweepResult(
        k1=np.asarray(k1s, dtype=float),
        k2=np.asarray(k2s, dtype=float),
        reached=(distance <= world.tolerance_cm).reshape(shape),
        collided=(gap < 0.0).reshape(shape),
        time_s=t_arrive.reshape(shape),
        final_error_cm=distance.reshape(shape),
        min_clearance_cm=gap.reshape(shape) if sees_obstacles else None,
        duration_s=duration_s,
        period_s=period_s,
        refused=refused,
    )


def _min_gap(
    world: World, xs: NDArray[np.float64], ys: NDArray[np.float64], body_radius: float
) -> NDArray[np.float64]:
    """Per run (column): the smallest body gap over the recorded instants, as in `body_clearance`.

    The bounds only need each run's extreme coordinates, which is much cheaper than a gap per
    sample.
    """
    gap = np.full(xs.shape[1], np.inf)
    for shape in world.obstacles:
        per_sample = clearance(xs.ravel(), ys.ravel(), shape).reshape(xs.shape)
        gap = np.minimum(gap, per_sample.min(axis=0) - body_radius)
    b = world.bounds
    if b is not None:
        inner = np.minimum.reduce(
            [
                xs.min(axis=0) - b.x_min,
                b.x_max - xs.max(axis=0),
                ys.min(axis=0) - b.y_min,
                b.y_max - ys.max(axis=0),
            ]
        )
        gap = np.minimum(
            gap, inner - body_radius if b.walls else np.where(inner < 0, inner, np.inf)
        )
    return gap


def host_trajectory(
    k1: float,
    k2: float,
    world: World,
    *,
    duration_s: float = 60.0,
    period_s: float = 0.0246,
    robot: Robot = DEFAULT_ROBOT,
    stop_radius_cm: float = 1.0,
    avoidance: Avoidance | None = None,
    dist_cap_cm: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(t, x, y) of the host float model for one gain pair: the yardstick drawn on plots.

    With `avoidance` (obstacle_avoidance firmware) the model's IR headlights see the world's
    obstacles and walls and it steers by eq. (5) as that firmware does. `dist_cap_cm`: the
    firmware's DistCap (None: the one `build` gives these gains).
    """
    args = model_args(world, duration_s, period_s, robot, stop_radius_cm)
    if avoidance is not None:
        args.update(obstacles=world.sensed, avoidance=avoidance)
    if dist_cap_cm is None:
        from stampgen.design.plan import gain_grid

        cap = float(gain_grid([k1], [k2], robot)[0][0])
        dist_cap_cm = None if math.isnan(cap) else cap
    tr = simulate(k1, k2, dist_cap=dist_cap_cm, **args)
    return tr.t, tr.x[:, 0], tr.y[:, 0]


def model_args(
    world: World, duration_s: float, period_s: float, robot: Robot, stop_radius_cm: float
) -> dict[str, Any]:
    """The reference model's arguments for a world: the firmware's saturation and sampling."""
    return {
        "start": (world.start.x, world.start.y, world.start.theta),
        "goals": world.waypoints,
        "duration": duration_s,
        "dt": period_s,
        "wheelbase": robot.wheelbase_cm,
        "v_max": robot.v_max_cm_s,
        "stop_radius": stop_radius_cm,
        "arrive_radius": world.tolerance_cm,
    }

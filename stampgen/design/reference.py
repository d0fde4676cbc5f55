"""The host reference model: the paper's closed loop in float, many runs at once.

It is the yardstick for the fixed-point firmware: the same law, sampled like the firmware
(controls computed once per loop period `dt` and held), with the exact float arithmetic the
BS2 does not have. Eq. (1), the unicycle, is integrated over each period with the midpoint rule
(second order; the step is small against the 0.1 s heading time constant of k2 = 10).

Stable API (the simulation engineer's `sweep` and plots use it)::

    traj = simulate(k1, k2, start=(0, 0, 0), goals=[(100, 50)], duration=60.0, dt=0.0246,
                    wheelbase=10.6, v_max=None, stop_radius=0.0, waypoint_radius=5.0,
                    arrive_radius=1.0, record_every=1, quadrants=4,
                    obstacles=(), avoidance=None)

`k1`, `k2` and the rows of `start` (an (N, 3) array of x cm, y cm, theta rad, or one pose)
broadcast against each other to N runs. `v_max=None` is the ideal unicycle of the paper; a
number (cm/s) adds the firmware's saturation (both wheels scaled together). A run stops for good
when it comes within `stop_radius` of its last goal (the firmware's stop radius); intermediate
waypoints are passed at `waypoint_radius`. With `record_every=None` only the final state is kept
(constant memory for large sweeps); otherwise every `record_every`-th step is recorded.

Obstacles (optional): `obstacles` are what the two IR headlights can see, in the same frame as
`start` and `goals`: circles (an object with `cx, cy, r`, or a tuple `(cx, cy, r)`) and
rectangles or other polygons (an object with `points`, or a sequence of three or more (x, y)
corners); an object's `reflectance` (0..1] shortens the range by its square root, as in the
simulator. With obstacles the model does what the obstacle_avoidance firmware does once per
control period: look with both headlights (`IrHeadlights`, a cone per side, robot.md 4.3); on a
sighting remember which side(s) saw it and steer for `Avoidance.hold` periods by eq. (5) -- eq. (4)
with d = d_r and alpha = +beta (seen on the right: turn left), -beta (seen on the left) or
180 deg - beta (both: back away, turning) -- instead of at the goal, neither passing waypoints nor
stopping meanwhile. Without obstacles nothing changes (and nothing is computed for them).
`dt` should then be the firmware's control period (passes A + B), so `hold` counts what its
HoldCycles counts; `Trajectories.avoid_steps` says how many periods each run spent in eq. (5),
and `ir_sees(x, y, theta, obstacles)` is the detector model on its own, for any poses.

Behaviour worth knowing (robot.md 2.2, and tested): with k2 > 0 the bearing decays as
alpha0 e^(-k2 t); with k2 = 0 it stays at alpha0 for ever and the robot spirals in
logarithmically (d = d0 e^(-k1 cos^2(alpha0) t) in continuous time), never arriving when
alpha0 = +-90 degrees, where v = w = 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from stampgen.design.control import avoidance_angle, polar_errors

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class IrHeadlights:
    """The Boe-Bot's two IR LED/receiver pairs as binary cone detectors (robot.md 4.3).

    The defaults are the simulator's robot: each pair `offset_cm` (ahead, to the side) from the
    axle midpoint, yawed `yaw_deg` outward, seeing a cone of half-angle `half_angle_deg` up to
    `range_cm` for a white object; 23.7 cm = 25 cm * sqrt(S), S = 0.9 the receiver's relative
    sensitivity at the firmware's 38.5 kHz (robot.md 1.6: 38 kHz 100 %, 39 kHz 80 %).
    """

    offset_cm: tuple[float, float] = (5.0, 3.0)
    yaw_deg: float = 25.0
    half_angle_deg: float = 20.0
    range_cm: float = 25.0 * math.sqrt(0.9)


@dataclass(frozen=True)
class Avoidance:
    """Eq. (5) as the obstacle_avoidance firmware applies it (`stampgen build --fr --d --hold`)."""

    fr: float = 100.0  #: cm, the virtual goal's distance ahead
    d: float = 5.0  #: cm, and to the side
    hold: int = 4  #: control periods of eq. (5) after the last sighting
    ir: IrHeadlights = IrHeadlights()


def _shapes(obstacles: Sequence[Any]) -> list[tuple[str, Any, float]]:
    """('circle', (cx, cy, r), reflectance) or ('polygon', (E, 2) corners, reflectance) each."""
    out: list[tuple[str, Any, float]] = []
    for i, ob in enumerate(obstacles):
        refl = float(getattr(ob, "reflectance", 1.0))
        if hasattr(ob, "cx"):
            out.append(("circle", (float(ob.cx), float(ob.cy), float(ob.r)), refl))
            continue
        pts = getattr(ob, "points", ob)
        arr = np.asarray(pts, dtype=np.float64)
        if arr.shape == (3,):
            out.append(("circle", tuple(float(v) for v in arr), refl))
        elif arr.ndim == 2 and arr.shape[1] == 2 and arr.shape[0] >= 3:
            out.append(("polygon", arr, refl))
        else:
            raise ValueError(f"obstacle {i + 1}: expected a circle (cx, cy, r) or three or more "
                             f"(x, y) corners, got {ob!r}")
    return out


def _in_reach(ax: FloatArray, ay: FloatArray, kind: str, geo: Any,
              reach: float) -> npt.NDArray[np.bool_]:
    """A cheap necessary condition: the apex lies within `reach` of the disk / bounding box."""
    if kind == "circle":
        cx, cy, r = geo
        return (ax - cx) ** 2 + (ay - cy) ** 2 <= (r + reach) ** 2
    lo, hi = geo.min(axis=0), geo.max(axis=0)
    gap_x = np.maximum(np.maximum(lo[0] - ax, ax - hi[0]), 0.0)
    gap_y = np.maximum(np.maximum(lo[1] - ay, ay - hi[1]), 0.0)
    return gap_x * gap_x + gap_y * gap_y <= reach * reach


def _rotate(ux: FloatArray, uy: FloatArray, c: float, s: float) -> tuple[FloatArray, FloatArray]:
    """The unit vectors (ux, uy) turned by the angle whose cosine and sine are c, s."""
    return ux * c - uy * s, uy * c + ux * s


def _circle_seen(ax: FloatArray, ay: FloatArray, ux: FloatArray, uy: FloatArray, half: float,
                 circle: tuple[float, float, float], reach: float) -> npt.NDArray[np.bool_]:
    """Does the cone (apex a, unit axis u, half-angle `half`) reach the disk within `reach`?"""
    cx, cy, r = circle
    dx, dy = cx - ax, cy - ay
    dist = np.hypot(dx, dy)
    # the nearest point of the disk is straight towards its centre when that lies in the cone
    # (within `reach`: `_in_reach` checked), otherwise where a boundary ray enters the disk
    ch, sh = math.cos(half), math.sin(half)
    hit = (dx * ux + dy * uy >= dist * ch) | (dist <= r)
    r2 = r * r
    for s in (-1.0, 1.0):
        ex, ey = _rotate(ux, uy, ch, s * sh)
        t = np.maximum(dx * ex + dy * ey, 0.0)
        q2 = (t * ex - dx) ** 2 + (t * ey - dy) ** 2
        entry = t - np.sqrt(np.maximum(r2 - q2, 0.0))
        hit |= (q2 <= r2) & (entry <= reach)
    return hit


def _polygon_seen(ax: FloatArray, ay: FloatArray, ux: FloatArray, uy: FloatArray, half: float,
                  corners: FloatArray, reach: float) -> npt.NDArray[np.bool_]:
    """Does any polygon edge, clipped to the cone (two half-planes), come within `reach`?"""
    px, py = ax[:, None], ay[:, None]
    a_x, a_y = corners[None, :, 0] - px, corners[None, :, 1] - py  # (N, E), apex at 0
    nxt = np.roll(corners, -1, axis=0)
    b_x, b_y = nxt[None, :, 0] - px, nxt[None, :, 1] - py
    t0 = np.zeros_like(a_x)
    t1 = np.ones_like(a_x)
    # inside the cone: left of the right-hand boundary ray and right of the left-hand one
    (r1x, r1y), (r2x, r2y) = (_rotate(ux, uy, math.cos(half), s * math.sin(half))
                              for s in (-1.0, 1.0))
    for nx, ny in ((-r1y, r1x), (r2y, -r2x)):
        fa = nx[:, None] * a_x + ny[:, None] * a_y
        fb = nx[:, None] * b_x + ny[:, None] * b_y
        with np.errstate(divide="ignore", invalid="ignore"):
            cut = fa / (fa - fb)
        t0 = np.where(fa < 0.0, np.maximum(t0, cut), t0)
        t1 = np.where((fa >= 0.0) & (fb < 0.0), np.minimum(t1, cut), t1)
        t1 = np.where((fa < 0.0) & (fb < 0.0), -1.0, t1)  # edge wholly outside this side
    sx, sy = a_x + t0 * (b_x - a_x), a_y + t0 * (b_y - a_y)
    ex, ey = a_x + t1 * (b_x - a_x), a_y + t1 * (b_y - a_y)
    gx, gy = ex - sx, ey - sy
    g2 = np.maximum(gx * gx + gy * gy, 1e-300)
    u = np.clip(-(sx * gx + sy * gy) / g2, 0.0, 1.0)  # nearest point of the clipped edge to 0
    near = np.hypot(sx + u * gx, sy + u * gy)
    hit = ((t0 <= t1) & (near <= reach)).any(axis=1)
    # an apex inside the polygon sees it at distance 0 (even-odd rule)
    crosses = (corners[None, :, 1] > py) != (nxt[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = corners[None, :, 0] + (py - corners[None, :, 1]) * (
            (nxt[None, :, 0] - corners[None, :, 0]) / (nxt[None, :, 1] - corners[None, :, 1]))
    inside = np.count_nonzero(crosses & (xc > px), axis=1) % 2 == 1
    return hit | inside


def ir_sees(x: npt.ArrayLike, y: npt.ArrayLike, theta: npt.ArrayLike, obstacles: Sequence[Any],
            ir: IrHeadlights = IrHeadlights()
            ) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """(left, right) booleans, one per pose: does that headlight see one of the obstacles?

    Vectorised over the poses; `obstacles` as `simulate` takes them. The same geometry as the
    simulator's IR model, in float and without its noise or timing: the yardstick for it.
    """
    th = np.asarray(theta, dtype=np.float64).reshape(-1)
    xs, ys = (np.asarray(v, dtype=np.float64).reshape(-1) for v in (x, y))
    return _ir_sees(xs, ys, np.cos(th), np.sin(th), _shapes(obstacles), ir)


def _ir_sees(xs: FloatArray, ys: FloatArray, ct: FloatArray, st: FloatArray,
             shapes: list[tuple[str, Any, float]],
             ir: IrHeadlights) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """`ir_sees` for poses given by (cos theta, sin theta), which the closed loop has already."""
    half = math.radians(ir.half_angle_deg)
    yaw_c, yaw_s = math.cos(math.radians(ir.yaw_deg)), math.sin(math.radians(ir.yaw_deg))
    out = []
    for side in (1.0, -1.0):  # left, right
        ox, oy = ir.offset_cm[0], side * ir.offset_cm[1]
        ax, ay = xs + ct * ox - st * oy, ys + st * ox + ct * oy
        seen = np.zeros(xs.shape, dtype=bool)
        for kind, geo, refl in shapes:
            reach = ir.range_cm * math.sqrt(refl)
            idx = np.flatnonzero(_in_reach(ax, ay, kind, geo, reach))  # exact work only there
            if idx.size == 0:
                continue
            ux, uy = _rotate(ct[idx], st[idx], yaw_c, side * yaw_s)  # the detector's axis
            exact = _circle_seen if kind == "circle" else _polygon_seen
            seen[idx] |= exact(ax[idx], ay[idx], ux, uy, half, geo, reach)
        out.append(seen)
    return out[0], out[1]


@dataclass(frozen=True)
class Trajectories:
    """Result of `simulate`. Shapes: M recorded instants, N runs."""

    t: FloatArray  #: (M,) recorded times in s
    x: FloatArray  #: (M, N) cm
    y: FloatArray  #: (M, N) cm
    theta: FloatArray  #: (M, N) rad, unwrapped
    final: FloatArray  #: (N, 3) pose at the end of the run
    distance: FloatArray  #: (N,) distance to the last goal at the end
    t_arrive: FloatArray  #: (N,) first time within arrive_radius of the last goal, NaN if never
    goal_index: npt.NDArray[np.int64]  #: (N,) index of the goal each run was heading for at the end
    stopped: npt.NDArray[np.bool_]  #: (N,) the run reached its stop radius and stopped
    #: (N,) control periods each run steered by eq. (5) (all 0 without obstacles)
    avoid_steps: npt.NDArray[np.int64] = field(
        default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def arrived(self) -> npt.NDArray[np.bool_]:
        return ~np.isnan(self.t_arrive)


def simulate(k1: npt.ArrayLike, k2: npt.ArrayLike,
             start: npt.ArrayLike = (0.0, 0.0, 0.0),
             goals: Sequence[Sequence[float]] | npt.ArrayLike = ((100.0, 50.0),),
             *, duration: float = 60.0, dt: float = 0.0246, wheelbase: float = 10.6,
             v_max: float | None = None, stop_radius: float = 0.0,
             waypoint_radius: float = 5.0, arrive_radius: float = 1.0,
             record_every: int | None = 1, quadrants: int = 4,
             obstacles: Sequence[Any] = (), avoidance: Avoidance | None = None,
             dist_cap: npt.ArrayLike | None = None) -> Trajectories:
    """Run the eq. (4) closed loop (eq. 5 near `obstacles`) for N (k1, k2, start) combinations.

    See the module docstring; `avoidance` (default `Avoidance()`) only matters with obstacles.
    `dist_cap` (cm, one or one per run): the firmware's cap on d in v = k1 d cos(alpha)
    (`DistCap`: beyond it k1 d would overflow 16 bits), so v = k1 min(d, cap) cos(alpha).
    """
    if not dt > 0 or not duration >= 0:
        raise ValueError("dt must be > 0 and duration >= 0")
    shapes = _shapes(obstacles)
    av = avoidance or Avoidance()
    d_r = math.hypot(av.fr, av.d)
    beta = avoidance_angle(av.fr, av.d)
    g = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
    s = np.asarray(start, dtype=np.float64).reshape(-1, 3)
    k1b, k2b, x0 = np.broadcast_arrays(np.asarray(k1, dtype=np.float64).reshape(-1),
                                       np.asarray(k2, dtype=np.float64).reshape(-1),
                                       s[:, 0])
    n = x0.shape[0]
    k1v, k2v = k1b.copy(), k2b.copy()
    cap = None if dist_cap is None else np.broadcast_to(
        np.asarray(dist_cap, dtype=np.float64).reshape(-1), (n,)).copy()
    x = x0.copy()
    y = np.broadcast_to(s[:, 1], (n,)).copy()
    th = np.broadcast_to(s[:, 2], (n,)).copy()
    gi = np.zeros(n, dtype=np.int64)
    last = len(g) - 1
    stopped = np.zeros(n, dtype=bool)
    t_arrive = np.full(n, np.nan)
    steps = int(round(duration / dt))
    rec_t: list[float] = []
    rec: list[tuple[FloatArray, FloatArray, FloatArray]] = []

    def record(i: int) -> None:
        if record_every is not None and i % record_every == 0:
            rec_t.append(i * dt)
            rec.append((x.copy(), y.copy(), th.copy()))

    half = 0.5 * dt
    moving = np.ones(n)  # 1.0 while running, 0.0 once stopped (a multiply is cheaper than where)
    any_stopped = False
    ct, st = np.cos(th), np.sin(th)
    hold = np.zeros(n, dtype=np.int64)  # eq. (5) periods left, per run (the firmware's `avoid`)
    seen_l = np.zeros(n, dtype=bool)  # the side(s) of each run's last sighting
    seen_r = np.zeros(n, dtype=bool)
    avoid_steps = np.zeros(n, dtype=np.int64)
    avoiding = np.zeros(n, dtype=bool)
    any_avoiding = False  # a Python bool: without obstacles the loop pays nothing for them
    record(0)
    for i in range(steps + 1):
        if shapes and i < steps:  # the headlights, before the control step as in the firmware
            see_l, see_r = _ir_sees(x, y, ct, st, shapes, av.ir)
            sighting = see_l | see_r
            if sighting.any():
                seen_l = np.where(sighting, see_l, seen_l)
                seen_r = np.where(sighting, see_r, seen_r)
                hold = np.where(sighting & ~stopped, av.hold, hold)
            avoiding = hold > 0
            any_avoiding = bool(avoiding.any())
            if any_avoiding:
                hold -= avoiding
                avoid_steps += avoiding
        if last == 0:  # one goal: scalars, no gather
            xg, yg = g[0, 0], g[0, 1]
        else:
            xg, yg = g[gi, 0], g[gi, 1]
        dx, dy = xg - x, yg - y
        d2 = dx * dx + dy * dy
        d = np.sqrt(d2)
        if last > 0:  # pass intermediate waypoints
            passing = (gi < last) & (d <= waypoint_radius)
            if any_avoiding:  # the firmware looks at no waypoint while it avoids
                passing &= ~avoiding
            if passing.any():
                gi = gi + passing
                xg, yg = g[gi, 0], g[gi, 1]
                dx, dy = xg - x, yg - y
                d2 = dx * dx + dy * dy
                d = np.sqrt(d2)
        new = d <= arrive_radius
        if new.any():
            new &= np.isnan(t_arrive) & (gi == last)
            t_arrive[new] = i * dt
        if i == steps:
            break
        if stop_radius > 0:
            stop_now = (gi == last) & (d <= stop_radius)
            if any_avoiding:  # nor does it stop
                stop_now &= ~avoiding
            if stop_now.any():
                stopped |= stop_now
                moving = (~stopped).astype(np.float64)
                any_stopped = True
        # goal in the robot frame: alpha in [-pi, pi), the firmware's signed byte, whose
        # -128 brads is -180 degrees: a goal straight behind turns the robot clockwise
        ahead = dx * ct + dy * st
        left = dy * ct - dx * st
        if quadrants == 4:
            alpha = np.arctan2(left, ahead)
            alpha = np.where(alpha >= math.pi, -math.pi, alpha)
        else:  # the paper's atan(dy/dx) mistake, for the analysis: alpha from a 2-quadrant atan
            _, alpha = polar_errors(x, y, th, xg, yg, quadrants=quadrants)
            ahead, left = d * np.cos(alpha), d * np.sin(alpha)
        if any_avoiding:  # eq. (5): eq. (4) towards the virtual goal d_r away at +-beta
            a5 = np.where(seen_l, np.where(seen_r, math.pi - beta, -beta), beta)
            alpha = np.where(avoiding, a5, alpha)
            ahead = np.where(avoiding, d_r * np.cos(a5), ahead)
            left = np.where(avoiding, d_r * np.sin(a5), left)
            d2 = np.where(avoiding, d_r * d_r, d2)
        # eq. (4) without more trigonometry: d cos(alpha) = ahead, d sin(alpha) = left
        v = k1v * ahead
        if cap is not None:  # the firmware's `dy MAX DistCap`: v = k1 min(d, cap) cos(alpha)
            v *= np.minimum(1.0, cap / np.maximum(np.sqrt(d2), 1e-300))
        w = k2v * alpha + k1v * (ahead * left) / np.maximum(d2, 1e-300)
        if v_max is not None:  # both wheels scaled by one factor (control.saturate, inlined)
            dw = w * (0.5 * wheelbase)
            peak = np.abs(v) + np.abs(dw)  # = max(|v - dw|, |v + dw|)
            scale = v_max / np.maximum(peak, v_max)
            v *= scale
            w *= scale
        if any_stopped:
            v *= moving
            w *= moving
        h = w * half  # midpoint heading th + h, exact for the cos/sin of a sum
        ch, sh = np.cos(h), np.sin(h)
        step = v * dt
        x += step * (ct * ch - st * sh)
        y += step * (st * ch + ct * sh)
        th += w * dt
        if i % 64 == 63:  # fresh from th now and then, so rounding cannot build up
            ct, st = np.cos(th), np.sin(th)
        else:  # rotate (cos th, sin th) by 2h using the double-angle formulas: no trigonometry
            c2, s2 = ch * ch - sh * sh, 2.0 * sh * ch
            ct, st = ct * c2 - st * s2, st * c2 + ct * s2
        record(i + 1)

    if record_every is None:
        rec_t.append(steps * dt)
        rec.append((x.copy(), y.copy(), th.copy()))
    elif steps % record_every != 0:
        rec_t.append(steps * dt)
        rec.append((x.copy(), y.copy(), th.copy()))
    xs = np.stack([r[0] for r in rec])
    ys = np.stack([r[1] for r in rec])
    ths = np.stack([r[2] for r in rec])
    dist = np.hypot(g[last, 0] - x, g[last, 1] - y)
    return Trajectories(t=np.asarray(rec_t), x=xs, y=ys, theta=ths,
                        final=np.stack([x, y, th], axis=1), distance=dist, t_arrive=t_arrive,
                        goal_index=gi, stopped=stopped, avoid_steps=avoid_steps)

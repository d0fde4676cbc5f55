"""The host reference model: the paper's closed loop in float, many runs at once.

It is the yardstick for the fixed-point firmware: the same law, sampled like the firmware
(controls computed once per loop period `dt` and held), with the exact float arithmetic the
BS2 does not have. Eq. (1), the unicycle, is integrated over each period with the midpoint rule
(second order; the step is small against the 0.1 s heading time constant of k2 = 10).

Stable API (the simulation engineer's `sweep` and plots use it)::

    traj = simulate(k1, k2, start=(0, 0, 0), goals=[(100, 50)], duration=60.0, dt=0.0246,
                    wheelbase=10.6, v_max=None, stop_radius=0.0, waypoint_radius=5.0,
                    arrive_radius=1.0, record_every=1, quadrants=4)

`k1`, `k2` and the rows of `start` (an (N, 3) array of x cm, y cm, theta rad, or one pose)
broadcast against each other to N runs. `v_max=None` is the ideal unicycle of the paper; a
number (cm/s) adds the firmware's saturation (both wheels scaled together). A run stops for good
when it comes within `stop_radius` of its last goal (the firmware's stop radius); intermediate
waypoints are passed at `waypoint_radius`. With `record_every=None` only the final state is kept
(constant memory for large sweeps); otherwise every `record_every`-th step is recorded.

Behaviour worth knowing (robot.md 2.2, and tested): with k2 > 0 the bearing decays as
alpha0 e^(-k2 t); with k2 = 0 it stays at alpha0 for ever and the robot spirals in
logarithmically (d = d0 e^(-k1 cos^2(alpha0) t) in continuous time), never arriving when
alpha0 = +-90 degrees, where v = w = 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from stampgen.design.control import polar_errors

FloatArray = npt.NDArray[np.float64]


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

    @property
    def arrived(self) -> npt.NDArray[np.bool_]:
        return ~np.isnan(self.t_arrive)


def simulate(k1: npt.ArrayLike, k2: npt.ArrayLike,
             start: npt.ArrayLike = (0.0, 0.0, 0.0),
             goals: Sequence[Sequence[float]] | npt.ArrayLike = ((100.0, 50.0),),
             *, duration: float = 60.0, dt: float = 0.0246, wheelbase: float = 10.6,
             v_max: float | None = None, stop_radius: float = 0.0,
             waypoint_radius: float = 5.0, arrive_radius: float = 1.0,
             record_every: int | None = 1, quadrants: int = 4) -> Trajectories:
    """Run the eq. (4) closed loop for N (k1, k2, start) combinations; see the module docstring."""
    if not dt > 0 or not duration >= 0:
        raise ValueError("dt must be > 0 and duration >= 0")
    g = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
    s = np.asarray(start, dtype=np.float64).reshape(-1, 3)
    k1b, k2b, x0 = np.broadcast_arrays(np.asarray(k1, dtype=np.float64).reshape(-1),
                                       np.asarray(k2, dtype=np.float64).reshape(-1),
                                       s[:, 0])
    n = x0.shape[0]
    k1v, k2v = k1b.copy(), k2b.copy()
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
    record(0)
    for i in range(steps + 1):
        if last == 0:  # one goal: scalars, no gather
            xg, yg = g[0, 0], g[0, 1]
        else:
            xg, yg = g[gi, 0], g[gi, 1]
        dx, dy = xg - x, yg - y
        d2 = dx * dx + dy * dy
        d = np.sqrt(d2)
        if last > 0:  # pass intermediate waypoints
            passing = (gi < last) & (d <= waypoint_radius)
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
            if stop_now.any():
                stopped |= stop_now
                moving = (~stopped).astype(np.float64)
                any_stopped = True
        # goal in the robot frame: alpha comes out wrapped to (-pi, pi] without a modulo
        ahead = dx * ct + dy * st
        left = dy * ct - dx * st
        if quadrants == 4:
            alpha = np.arctan2(left, ahead)
        else:  # the paper's atan(dy/dx) mistake, for the analysis: alpha from a 2-quadrant atan
            _, alpha = polar_errors(x, y, th, xg, yg, quadrants=quadrants)
            ahead, left = d * np.cos(alpha), d * np.sin(alpha)
        # eq. (4) without more trigonometry: d cos(alpha) = ahead, d sin(alpha) = left
        v = k1v * ahead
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
                        goal_index=gi, stopped=stopped)

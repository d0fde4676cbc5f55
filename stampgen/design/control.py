"""The paper's control laws in float, vectorised over numpy arrays (all inputs broadcast).

Units: cm, s, rad. Frame: x forward at the start, y to the left, heading theta anticlockwise.

* eq. (4), path following (Aicardi's law without the final heading, robot.md 2.2):
  d = distance to the goal, alpha = atan2(yg - y, xg - x) - theta wrapped to [-pi, pi),
  v = k1 d cos(alpha), w = k2 alpha + k1 sin(alpha) cos(alpha).
  The arctangent is four-quadrant (PBASIC's ATN): with a two-quadrant atan a goal behind the
  robot gives alpha = 0 and v > 0, and the robot drives away (robot.md 2.2); `quadrants=2`
  reproduces that mistake for the analysis and its test.
* eq. (5), obstacle avoidance: a virtual goal f_r ahead and d to the side, d_r = sqrt(f_r^2 + d^2),
  beta = atan(f_r / d_r), v = k1 d_r cos(beta), w = k2 beta + k1 sin(beta) cos(beta), turning away
  from the side that sees the obstacle.
* (v, w) -> wheel speeds with the wheel base L: v_r = v + w L / 2, v_l = v - w L / 2.
* Saturation scales both wheels by one factor, so the commanded curvature w / v survives.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles to [-pi, pi) (the signed-byte range of a brad angle on the BS2)."""
    x = np.asarray(a, dtype=np.float64)
    return (x + np.pi) % (2.0 * np.pi) - np.pi


def polar_errors(x: ArrayLike, y: ArrayLike, theta: ArrayLike, xg: ArrayLike, yg: ArrayLike,
                 quadrants: int = 4) -> tuple[FloatArray, FloatArray]:
    """Distance d and bearing alpha of the goal (xg, yg) seen from the pose (x, y, theta)."""
    dx = np.asarray(xg, dtype=np.float64) - np.asarray(x, dtype=np.float64)
    dy = np.asarray(yg, dtype=np.float64) - np.asarray(y, dtype=np.float64)
    d = np.hypot(dx, dy)
    if quadrants == 4:
        bearing = np.arctan2(dy, dx)
    elif quadrants == 2:
        with np.errstate(divide="ignore", invalid="ignore"):
            bearing = np.where(dx == 0, np.sign(dy) * np.pi / 2, np.arctan(dy / dx))
    else:
        raise ValueError("quadrants must be 2 or 4")
    return d, wrap_angle(bearing - np.asarray(theta, dtype=np.float64))


def path_following(d: ArrayLike, alpha: ArrayLike, k1: ArrayLike,
                   k2: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Eq. (4): (v cm/s, w rad/s) from the polar errors; alpha' = -k2 alpha in closed loop."""
    a = np.asarray(alpha, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    k1a = np.asarray(k1, dtype=np.float64)
    v = k1a * np.asarray(d, dtype=np.float64) * c
    w = np.asarray(k2, dtype=np.float64) * a + k1a * s * c
    return v, w


def avoidance(fr: ArrayLike, d: ArrayLike, k1: ArrayLike, k2: ArrayLike,
              side: ArrayLike = 1.0) -> tuple[FloatArray, FloatArray]:
    """Eq. (5): (v, w) to the virtual goal; side +1 turns left (obstacle on the right), -1 right."""
    d_r = np.hypot(np.asarray(fr, dtype=np.float64), np.asarray(d, dtype=np.float64))
    beta = np.arctan2(np.asarray(fr, dtype=np.float64), d_r)
    v, w = path_following(d_r, beta, k1, k2)
    return v, w * np.sign(np.asarray(side, dtype=np.float64))


def avoidance_angle(fr: float, d: float) -> float:
    """beta = atan(f_r / d_r) of eq. (5) in rad (about 45 degrees for the paper's 100 cm, 5 cm)."""
    return float(np.arctan2(fr, np.hypot(fr, d)))


def wheel_speeds(v: ArrayLike, w: ArrayLike, wheelbase: float) -> tuple[FloatArray, FloatArray]:
    """(v_left, v_right) in cm/s for a unicycle command (v, w) on wheels `wheelbase` cm apart."""
    va = np.asarray(v, dtype=np.float64)
    half = np.asarray(w, dtype=np.float64) * (wheelbase / 2.0)
    return va - half, va + half


def unicycle(v_left: ArrayLike, v_right: ArrayLike,
             wheelbase: float) -> tuple[FloatArray, FloatArray]:
    """Eq. (2), the inverse of `wheel_speeds`: (v, w) from the two wheel speeds."""
    vl = np.asarray(v_left, dtype=np.float64)
    vr = np.asarray(v_right, dtype=np.float64)
    return (vl + vr) / 2.0, (vr - vl) / wheelbase


def saturate(v_left: ArrayLike, v_right: ArrayLike,
             v_max: float) -> tuple[FloatArray, FloatArray]:
    """Scale both wheels by one factor so neither exceeds v_max; the ratio (curvature) stays."""
    vl = np.asarray(v_left, dtype=np.float64)
    vr = np.asarray(v_right, dtype=np.float64)
    peak = np.maximum(np.abs(vl), np.abs(vr))
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(peak > v_max, v_max / peak, 1.0)
    return vl * scale, vr * scale


def command(x: ArrayLike, y: ArrayLike, theta: ArrayLike, xg: ArrayLike, yg: ArrayLike,
            k1: ArrayLike, k2: ArrayLike, wheelbase: float,
            v_max: float | None = None) -> tuple[FloatArray, FloatArray]:
    """Eq. (4) all the way to (saturated) wheel speeds: the firmware's control step in float."""
    d, alpha = polar_errors(x, y, theta, xg, yg)
    v, w = path_following(d, alpha, k1, k2)
    vl, vr = wheel_speeds(v, w, wheelbase)
    if v_max is not None:
        vl, vr = saturate(vl, vr, v_max)
    return vl, vr

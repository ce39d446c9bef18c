"""Thumb articulation: the geometric outer-most solution (thesis 3.1.4.2, SPEC "Hand model").

With T the target relative to the thumb base in H and u the phalanx:
l_T = sqrt(x_T^2 + z_T^2), theta_lT = atan2(x_T, z_T), d = |T|, theta_d = atan2(y_T, l_T).
In the (l, y) plane through the base and T, P'1 and P'2 lie on O-T at (d-u)/2 and (d+u)/2;
h = sqrt(u^2 - ((d-u)/2)^2); P1 = P'1 + h n, P2 = P'2 + h n with n = (sin theta_d,
-cos theta_d) (O-T turned clockwise by a right angle). The three links then have length u
exactly (an isosceles trapezoid O, P1, P2, T). Back to 3D: x = sin(theta_lT) l,
z = cos(theta_lT) l (l may be negative for a joint on the far side of the y axis).

Solution space (thesis Fig. 3.11): the shell u <= d <= 3u around the base; a target
outside is moved radially onto the nearer sphere and reported as clamped.

:func:`solve_thumb_floats` is :func:`solve_thumb` with plain floats out. The pose itself is
a compiled kernel (:mod:`handrecon.core.jit`), which the hand solver calls for all five
fingers of a frame at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handrecon.core.jit import kernel
from handrecon.core.numeric import floats3


@dataclass
class ThumbSolution:
    """joints: (4, 3) mm in H (base, P1, P2, tip); clamped: target moved onto a sphere;
    flag: "" or a one-line reason; target: (3,) mm in H actually reached."""

    joints: np.ndarray
    clamped: bool
    flag: str = ""
    target: np.ndarray | None = None


def solve_thumb(target: np.ndarray, base: np.ndarray, u: float) -> ThumbSolution:
    """Outer-most thumb pose with the tip on ``target``; all (3,) mm in H, u in mm."""
    flat, clamped, flag, posed = solve_thumb_floats(target, base, u)
    joints = np.array(flat).reshape(4, 3)
    return ThumbSolution(joints, clamped, flag, joints[3].copy() if posed else None)


def solve_thumb_floats(target, base, u: float) -> tuple[list[float], bool, str, bool]:
    """:func:`solve_thumb` without the numpy wrapping, for the per-frame loop.

    Returns (joints as 12 floats, mm in H: x, y, z of base, P1, P2, tip, NaN when the input
    is unusable; clamped; flag; posed: False when the input was unusable).
    """
    nan3 = [math.nan] * 3
    try:
        tx, ty, tz = floats3(target)
        bx, by, bz = floats3(base)
        u = float(u)
    except (TypeError, ValueError):
        return nan3 * 4, False, "target, base or u is not numeric", False
    isf = math.isfinite
    if not (isf(tx) and isf(ty) and isf(tz) and isf(bx) and isf(by) and isf(bz)):
        base3 = [bx, by, bz] if (isf(bx) and isf(by) and isf(bz)) else nan3
        return base3 + nan3 * 3, False, "target or base is not finite (NaN/inf)", False
    if not (u > 0.0 and isf(u)):
        return nan3 * 4, False, f"phalanx length must be positive, got {u}", False
    out = np.empty((1, 12))
    clamped, at_base = _thumb_joints(out, 0, tx, ty, tz, bx, by, bz, u)
    return out[0].tolist(), clamped, AT_BASE_FLAG if at_base else "", True


AT_BASE_FLAG = "target at the thumb base: moved onto the inner sphere"


@kernel
def _thumb_joints(out, i: int, tx: float, ty: float, tz: float, bx: float, by: float, bz: float,
                  u: float) -> tuple[bool, bool]:
    """The outer-most pose for a finite target and base, u > 0: joints into out[i] (12
    floats, mm in H: x, y, z of base, P1, P2, tip); (clamped, target at the base)."""
    x, y, z = tx - bx, ty - by, tz - bz
    d = math.sqrt(x * x + y * y + z * z)
    clamped = False
    at_base = False
    if d < 1e-9 * u:
        # Direction undefined: fold towards +z_H (towards the cameras) at the inner sphere.
        x, y, z, d = 0.0, 0.0, u, u
        clamped = True
        at_base = True
    elif d < u or d > 3.0 * u:
        r = u if d < u else 3.0 * u
        x, y, z = x * r / d, y * r / d, z * r / d
        d = r
        clamped = True
    l_t = math.hypot(x, z)
    th_lt = math.atan2(x, z)
    th_d = math.atan2(y, l_t)
    cd, sd = math.cos(th_d), math.sin(th_d)
    half = 0.5 * (d - u)
    h = u * u - half * half
    h = math.sqrt(h if h > 0.0 else 0.0)  # Python's max(0, .)
    # (l, y) of P1 and P2: along O-T plus h along n = (sin th_d, -cos th_d).
    l1, y1 = cd * half + h * sd, sd * half - h * cd
    l2, y2 = cd * (half + u) + h * sd, sd * (half + u) - h * cd
    sl, cl = math.sin(th_lt), math.cos(th_lt)
    vals = (bx, by, bz, bx + sl * l1, by + y1, bz + cl * l1, bx + sl * l2, by + y2, bz + cl * l2,
            bx + x, by + y, bz + z)
    for k in range(12):
        out[i, k] = vals[k]
    return clamped, at_base


def thumb_fk(base: np.ndarray, u: float, azimuth: float, elevation: float, reach: float) -> np.ndarray:
    """(4, 3) mm in H from natural parameters, consistent with :func:`solve_thumb`.

    azimuth: theta_lT, the tip's direction about y_H, atan2(x, z) (pi/2 = along +x_H);
    elevation: theta_d, the tip's angle above the x-z plane (rad);
    reach: d, base-to-tip distance in mm, in [u, 3u] (3u is the straight thumb).
    """
    b = np.asarray(base, dtype=float)
    ce = math.cos(elevation)
    t = b + reach * np.array([math.sin(azimuth) * ce, math.sin(elevation), math.cos(azimuth) * ce])
    return solve_thumb(t, b, u).joints


def thumb_params_from_direction(direction: np.ndarray, reach: float) -> tuple[float, float, float]:
    """(azimuth, elevation, reach) of a tip at ``reach`` mm along ``direction`` (H)."""
    dx, dy, dz = (float(c) for c in direction)
    return math.atan2(dx, dz), math.atan2(dy, math.hypot(dx, dz)), float(reach)

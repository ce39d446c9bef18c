"""The palm estimator's per-frame residuals, compiled (see :mod:`handrecon.hand.palm`).

:func:`palm_residuals` evaluates the cost of :class:`handrecon.hand.palm.PalmEstimator` at
one pose: the four finger planes, the solution-space and MCP bounds, the thumb's shell, the
palm markers, their robust weights, and the held test's statistics, in one call per pose
(it was ~40 Python calls and small lists a frame). The arithmetic is that of the Python it
replaced, operation for operation (compiled ``math.hypot`` and ``x ** 2`` may differ from
CPython's in the last bit), so the pose agrees with it to rounding.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from handrecon.core.jit import kernel
from handrecon.hand.finger_ik import coupled_angles, finger_fk
from handrecon.hand.solution_space import clamp_to_solution_space, in_solution_space

# Order of the scalars in palm_residuals' ``params``.
PARAMS = ("tip_sigma_mm", "marker_sigma_mm", "bound_margin_mm", "huber_sigmas", "mcp_tolerance_rad")


class McpBound:
    """The table a finger's first-joint bound is measured with (:func:`_mcp_beyond`): how
    far a tip lies beyond the poses that bend its first joint back by the tolerance.

    The coupled pose's shape depends only on its reach D = |tip - base| / u (thesis
    units), so its first joint's angle is theta1 = atan2(a, b) - psi(D), with psi(D) the
    tip's direction from the first phalanx (tabulated from the coupling: ``D`` ascending,
    ``psi``, (K,) each). The distance beyond the level curve theta1 = -tol is taken to
    first order, (-tol - theta1) / |grad theta1|: near full reach psi rises steeply, so a
    straight finger shortened by noise is "hyperextended" by a large angle but by a tiny
    distance, which is what is penalised.
    """

    def __init__(self, coupling) -> None:
        D, psi = _psi_table(tuple(float(c) for c in coupling))
        self.D, self.psi = np.array(D), np.array(psi)


@functools.lru_cache(maxsize=8)
def _psi_table(coupling: tuple[float, float, float]) -> tuple[list[float], list[float]]:
    """(D ascending, psi) of the coupled poses with theta1 = 0, beta over 0-2.2 rad (D falls
    monotonically to ~0.6 there): ~0.1 s, so once per coupling."""
    Ds, psis = [], []
    for k in range(241):
        t1, be, al = coupled_angles(0.0, 2.2 * k / 240.0, coupling)
        tip = finger_fk(np.zeros(3), 1.0, t1, be, al)[3]
        Ds.append(math.hypot(tip[1], tip[2]))
        psis.append(math.atan2(tip[2], tip[1]))
    order = sorted(range(len(Ds)), key=Ds.__getitem__)
    return [Ds[i] for i in order], [psis[i] for i in order]


@kernel
def _mcp_beyond(Ds, ps, tol: float, a: float, b: float) -> tuple[bool, float, float, float]:
    """(beyond, distance, ea, eb): McpBound.beyond as a kernel (beyond False: not beyond)."""
    D = math.hypot(a, b)
    if not (Ds[0] < D <= 3.0):  # outside the table: folded or out of reach
        return False, 0.0, 0.0, 0.0
    lo, hi = 0, Ds.shape[0]  # bisect_left
    while lo < hi:
        mid = (lo + hi) // 2
        if Ds[mid] < D:
            lo = mid + 1
        else:
            hi = mid
    i = min(max(lo, 1), Ds.shape[0] - 1)
    d0, d1 = Ds[i - 1], Ds[i]
    slope = (ps[i] - ps[i - 1]) / (d1 - d0) if d1 > d0 else 0.0
    psi = ps[i - 1] + (D - d0) * slope
    D2 = D * D
    th = math.atan2(a, b) - psi
    if th >= -tol:
        return False, 0.0, 0.0, 0.0
    ga, gb = b / D2 - slope * a / D, -a / D2 - slope * b / D  # the gradient of theta1
    n = math.hypot(ga, gb)
    if n < 1e-12:
        return False, 0.0, 0.0, 0.0
    return True, (-tol - th) / n, -ga / n, -gb / n


@kernel
def _push(out, sig, n: int, r: float, j0: float, j1: float, j2: float, j3: float,
          j4: float, j5: float, s: float, kd: float) -> int:
    out[n, 0] = r
    out[n, 1], out[n, 2], out[n, 3], out[n, 4], out[n, 5], out[n, 6] = j0, j1, j2, j3, j4, j5
    out[n, 8] = kd
    sig[n] = s
    return n + 1


def buffer_rows(n_markers: int) -> int:
    """Rows :func:`palm_residuals` may write: a plane and two bounds per finger, the thumb's
    shell, three per palm marker."""
    return 4 * 3 + 1 + 3 * n_markers


@kernel
def palm_residuals(tips, marks, R, c, bases0, marks0, u, Ds, ps, params, far: float, far_b: float, out):
    """The palm's residuals at the pose (R (3, 3), pivot c (3,) mm), into ``out``.

    tips: (5, 3) mm camera frame in FINGERS order, a row not finite when not measured;
    marks: (M, 3) mm likewise, the palm markers'; bases0 / marks0: (5, 3) / (M, 3) mm, the
    start-pose bases and markers relative to the start pivot; u: (5,) mm phalanges; Ds, ps:
    the MCP table (McpBound); params: PARAMS' values; far / far_b: the outlier gates of
    planes and markers / of bounds (mm; inf: no gate).

    out: (buffer_rows(M), 9); its first n rows get the residual (mm), its Jacobian row over
    (rotation vector, pivot shift) (6), its robust weight (1/mm^2) and its kind (0 a plane
    or a marker coordinate, 1 a bound). Returns (n, used, rejected: planes and markers,
    nis: the held test's normalised mean squared plane and marker residual (NaN without
    any), bound: a bound is broken). (Arrays handed back from a kernel cost more than
    all of this, so the caller owns the buffer.)
    """
    st, sm, m, hk, tol = params[0], params[1], params[2], params[3], params[4]
    sig = np.empty(out.shape[0])
    n = np.int64(0)  # a value, not the literal 0 (which would compile _push once more)
    used = rej = 0
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    cx, cy, cz = c[0], c[1], c[2]
    for f in range(1, 5):  # index..little
        tx, ty, tz = tips[f, 0], tips[f, 1], tips[f, 2]
        if not (math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tz)):
            continue
        ex, ey, ez = tx - cx, ty - cy, tz - cz
        dx = r00 * ex + r10 * ey + r20 * ez  # d = R^T (X - c)
        dy = r01 * ex + r11 * ey + r21 * ez
        dz = r02 * ex + r12 * ey + r22 * ez
        lx, ly, lz = dx - bases0[f, 0], dy - bases0[f, 1], dz - bases0[f, 2]
        if abs(lx) > far:
            rej += 1
            continue
        used += 1
        n = _push(out, sig, n, lx, 0.0, -dz, dy, -1.0, 0.0, 0.0, st, 0.0)  # g = e_x
        # The bounds, in thesis units from the base. H's y and z are the camera's -Y and
        # -Z: a = -rel_z / u, b = -rel_y / u, so a violation growing along (ea, eb) has the
        # gradient (-eb, -ea) in (y, z).
        uf = u[f]
        a, b = -lz / uf, -ly / uf
        if not in_solution_space(a, b):
            pa, pb, _ = clamp_to_solution_space(a, b)
            da, db = a - pa, b - pb
            dist = math.hypot(da, db)
            if uf * dist > m and dist > 1e-12:
                rr, gy, gz = uf * dist - m, -db / dist, -da / dist
                if rr <= far_b:
                    n = _push(out, sig, n, rr, gy * dz - gz * dy, gz * dx, -gy * dx, 0.0, -gy, -gz, st, 1.0)
        hit, dist, ea, eb = _mcp_beyond(Ds, ps, tol, a, b)
        if hit and uf * dist > m:
            rr, gy, gz = uf * dist - m, -eb, -ea
            if rr <= far_b:
                n = _push(out, sig, n, rr, gy * dz - gz * dy, gz * dx, -gy * dx, 0.0, -gy, -gz, st, 1.0)
    tx, ty, tz = tips[0, 0], tips[0, 1], tips[0, 2]
    if math.isfinite(tx) and math.isfinite(ty) and math.isfinite(tz):
        # The thumb's shell [u, 3u] about its base.
        ex, ey, ez = tx - cx, ty - cy, tz - cz
        dx = r00 * ex + r10 * ey + r20 * ez
        dy = r01 * ex + r11 * ey + r21 * ez
        dz = r02 * ex + r12 * ey + r22 * ez
        lx, ly, lz = dx - bases0[0, 0], dy - bases0[0, 1], dz - bases0[0, 2]
        dd = math.sqrt(lx * lx + ly * ly + lz * lz)
        uf = u[0]
        rr = sgn = 0.0
        if dd > 3.0 * uf + m:
            rr, sgn = dd - 3.0 * uf - m, 1.0 / dd
        elif 1e-9 < dd < uf - m:
            rr, sgn = uf - m - dd, -1.0 / dd
        if sgn != 0.0 and rr <= far_b:
            gx, gy, gz = sgn * lx, sgn * ly, sgn * lz
            n = _push(out, sig, n, rr, gy * dz - gz * dy, gz * dx - gx * dz, gx * dy - gy * dx,
                      -gx, -gy, -gz, st, 1.0)
    for k in range(marks.shape[0]):
        mx, my, mz = marks[k, 0], marks[k, 1], marks[k, 2]
        if not (math.isfinite(mx) and math.isfinite(my) and math.isfinite(mz)):
            continue
        px, py, pz = marks0[k, 0], marks0[k, 1], marks0[k, 2]
        ex, ey, ez = mx - cx, my - cy, mz - cz
        # In the palm's axes: p - R^T (M - c); moves by w x p + dc.
        qx = px - (r00 * ex + r10 * ey + r20 * ez)
        qy = py - (r01 * ex + r11 * ey + r21 * ez)
        qz = pz - (r02 * ex + r12 * ey + r22 * ez)
        if math.sqrt(qx * qx + qy * qy + qz * qz) > far:
            rej += 1
            continue
        used += 1
        n = _push(out, sig, n, qx, 0.0, pz, -py, 1.0, 0.0, 0.0, sm, 0.0)
        n = _push(out, sig, n, qy, -pz, 0.0, px, 0.0, 1.0, 0.0, sm, 0.0)
        n = _push(out, sig, n, qz, py, -px, 0.0, 0.0, 0.0, 1.0, sm, 0.0)
    # Huber: beyond huber_sigmas the weight falls as 1/|r| (the pull stays constant);
    # bounds also by Tukey's biweight, nothing at far_b. The held test: the planes' and
    # markers' Huber-clipped squares over sigma^2.
    sq = 0.0
    planes = 0
    bound = False
    for i in range(n):
        a = abs(out[i, 0])
        s = sig[i]
        wt = 1.0 if a <= hk * s else hk * s / a
        if out[i, 8] == 1.0:
            bound = True
            if far_b < math.inf:
                z = a / far_b
                z = z if z < 1.0 else 1.0  # Python's min(1, .)
                wt *= (1.0 - z * z) ** 2
        else:
            x = hk * st if hk * st < a else a  # Python's min(|r|, k)
            sq += x * x
            planes += 1
        out[i, 7] = wt / (s * s)
    nis = sq / planes / (st * st) if planes else math.nan
    return n, used, rej, nis, bound


def warm_up() -> None:
    """Compile, or load from numba's cache, :func:`palm_residuals` with the array types the
    estimator passes (a live run should not compile at the first frame after the start pose)."""
    mcp = McpBound((0.23, 1.73, 1.5))
    tips = np.array([[0.0, 0.0, 400.0]] * 5)
    palm_residuals(tips, np.empty((0, 3)), np.eye(3), np.zeros(3), np.zeros((5, 3)), np.empty((0, 3)),
                   np.full(5, 25.0), mcp.D, mcp.psi, np.ones(len(PARAMS)), 15.0, 6.0,
                   np.empty((buffer_rows(0), 9)))

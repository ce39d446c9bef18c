"""Raw pixels to rectified pixels, compiled: what ``cv2.undistortPoints(uv, K, D, R=R, P=P,
criteria=...)`` computes, bit for bit, without its per-call cost.

A pair maps a few blob centres per view several times (labelling, the right tracks, the
offset's rows); OpenCV's call costs ~5 us of argument handling whatever the number of
points, more than the iterations themselves. The kernel repeats OpenCV's per-point
arithmetic (``undistortPointsInternal`` of OpenCV 5's 3d module) operation for operation,
in the same order: the normalised point, the fixed-point iteration ``x = (x0 - delta) *
icdist`` with the reprojection error as its stopping test, then ``P[:, :3] @ R`` applied
with its perspective division. That product is taken from ``cv2.gemm``, the routine
OpenCV's own ``_PP * _RR`` runs, so it carries OpenCV's rounding too.

Where the iteration stops being a contraction (its reprojection error rises: far outside
the image of a strong lens) OpenCV 5.1 changes its steps; the kernel does not follow it
there but leaves those points to OpenCV (:meth:`handrecon.stereo.rectify.Rectifier._rect`
then maps the batch with it). Not covered at all (:func:`view_params` returns None): a
tilted sensor (14 coefficients with tau_x or tau_y non-zero), a distortion vector of
another length. ``tests/test_undistort.py`` compares with OpenCV on random calibrations
and points; the rectifier checks the kernel against the OpenCV it runs with, once.
"""

from __future__ import annotations

import cv2
import numpy as np

from handrecon.core.jit import kernel

# params layout: fx, fy, cx, cy, 1/fx, 1/fy, k[0..13], RR (3x3 row-major), max iterations, eps
_K0, _RR0, _ITER, _EPS = 6, 20, 29, 30
_N_PARAMS = 31


def lens_coefficients(D: np.ndarray) -> np.ndarray | None:
    """OpenCV's distortion vector ``D`` as its 14 coefficients (k1 k2 p1 p2 k3 k4 k5 k6
    s1 s2 s3 s4 tau_x tau_y; (14,) float64, zeros where ``D`` is shorter), or None for a
    length OpenCV does not take or a tilted sensor (tau != 0): the lens model the compiled
    mappings (this module's and :mod:`handrecon.tracking.projection`'s) hold."""
    d = np.asarray(D, np.float64).ravel()
    if d.size not in (4, 5, 8, 12, 14):
        return None
    k = np.zeros(14)
    k[:d.size] = d
    return None if k[12] != 0 or k[13] != 0 else k


def view_params(K: np.ndarray, D: np.ndarray, R: np.ndarray, P: np.ndarray,
                criteria: tuple[int, int, float]) -> np.ndarray | None:
    """One view's constants for :func:`undistort` ((31,) float64), or None where the
    kernel does not reproduce OpenCV (see the module). ``criteria``: OpenCV's
    (type, max count, epsilon), both COUNT and EPS set."""
    kind, count, eps = criteria
    if kind != (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS) or count < 1:
        return None
    A = np.asarray(K, np.float64).reshape(3, 3)
    k = lens_coefficients(D)
    if k is None:
        return None
    RR = cv2.gemm(np.ascontiguousarray(np.asarray(P, np.float64)[:, :3]),
                  np.ascontiguousarray(np.asarray(R, np.float64).reshape(3, 3)), 1.0, None, 0.0)
    out = np.empty(_N_PARAMS)
    fx, fy = float(A[0, 0]), float(A[1, 1])
    out[:_K0] = fx, fy, A[0, 2], A[1, 2], 1.0 / fx, 1.0 / fy
    out[_K0:_RR0] = k
    out[_RR0:_ITER] = RR.ravel()
    out[_ITER], out[_EPS] = float(count), float(eps)
    return out


@kernel
def undistort(uv: np.ndarray, par: np.ndarray, out: np.ndarray) -> int:
    """(N, 2) raw px ``uv`` -> (N, 2) rectified px into ``out``, with one view's
    :func:`view_params`; a row with a NaN gives NaN. Returns how many rows it left to
    OpenCV (``out`` NaN there): those where the error did not fall at every step (or the
    model folds), where OpenCV 5.1 changes its steps (see the module)."""
    fx, fy, cx, cy, ifx, ify = par[0], par[1], par[2], par[3], par[4], par[5]
    k = par[6:20]
    rr = par[20:29]
    max_count = int(par[29])
    eps = par[30]
    left = 0
    for i in range(uv.shape[0]):
        u, v = uv[i, 0], uv[i, 1]
        out[i, 0] = out[i, 1] = np.nan
        if np.isnan(u) or np.isnan(v):
            continue
        x = (u - cx) * ifx
        y = (v - cy) * ify
        x0, y0 = x, y  # the tilt OpenCV applies here is the identity (no tilt: checked)
        error = np.inf
        clean = True  # the count ran out with the error falling at every step
        for _ in range(max_count):
            r2 = x * x + y * y
            icdist = (1 + ((k[7] * r2 + k[6]) * r2 + k[5]) * r2) / (1 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2)
            if not icdist >= 0:  # beyond the model's fold (or overflow): OpenCV's to handle
                clean = False
                break
            delta_x = 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x) + k[8] * r2 + k[9] * r2 * r2
            delta_y = k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y + k[10] * r2 + k[11] * r2 * r2
            x = (x0 - delta_x) * icdist
            y = (y0 - delta_y) * icdist
            # The stopping test: this estimate projected back, against the observation.
            r2 = x * x + y * y
            r4 = r2 * r2
            r6 = r4 * r2
            a1 = 2 * x * y
            a2 = r2 + 2 * x * x
            a3 = r2 + 2 * y * y
            cdist = 1 + k[0] * r2 + k[1] * r4 + k[4] * r6
            icdist2 = 1.0 / (1 + k[5] * r2 + k[6] * r4 + k[7] * r6)
            xd = x * cdist * icdist2 + k[2] * a1 + k[3] * a2 + k[8] * r2 + k[9] * r4
            yd = y * cdist * icdist2 + k[2] * a3 + k[3] * a1 + k[10] * r2 + k[11] * r4
            ex = (xd * fx + cx) - u
            ey = (yd * fy + cy) - v
            e = np.sqrt(ex * ex + ey * ey)
            if not e < error:  # the error rose (or is not a number)
                clean = False
                break
            error = e
            if error < eps:
                break
        if not clean:
            left += 1
            continue
        xx = rr[0] * x + rr[1] * y + rr[2]
        yy = rr[3] * x + rr[4] * y + rr[5]
        ww = 1.0 / (rr[6] * x + rr[7] * y + rr[8])
        out[i, 0] = xx * ww
        out[i, 1] = yy * ww
    return left

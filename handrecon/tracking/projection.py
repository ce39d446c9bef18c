"""3D points to raw pixels of both views in one compiled loop (:mod:`handrecon.core.jit`).

Where the tracker puts a marker no view measured (its prediction, and the search region
spanning its reachable set) it needs the raw pixels of 3D points. Through the rectified
views (:meth:`handrecon.stereo.rectify.Rectifier.project`: project to the rectified view,
back to a ray, OpenCV's projectPoints) that is six numpy and OpenCV calls a view, ~0.1 ms
for one point, ~0.25 ms for a region's few hundred. The same geometry as one loop: a point
X (left camera frame, mm) is R1 X in the rectified left frame; the view's rectified
camera P = [M | p] sees it along the ray R1 X + M^-1 p, which the view's rectification R
turns back into its raw camera, R^T (R1 X + M^-1 p); the lens model (OpenCV's: radial
k1-k6, tangential p1 p2, thin prism s1-s4) and the camera matrix K give the pixel. The
two paths differ only by rounding (~1e-12 px). A point not in front of the rectified rig
(rectified Z <= 0) has no pixel (NaN), as there.
"""

from __future__ import annotations

import numpy as np

from handrecon.core.jit import kernel
from handrecon.stereo.rectify import Rectifier
from handrecon.stereo.undistort import lens_coefficients


@kernel
def _lens(cx, cy, cz, K, d):  # pragma: no cover (compiled)
    """Raw px (u, v) of the ray (cx, cy, cz) in a view's raw camera: the lens model of
    the module doc (d: its 12 coefficients) and the camera matrix K."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], \
        d[10], d[11]
    x, y = cx / cz, cy / cz
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6)
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r4
    return K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]  # (projectPoints has no skew)


@kernel
def _project(X, R1, Rv, off, K, d, out):
    """Raw px (N, 2) into ``out`` of (N, 3) mm points X for one view (see the module doc):
    Rv its rectification, off its ray offset M^-1 p, K its camera matrix, d its 12 lens
    coefficients (k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4)."""
    for i in range(X.shape[0]):
        x0, y0, z0 = X[i, 0], X[i, 1], X[i, 2]
        zr = R1[2, 0] * x0 + R1[2, 1] * y0 + R1[2, 2] * z0
        if not zr > 0.0:
            out[i, 0] = np.nan
            out[i, 1] = np.nan
            continue
        rx = R1[0, 0] * x0 + R1[0, 1] * y0 + R1[0, 2] * z0 + off[0]
        ry = R1[1, 0] * x0 + R1[1, 1] * y0 + R1[1, 2] * z0 + off[1]
        rz = zr + off[2]
        # R^T (the ray in the view's raw camera)
        cx = Rv[0, 0] * rx + Rv[1, 0] * ry + Rv[2, 0] * rz
        cy = Rv[0, 1] * rx + Rv[1, 1] * ry + Rv[2, 1] * rz
        cz = Rv[0, 2] * rx + Rv[1, 2] * ry + Rv[2, 2] * rz
        if cz == 0.0:
            out[i, 0] = np.nan
            out[i, 1] = np.nan
            continue
        out[i, 0], out[i, 1] = _lens(cx, cy, cz, K, d)


@kernel
def _unrectify(x, y, Minv, Rv, K, d):  # pragma: no cover (compiled)
    """Raw px (u, v) of rectified px (x, y) of one view (NaN where its ray has no
    pixel): the ray M^-1 (x, y, 1) in the rectified camera, R^T of it in the raw one,
    the lens model."""
    rx = Minv[0, 0] * x + Minv[0, 1] * y + Minv[0, 2]
    ry = Minv[1, 0] * x + Minv[1, 1] * y + Minv[1, 2]
    rz = Minv[2, 0] * x + Minv[2, 1] * y + Minv[2, 2]
    cx = Rv[0, 0] * rx + Rv[1, 0] * ry + Rv[2, 0] * rz
    cy = Rv[0, 1] * rx + Rv[1, 1] * ry + Rv[2, 1] * rz
    cz = Rv[0, 2] * rx + Rv[1, 2] * ry + Rv[2, 2] * rz
    if cz == 0.0:
        return np.nan, np.nan
    return _lens(cx, cy, cz, K, d)


class RawProjector:
    """:meth:`Rectifier.project` (3D mm, left camera frame -> raw px per view) as one
    compiled loop per view. A lens model beyond the one above (a tilted sensor, 14
    coefficients with tilt) goes through the rectifier itself."""

    def __init__(self, rect: Rectifier) -> None:
        self.rect = rect
        self.R1 = np.ascontiguousarray(rect.R1, np.float64)
        self._views = _lens_views(rect)

    def project(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) mm, left camera frame -> raw (N, 2) px in the left and the right view
        (NaN for points not in front of the rig)."""
        X = np.ascontiguousarray(X, np.float64).reshape(-1, 3)
        if self._views is None:
            return self.rect.project(X)
        out = []
        for Rv, off, K, d, _ in self._views:
            uv = np.empty((len(X), 2))
            _project(X, self.R1, Rv, off, K, d, uv)
            out.append(uv)
        return out[0], out[1]

    def unrectified(self, v: int, x: float, y: float) -> tuple[float, float] | None:
        """Raw px of rectified px (x, y) of view ``v`` (0 left, 1 right), as
        :meth:`Rectifier.raw_left` / ``raw_right`` give it up to rounding (~1e-10 px: the
        inverse of P's left 3 x 3 where that solves with it, this lens model where that
        projects with OpenCV's); None where the lens model is one this does not hold."""
        if self._views is None:
            return None
        Rv, _, K, d, Minv = self._views[v]
        return _unrectify(float(x), float(y), Minv, Rv, K, d)


def _lens_views(rect: Rectifier) -> list[tuple] | None:
    """Per view (R, M^-1 p, K, 12 lens coefficients, M^-1) for the kernels; None for a
    lens model beyond the module doc's."""
    views = []
    for K, D, R, P in ((rect.K1, rect.D1, rect.R1, rect.P1), (rect.K2, rect.D2, rect.R2, rect.P2)):
        k = lens_coefficients(D)
        if k is None:
            return None
        d12 = np.ascontiguousarray(k[:12])
        P = np.asarray(P, np.float64)
        off = np.linalg.solve(P[:, :3], P[:, 3])
        views.append((np.ascontiguousarray(R, np.float64), off, np.ascontiguousarray(K, np.float64), d12,
                      np.ascontiguousarray(np.linalg.inv(P[:, :3]))))
    return views


def warm_up() -> None:
    """Compile, or load from the cache, the projection loop (with the array types the
    tracker passes)."""
    eye = np.eye(3)
    _project(np.array([[0.0, 0.0, 400.0]]), eye, eye, np.zeros(3), eye, np.zeros(12), np.empty((1, 2)))
    _unrectify(1.0, 2.0, eye, eye, eye, np.zeros(12))

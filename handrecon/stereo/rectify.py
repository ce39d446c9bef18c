"""Stereo pairing of marker observations: rectify centroids, check the epipolar rows.

Markers are segmented in the raw (distorted, unrectified) images; only their centroids
are mapped into the rectified images, with ``cv2.undistortPoints(..., R=R1, P=P1)``
iterated to convergence (OpenCV's default of 5 iterations leaves ~0.1 px errors at the
image corners of a k1 = -0.2 lens), run as a compiled copy of its arithmetic where that
gives its bits (:mod:`handrecon.stereo.undistort`). In the rectified images the same point lies on the
same row in both views, so a left/right pair whose rows differ by more than a tolerance
is not the same marker (or one view locked onto something else): it is flagged and not
triangulated.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import cv2
import numpy as np

from handrecon.stereo.undistort import undistort, view_params

_CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10)


def _as_rows(pts: list[tuple[float, float]]) -> np.ndarray:
    """(N, 2) float64 from N (x, y) pairs: one flat pass (np.array on the nested list
    spends longer finding its shape than copying five points)."""
    return np.fromiter(itertools.chain.from_iterable(pts), np.float64, 2 * len(pts)).reshape(-1, 2)


@dataclass
class Rectifier:
    """Per-view rectification of points. K*: (3, 3), D*: distortion, R*: (3, 3), P*: (3, 4);
    Q: (4, 4) disparity-to-depth matrix (None when not given)."""

    K1: np.ndarray
    D1: np.ndarray
    R1: np.ndarray
    P1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R2: np.ndarray
    P2: np.ndarray
    Q: np.ndarray | None = None
    # Per view: the compiled mapping's constants (None: OpenCV maps that view's points).
    _par: tuple = field(default=(None, None), init=False, repr=False, compare=False)
    # Per view: the last point list's results, raw (x, y) -> rectified (u, v).
    _recent: list = field(default_factory=lambda: [{}, {}], init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._par = tuple(self._checked_params(*self._view(v)) for v in (0, 1))

    @classmethod
    def from_calibration(cls, calib) -> "Rectifier":
        """From a ``calib_io.StereoCalibration`` (or anything with those attributes)."""
        return cls(*(np.asarray(getattr(calib, k), np.float64)
                     for k in ("K1", "D1", "R1", "P1", "K2", "D2", "R2", "P2", "Q")))

    @classmethod
    def from_rig(cls, rig, alpha: float = 0.0) -> "Rectifier":
        """Exact rectification of a synthetic ``rig.StereoRig`` (cv2.stereoRectify on its truth)."""
        R1, R2, P1, P2, Q, *_ = cv2.stereoRectify(rig.left.K, rig.left.dist, rig.right.K, rig.right.dist,
                                                  rig.size, rig.R, rig.T.reshape(3, 1), alpha=alpha)
        return cls(rig.left.K, rig.left.dist, R1, P1, rig.right.K, rig.right.dist, R2, P2, Q)

    def _view(self, v: int) -> tuple:
        return (self.K1, self.D1, self.R1, self.P1) if v == 0 else (self.K2, self.D2, self.R2, self.P2)

    @staticmethod
    def _checked_params(K, D, R, P) -> np.ndarray | None:
        """The compiled mapping's constants for one view, once it gave OpenCV's bits on a
        grid over (and beyond) the image: else None, and OpenCV maps (an OpenCV whose
        iteration differs from the one :mod:`handrecon.stereo.undistort` repeats)."""
        par = view_params(K, D, R, P, _CRIT)
        if par is None:
            return None
        cx, cy = float(np.asarray(K)[0, 2]), float(np.asarray(K)[1, 2])
        gx, gy = np.meshgrid(np.linspace(-0.1, 2.1, 12) * cx, np.linspace(-0.1, 2.1, 9) * cy)
        grid = np.column_stack([gx.ravel(), gy.ravel()])
        got = np.empty_like(grid)
        left = undistort(grid, par, got)
        want = cv2.undistortPoints(grid.reshape(-1, 1, 2), K, D, R=R, P=P, criteria=_CRIT).reshape(-1, 2)
        done = ~np.isnan(got).any(1)
        if left == len(grid) or not np.array_equal(got[done], want[done]):
            return None
        return par

    def _rect(self, uv: np.ndarray, v: int) -> np.ndarray:
        """(N, 2) float64 raw px of view ``v`` -> (N, 2) rectified px: OpenCV's
        ``undistortPoints`` iterated to convergence, compiled where that gives its bits."""
        par = self._par[v]
        if par is not None and len(uv):
            out = np.empty((len(uv), 2))
            if not undistort(uv, par, out):
                return out
            # A point beyond where the compiled steps are OpenCV's (far outside the
            # image): the batch is OpenCV's, which maps every point on its own.
        if not len(uv):
            return np.zeros((0, 2))
        K, D, R, P = self._view(v)
        return cv2.undistortPoints(uv.reshape(-1, 1, 2), K, D, R=R, P=P, criteria=_CRIT).reshape(-1, 2)

    def left(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) raw left pixels -> (N, 2) rectified left pixels."""
        return self._rect(np.ascontiguousarray(uv, np.float64).reshape(-1, 2), 0)

    def right(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) raw right pixels -> (N, 2) rectified right pixels."""
        return self._rect(np.ascontiguousarray(uv, np.float64).reshape(-1, 2), 1)

    def left_points(self, pts: list[tuple[float, float]]) -> list[list[float]]:
        """:meth:`left` for a list of (x, y) tuples of raw px, as a list of [u, v]
        rectified px (for per-frame code with a handful of points: no arrays either way)."""
        return self._points(pts, 0)

    def right_points(self, pts: list[tuple[float, float]]) -> list[list[float]]:
        """:meth:`right` for a list of (x, y) tuples of raw px, as a list of [u, v] rectified px."""
        return self._points(pts, 1)

    def _points(self, pts: list[tuple[float, float]], v: int) -> list[list[float]]:
        # A pair maps its blob centres here twice (labelling, then the right tracks and
        # the offset's rows: some of the same points): the previous call's points are
        # looked up (cheaper than the kernel's call for a few points), else mapped.
        if not pts:
            return []
        recent = self._recent[v]
        got = [recent.get(p) for p in pts]
        if None not in got:
            return [[u, w] for u, w in got]  # copies: the caller may change its lists
        out = self._rect(_as_rows(pts), v).tolist()
        self._recent[v] = dict(zip(pts, [(u, w) for u, w in out]))
        return out

    def _raw(self, uv: np.ndarray, K, D, R, P) -> np.ndarray:
        uv = np.asarray(uv, np.float64).reshape(-1, 2)
        if len(uv) == 0:
            return np.zeros((0, 2))
        # Rectified pixel -> ray in the rectified camera (P's left 3x3 is the new camera
        # matrix) -> ray in the raw camera (R maps raw to rectified) -> distorted pixel.
        rays = np.linalg.solve(P[:, :3], np.column_stack([uv, np.ones(len(uv))]).T).T
        rays = rays @ R  # (R^T ray^T)^T
        pts, _ = cv2.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
        return pts.reshape(-1, 2)

    def raw_left(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) rectified left pixels -> (N, 2) raw left pixels (inverse of :meth:`left`)."""
        return self._raw(uv, self.K1, self.D1, self.R1, self.P1)

    def raw_right(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) rectified right pixels -> (N, 2) raw right pixels (inverse of :meth:`right`)."""
        return self._raw(uv, self.K2, self.D2, self.R2, self.P2)

    def max_disparity_sign(self) -> float:
        """+1 when left x - right x is positive for points in front (horizontal rigs: yes)."""
        return 1.0 if self.P2[0, 3] <= 0 else -1.0

    @property
    def focal(self) -> float:
        """The rectified cameras' focal length, px (both views share it)."""
        return float(self.P1[0, 0])

    @property
    def baseline(self) -> float:
        """|T| along the rectified x axis, mm (P2[0, 3] = -f * baseline)."""
        return abs(float(self.P2[0, 3]) / float(self.P2[0, 0]))

    def project_rectified(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) mm in the left camera frame -> rectified (N, 2) px in the left and the
        right view (NaN for points not in front of the rig)."""
        Xr = np.asarray(X, np.float64).reshape(-1, 3) @ self.R1.T  # the rectified left frame
        h = np.column_stack([Xr, np.ones(len(Xr))])
        out = []
        for P in (self.P1, self.P2):
            q = h @ P.T
            with np.errstate(invalid="ignore", divide="ignore"):
                uv = q[:, :2] / q[:, 2:3]
            uv[~(q[:, 2] > 0)] = np.nan
            out.append(uv)
        return out[0], out[1]

    def project(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) mm in the left camera frame -> raw (N, 2) px in the left and right view."""
        l, r = self.project_rectified(X)
        return self.raw_left(l), self.raw_right(r)

    def on_ray(self, uv_rect: np.ndarray, depth: float, is_left: bool) -> np.ndarray:
        """(3,) mm, left camera frame: the point seen at rectified px ``uv_rect`` (2,) of one
        view at ``depth`` mm along the rectified optical axis (Z of the rectified frame)."""
        P = self.P1 if is_left else self.P2
        x, y = float(uv_rect[0]), float(uv_rect[1])
        Z = float(depth)
        # x Z = P00 X + P02 Z + P03 and y Z = P11 Y + P12 Z + P13 (P01 = P10 = 0 when rectified)
        Xr = np.array(((x * Z - P[0, 2] * Z - P[0, 3]) / P[0, 0], (y * Z - P[1, 2] * Z - P[1, 3]) / P[1, 1], Z))
        return Xr @ self.R1  # back to the left camera frame: R1^T Xr


@dataclass
class StereoPair:
    """One marker's pairing result. uv_*: rectified pixels or None; row_error: |v_l - v_r| px."""

    uv_left: tuple[float, float] | None
    uv_right: tuple[float, float] | None
    row_error: float | None
    epipolar_ok: bool


def pair(uv_left_raw, uv_right_raw, rect: Rectifier, row_tol: float = 2.5) -> StereoPair:
    """Rectify one marker's raw centroids (either may be None) and check the epipolar rows.

    A pair passes when both exist, |v_left - v_right| <= row_tol pixels and the disparity
    has the sign of a point in front of the rig.
    """
    l = None if uv_left_raw is None else rect.left(np.asarray(uv_left_raw))[0]
    r = None if uv_right_raw is None else rect.right(np.asarray(uv_right_raw))[0]
    if l is None or r is None:
        return StereoPair(None if l is None else (float(l[0]), float(l[1])),
                          None if r is None else (float(r[0]), float(r[1])), None, False)
    err = float(abs(l[1] - r[1]))
    disp = (l[0] - r[0]) * rect.max_disparity_sign()
    return StereoPair((float(l[0]), float(l[1])), (float(r[0]), float(r[1])), err,
                      bool(err <= row_tol and disp > 0))


def rectify_pairs(uv_left_raw: np.ndarray, uv_right_raw: np.ndarray, rect: Rectifier,
                  row_tol: float = 2.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`pair`: (N, 2) raw left/right (NaN rows allowed) -> rectified left,
    rectified right (N, 2) and ok (N,) bool."""
    l = np.asarray(uv_left_raw, np.float64).reshape(-1, 2)
    r = np.asarray(uv_right_raw, np.float64).reshape(-1, 2)
    # NaN rows go through undistortPoints as NaN and fail every comparison below: no
    # masking needed (it cost more than the mapping of five points).
    lr, rr = rect.left(l), rect.right(r)
    lr[~np.isfinite(rr).all(1)] = np.nan  # a pair or nothing, on both sides
    rr[~np.isfinite(lr).all(1)] = np.nan
    ok = (np.abs(lr[:, 1] - rr[:, 1]) <= row_tol) & ((lr[:, 0] - rr[:, 0]) * rect.max_disparity_sign() > 0)
    return lr, rr, ok

"""Stereo calibration from chessboard corner pairs: mono fits, stereo fit, rectification.

The procedure (Zhang's method per camera, then the stereo extrinsics) follows the
thesis' section 2.1.2 and OpenCV's calib3d, with two additions a careful user would make:
pairs whose reprojection error is far above the median are dropped and the fit repeated
(a blurred or mis-detected view otherwise drags every parameter), and the result is
checked by the quantity the rest of the pipeline relies on: how well corresponding
corners share a row after rectification.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .calib_io import StereoCalibration
from .errors import CalibrationError

# k3 is left out: webcam lenses rarely need it, and with 15-30 views it trades off
# against k1/k2 and makes the model extrapolate badly in the corners.
MONO_FLAGS = cv2.CALIB_FIX_K3 | getattr(cv2, "CALIB_FIX_SKEW", 0)
_CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
UNDISTORT_CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)


@dataclass
class CornerPair:
    """Detected corners of one pair: (N, 2) px each, same physical corner order."""

    name: str
    left: np.ndarray
    right: np.ndarray


@dataclass
class CalibrationReport:
    calibration: StereoCalibration
    rms_left: float
    rms_right: float
    rms_stereo: float
    row_error_px: float
    used: list[str]
    rejected: list[tuple[str, str]] = field(default_factory=list)
    per_pair_error: dict[str, float] = field(default_factory=dict)


def _obj(object_points: np.ndarray, n: int) -> list[np.ndarray]:
    return [object_points.astype(np.float32).reshape(-1, 1, 3)] * n


def _img(points: list[np.ndarray]) -> list[np.ndarray]:
    return [p.astype(np.float32).reshape(-1, 1, 2) for p in points]


def _fit_stereo(object_points: np.ndarray, pairs: list[CornerPair], size: tuple[int, int]):
    obj = _obj(object_points, len(pairs))
    left = _img([p.left for p in pairs])
    right = _img([p.right for p in pairs])
    rms1, K1, D1, *_ = cv2.calibrateCamera(obj, left, size, None, None, flags=MONO_FLAGS, criteria=_CRIT)
    rms2, K2, D2, *_ = cv2.calibrateCamera(obj, right, size, None, None, flags=MONO_FLAGS, criteria=_CRIT)
    # Joint refinement of intrinsics and extrinsics from the mono estimates: the stereo
    # constraint adds information about each camera's focal length and distortion.
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | MONO_FLAGS
    rms, K1, D1, K2, D2, R, T, E, F, _rv, _tv, per_view = cv2.stereoCalibrateExtended(
        obj, left, right, K1, D1, K2, D2, size, None, None, flags=flags, criteria=_CRIT)
    return rms1, rms2, rms, K1, D1, K2, D2, R, T, E, F, per_view


def rectified_rows(calib: StereoCalibration, left_px: np.ndarray, right_px: np.ndarray):
    """Raw corner pixels (N, 2) of both views -> their rectified pixels (N, 2) each."""
    l = cv2.undistortPoints(left_px.reshape(-1, 1, 2).astype(np.float64), calib.K1, calib.D1,
                            R=calib.R1, P=calib.P1, criteria=UNDISTORT_CRIT).reshape(-1, 2)
    r = cv2.undistortPoints(right_px.reshape(-1, 1, 2).astype(np.float64), calib.K2, calib.D2,
                            R=calib.R2, P=calib.P2, criteria=UNDISTORT_CRIT).reshape(-1, 2)
    return l, r


def calibrate_pairs(object_points: np.ndarray, pairs: list[CornerPair], size: tuple[int, int],
                    min_pairs: int = 8, outlier_factor: float = 3.0,
                    outlier_floor_px: float = 0.5) -> CalibrationReport:
    """Calibrate a stereo pair from corner pairs of a planar board.

    object_points: (N, 3) mm board corners; pairs: detections (N, 2) px per view;
    size: (w, h) px. Pairs whose stereo RMS exceeds ``outlier_factor`` x the median (and
    ``outlier_floor_px``) are dropped and the fit repeated, at most twice.
    """
    if len(pairs) < min_pairs:
        raise CalibrationError(f"only {len(pairs)} usable pair(s) where both views see the whole "
                               f"board; need at least {min_pairs} (--min-pairs)")
    rejected: list[tuple[str, str]] = []
    current = list(pairs)
    for _round in range(3):
        try:
            fit = _fit_stereo(object_points, current, size)
        except cv2.error as exc:
            raise CalibrationError(f"the calibration did not converge: {exc.err}") from None
        per_view = np.asarray(fit[-1]).reshape(len(current), -1).max(axis=1)
        median = float(np.median(per_view))
        limit = max(outlier_factor * median, outlier_floor_px)
        bad = [i for i, e in enumerate(per_view) if e > limit]
        if not bad or len(current) - len(bad) < min_pairs:
            break
        for i in bad:
            rejected.append((current[i].name, f"reprojection error {per_view[i]:.2f} px is over "
                                              f"{outlier_factor:g}x the median {median:.2f} px"))
        current = [p for i, p in enumerate(current) if i not in set(bad)]
    rms1, rms2, rms, K1, D1, K2, D2, R, T, E, F, per_view = fit
    R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(
        K1, D1, K2, D2, size, R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    calib = StereoCalibration(
        image_width=size[0], image_height=size[1], K1=K1, D1=D1.ravel(), K2=K2, D2=D2.ravel(),
        R=R, T=T.ravel(), E=E, F=F, R1=R1, R2=R2, P1=P1, P2=P2, Q=Q, rms=float(rms),
        pairs_used=len(current))
    row_errors = []
    for p in current:
        l, r = rectified_rows(calib, p.left, p.right)
        row_errors.append(np.abs(l[:, 1] - r[:, 1]))
    row_error = float(np.mean(np.concatenate(row_errors)))
    calib.extra = {"rms_left": float(rms1), "rms_right": float(rms2),
                   "baseline_mm": calib.baseline_mm, "rectified_row_error_px": row_error}
    per_pair = {p.name: float(e) for p, e in zip(current, np.asarray(per_view).reshape(len(current), -1).max(axis=1))}
    return CalibrationReport(calibration=calib, rms_left=float(rms1), rms_right=float(rms2),
                             rms_stereo=float(rms), row_error_px=row_error,
                             used=[p.name for p in current], rejected=rejected,
                             per_pair_error=per_pair)


def triangulate_rectified(calib: StereoCalibration, left_px: np.ndarray, right_px: np.ndarray) -> np.ndarray:
    """Raw pixel correspondences (N, 2) -> (N, 3) mm in the left camera frame via Q and R1.

    The same path the live loop takes for markers: rectify, disparity, Q, then R1^T.
    """
    l, r = rectified_rows(calib, left_px, right_px)
    disparity = l[:, 0] - r[:, 0]
    h = np.column_stack([l[:, 0], l[:, 1], disparity, np.ones(len(l))]) @ calib.Q.T
    X_rect = h[:, :3] / h[:, 3:4]
    return X_rect @ calib.R1  # R1^T applied row-wise

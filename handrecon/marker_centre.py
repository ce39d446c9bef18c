"""Sub-pixel marker centre from its blob: circle fit when the disc is partly hidden.

A fingertip marker is a ball on the finger, so its own finger (and, as it flexes, the
other phalanges) hides part of its disc in most poses. The centroid of what is visible
then slides away from the ball's centre, by up to ~2 px at 45 cm on the synthetic rig,
and the error is not the same in both views. The silhouette's outer arc still lies on the
ball's circle: fitting a circle to the blob's outline and discarding the outline points
well inside it (the cut where the occluder crosses) recovers the centre. On a rendered
take this took the per-view error of occluded fingertips from 1.3-1.8 px RMS to
0.35-0.5 px. When the fit is doubtful (few points, a poor fit, a radius unlike the
marker's) the caller keeps its centroid.
"""

from __future__ import annotations

import cv2
import numpy as np

# Outline points this far inside the fitted circle (px, or fraction of r) are the cut.
_INSIDE_PX = 0.8
_INSIDE_FRAC = 0.08
_MAX_RMS_PX = 0.6
_MIN_POINTS = 12
_MIN_KEPT_FRACTION = 0.45
_ROUNDS = 3


def _kasa(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float] | None:
    """Algebraic least-squares circle through points: (cx, cy, r) or None if degenerate."""
    n = float(len(x))
    mx, my = x.mean(), y.mean()
    u, v = x - mx, y - my  # centred: well conditioned normal equations
    suu, svv, suv = (u * u).sum(), (v * v).sum(), (u * v).sum()
    z = u * u + v * v
    suz, svz = (u * z).sum(), (v * z).sum()
    det = suu * svv - suv * suv
    if abs(det) < 1e-9:
        return None
    a = 0.5 * (svv * suz - suv * svz) / det
    b = 0.5 * (suu * svz - suv * suz) / det
    r2 = a * a + b * b + (suu + svv) / n
    return float(mx + a), float(my + b), float(np.sqrt(r2))


def fit_circle(blob: np.ndarray, r_prior: float | None = None) -> tuple[float, float, float] | None:
    """Circle of a marker blob: (cx, cy, r) px in ``blob``'s coordinates, or None.

    blob: (h, w) uint8, non-zero on the marker's pixels (one connected blob).
    r_prior: the marker's radius in px when known (from earlier unhidden frames); a fit
    whose radius differs by more than 25 % from it is refused.
    The outline runs through the centres of the blob's edge pixels, so r comes out about
    0.4 px short, and a hidden disc's centre about 0.1-0.25 px towards its visible arc.
    """
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    pts = max(contours, key=len).reshape(-1, 2).astype(np.float64)
    if len(pts) < _MIN_POINTS:
        return None
    x, y = pts[:, 0], pts[:, 1]
    fit = _kasa(x, y)
    for _ in range(_ROUNDS):
        if fit is None:
            return None
        cx, cy, r = fit
        d = np.hypot(x - cx, y - cy) - r
        keep = d > -max(_INSIDE_PX, _INSIDE_FRAC * r)
        if keep.sum() < max(_MIN_POINTS, _MIN_KEPT_FRACTION * len(pts)):
            return None  # most of the outline is not on one circle: not a partly hidden ball
        if keep.all():
            break
        x, y = x[keep], y[keep]
        fit = _kasa(x, y)
    if fit is None:
        return None
    cx, cy, r = fit
    rms = float(np.sqrt(np.mean((np.hypot(x - cx, y - cy) - r) ** 2)))
    if rms > _MAX_RMS_PX:
        return None
    if r_prior is not None and abs(r - r_prior) > 0.25 * r_prior:
        return None
    return cx, cy, r

"""Marker centres in the two rectified views -> 3D points in the left camera's own frame.

The thesis (2.1.2.4, 3.1.3) reprojects with the Q matrix of the rectification:
``[X Y Z W]^T = Q [u v (u - u') 1]^T`` and the point is ``(X/W, Y/W, Z/W)`` in the
*rectified* left frame. SPEC asks for the left camera's own (unrectified) frame, so the
point is rotated back with ``R1^T`` (``R1`` maps unrectified left-camera coordinates to
rectified ones, as returned by ``cv2.stereoRectify``).
"""

from __future__ import annotations

import numpy as np
from handrecon.core.jit import fma as _fma
from handrecon.core.jit import kernel


def reproject(uv_left: np.ndarray, uv_right: np.ndarray, Q: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """Triangulate rectified pixel pairs.

    uv_left, uv_right: (N, 2) pixels in the rectified left / right images (same row up to
    noise; only the left row ``v`` is used, as in the thesis).
    Q: (4, 4) disparity-to-depth matrix; R1: (3, 3) left rectification rotation.
    Returns (N, 3) mm in the left camera frame (OpenCV axes). A row whose input is not
    finite, whose homogeneous weight is zero, or whose depth in the rectified frame is not
    positive (zero or wrong-signed disparity) is NaN; nothing is raised for bad rows.
    """
    uv_l = np.asarray(uv_left, dtype=np.float64).reshape(-1, 2)
    uv_r = np.asarray(uv_right, dtype=np.float64).reshape(-1, 2)
    if uv_l.shape != uv_r.shape:
        raise ValueError(f"uv_left {uv_l.shape} and uv_right {uv_r.shape} differ in shape")
    Qm = np.asarray(Q, dtype=np.float64).reshape(4, 4)
    R = np.asarray(R1, dtype=np.float64).reshape(3, 3)
    n = uv_l.shape[0]
    hom = np.empty((n, 4))
    hom[:, 0] = uv_l[:, 0]
    hom[:, 1] = uv_l[:, 1]
    hom[:, 2] = uv_l[:, 0] - uv_r[:, 0]
    hom[:, 3] = 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        xyzw = hom @ Qm.T
        w = xyzw[:, 3:4]
        rect = xyzw[:, :3] / w
    bad = ~np.isfinite(rect).all(axis=1) | ~(rect[:, 2] > 0.0)
    rect[bad] = np.nan
    # Row vectors: p_cam = R1^T p_rect  <=>  p_cam^T = p_rect^T R1.
    return rect @ R


@kernel
def _triangulate(c: np.ndarray, Q: np.ndarray, R1: np.ndarray, out: np.ndarray) -> None:
    # (Filling the caller's array: returning one costs a microsecond more a call.)
    for k in range(c.shape[0] // 4):
        u, v = c[4 * k], c[4 * k + 1]
        d = u - c[4 * k + 2]
        # [u v d 1] @ Q.T, then / w: each sum in the order, and with the rounding, of numpy's.
        w = _fma(1.0, Q[3, 3], _fma(d, Q[3, 2], _fma(v, Q[3, 1], u * Q[3, 0])))
        X = _fma(1.0, Q[0, 3], _fma(d, Q[0, 2], _fma(v, Q[0, 1], u * Q[0, 0]))) / w
        Y = _fma(1.0, Q[1, 3], _fma(d, Q[1, 2], _fma(v, Q[1, 1], u * Q[1, 0]))) / w
        Z = _fma(1.0, Q[2, 3], _fma(d, Q[2, 2], _fma(v, Q[2, 1], u * Q[2, 0]))) / w
        if not (np.isfinite(X) and np.isfinite(Y) and np.isfinite(Z) and Z > 0.0):
            out[k, :] = np.nan
            out[k, 4] = 0.0
            continue
        # p_cam = R1^T p_rect (row vectors: p_rect @ R1), and its rectified depth back.
        x = _fma(Z, R1[2, 0], _fma(Y, R1[1, 0], X * R1[0, 0]))
        y = _fma(Z, R1[2, 1], _fma(Y, R1[1, 1], X * R1[0, 1]))
        z = _fma(Z, R1[2, 2], _fma(Y, R1[1, 2], X * R1[0, 2]))
        out[k, 0], out[k, 1], out[k, 2] = x, y, z
        out[k, 3] = _fma(z, R1[2, 2], _fma(y, R1[2, 1], x * R1[2, 0]))
        out[k, 4] = 1.0 if np.isfinite(x) and np.isfinite(y) and np.isfinite(z) else 0.0


def triangulate_rows(c: np.ndarray, Q: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """:func:`reproject` of (K, 4) rows (x_l, y_l, x_r, y_r) rectified px (or the same
    flattened, (4K,)) in one compiled loop (numpy's per-call cost exceeds the arithmetic
    of a handful of points), with each point's depth in the rectified frame: (K, 5) rows
    (X, Y, Z mm in the left camera frame, rectified depth mm, 1.0 where the point is finite
    else 0.0). Q: (4, 4), R1: (3, 3)."""
    c = _flat(c).reshape(-1)
    out = np.empty((len(c) // 4, 5))
    _triangulate(c, _flat(Q), _flat(R1), out)
    return out


def _flat(a: np.ndarray) -> np.ndarray:
    """``a`` as C-contiguous float64 (itself when it is one already: the usual case)."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, np.float64)


def warm_up() -> None:
    """Compile (or load from the cache) the triangulation kernel."""
    eye = np.eye(4)
    triangulate_rows(np.array([10.0, 5.0, 2.0, 5.0]), eye, np.ascontiguousarray(eye[:3, :3]))

"""CAMSHIFT (thesis 2.1.3.2.3) on a window's mask, compiled, window for window as
``cv2.CamShift`` computes it.

Why here: the tracker runs CAMSHIFT in ten small windows a pair, and each ``cv2.CamShift``
call cost its Python-to-OpenCV overhead, not its pixels. These loops are called from the
per-pair detection kernel (:mod:`.window_blobs`). They follow OpenCV's documented
algorithm and its integer window arithmetic (the tests compare them with
``cv2.CamShift`` on random masks and windows):

1. mean shift: the window (clipped to the image; a window off the image restarts as a
   1 x 1 window at the image's centre) moves by the rounded offset of its mass centre
   from its centre (half the *initial* clipped size), held inside the image, until it
   moves less than eps (the squared integer move compared with round(eps^2)) or after
   ``max_iter`` moves;
2. the window grows by 10 px each side (clipped), and its zeroth to second order moments
   give the blob's orientation and its axes' lengths (4 standard deviations); the new
   window is centred on the rounded mass centre, as wide and high as the rotated axes'
   projections plus 2 px, clipped to the image. An empty grown window is returned as is.

The masks are gate masks (0 or 255): the mask is read once into its runs, and every
window's moments are sums over the runs in closed form. All moments are exact integer
sums (OpenCV's are too, for 8-bit images of this size), and rounding is half to even, as
``cvRound``.
"""

from __future__ import annotations

import math

import numpy as np

from handrecon.core.jit import kernel
from handrecon.markers.blob_label import mask_runs, max_runs

_TOLERANCE = 10  # px the window grows each side before its size is measured
_DBL_EPSILON = 2.220446049250313e-16


@kernel
def _round(x: float) -> int:  # pragma: no cover (compiled)
    return int(np.rint(x))


@kernel
def _half(n):  # pragma: no cover (compiled)
    """n / 2 rounded toward zero (C's integer division)."""
    return n // 2 if n >= 0 else -((-n) // 2)


@kernel
def _clip(x, y, w, h, W, H):  # pragma: no cover (compiled)
    """The rectangle (x, y, w, h) intersected with the image [0, W) x [0, H); (0, 0, 0, 0)
    when they do not overlap."""
    x1, y1 = max(x, 0), max(y, 0)
    w1, h1 = min(x + w, W) - x1, min(y + h, H) - y1
    if w1 <= 0 or h1 <= 0:
        return 0, 0, 0, 0
    return x1, y1, w1, h1


@kernel
def _moments(runs, first, x, y, w, h):  # pragma: no cover (compiled)
    """m00, m10, m01, m20, m11, m02 (float64, exact) of the rectangle (x, y, w, h) of a
    0/255 mask given as its runs (:func:`.blob_label.mask_runs`), coordinates from the
    rectangle's corner: each run's pixel columns a..b in it add their sums in closed form."""
    m00 = m10 = m01 = m20 = m11 = m02 = 0
    xe = x + w - 1
    for yy in range(h):
        for i in range(first[y + yy], first[y + yy + 1]):
            a, b = max(runs[i, 1], x) - x, min(runs[i, 2], xe) - x
            if a > b:
                continue
            n = b - a + 1
            sx = (a + b) * n // 2
            sxx = (b * (b + 1) * (2 * b + 1) - (a - 1) * a * (2 * a - 1)) // 6
            m00 += n
            m10 += sx
            m01 += n * yy
            m20 += sxx
            m11 += sx * yy
            m02 += n * yy * yy
    return (255.0 * m00, 255.0 * m10, 255.0 * m01, 255.0 * m20, 255.0 * m11, 255.0 * m02)


@kernel
def mean_shift(runs, first, W, H, x, y, w, h, max_iter, eps):  # pragma: no cover (compiled)
    """Mean shift of the window (x, y, w, h) px (w, h > 0) on a W x H 0/255 mask given as
    its runs (:func:`.blob_label.mask_runs`), as ``cv2.meanShift`` with a count and eps
    criterion: the final window (x, y, w, h)."""
    _, _, w0, h0 = _clip(x, y, w, h, W, H)  # the half size moves are measured from
    e2 = float(_round(max(eps, 0.0) * max(eps, 0.0)))
    cx, cy, cw, ch = x, y, w, h
    for _ in range(max(max_iter, 1)):
        cx, cy, cw, ch = _clip(cx, cy, cw, ch, W, H)
        if cx == 0 and cy == 0 and cw == 0 and ch == 0:
            cx, cy = W // 2, H // 2
        cw, ch = max(cw, 1), max(ch, 1)
        m00, m10, m01, _, _, _ = _moments(runs, first, cx, cy, cw, ch)
        if abs(m00) < _DBL_EPSILON:
            break
        dx = _round(m10 / m00 - w0 * 0.5)
        dy = _round(m01 / m00 - h0 * 0.5)
        nx = min(max(cx + dx, 0), W - cw)
        ny = min(max(cy + dy, 0), H - ch)
        dx, dy = nx - cx, ny - cy
        cx, cy = nx, ny
        if dx * dx + dy * dy < e2:
            break
    return cx, cy, cw, ch


@kernel
def _near_half(v, tol):  # pragma: no cover (compiled)
    """Whether rounding v (>= 0 or not) to an integer could go either way within tol."""
    return abs(v - np.floor(v) - 0.5) < tol


@kernel
def cam_shift(img, c, W, H, x, y, w, h, max_iter, eps):  # pragma: no cover (compiled)
    """CAMSHIFT of the window (x, y, w, h) px (w, h > 0) on the 0/255 mask img[:H, c:c +
    W] (img as for :func:`.blob_label.mask_runs`): the window (x, y, w, h) ``cv2.CamShift``
    returns with a count and eps criterion, and whether that is sure.

    Not sure: a value rounded to the window's corner or size lies within its possible
    floating-point error of a rounding boundary, or the blob is so nearly round that its
    orientation is noise. OpenCV's build may fuse multiply-adds, which moves the central
    moments by a few units of their last place (up to ~1e-9 on a 50 px window, after
    cancellation): a caller that needs OpenCV's window exactly asks ``cv2.CamShift`` then.
    """
    runs = np.empty((max_runs(W, H), 4), np.int64)  # the mask read once; moments from runs
    _, first = mask_runs(img, c, 0, 0, W, H, runs)
    x, y, w, h = mean_shift(runs, first, W, H, x, y, w, h, max_iter, eps)
    x, y = max(x - _TOLERANCE, 0), max(y - _TOLERANCE, 0)
    w, h = min(w + 2 * _TOLERANCE, W - x), min(h + 2 * _TOLERANCE, H - y)
    m00, m10, m01, m20, m11, m02 = _moments(runs, first, x, y, w, h)
    if abs(m00) < _DBL_EPSILON:
        return x, y, w, h, True
    inv = 1.0 / m00
    ux, uy = m10 * inv + x, m01 * inv + y
    xc, yc = _round(ux), _round(uy)
    mx, my = m10 * inv, m01 * inv  # the central moments as OpenCV completes them
    mu20 = m20 - m10 * mx
    mu11 = m11 - m10 * my
    mu02 = m02 - m01 * my
    a, b, c = mu20 * inv, mu11 * inv, mu02 * inv
    square = math.sqrt(4 * b * b + (a - c) * (a - c))
    theta = math.atan2(2 * b, a - c + square)
    cs, sn = math.cos(theta), math.sin(theta)
    rot_a = max(0.0, cs * cs * mu20 + 2 * cs * sn * mu11 + sn * sn * mu02)
    rot_c = max(0.0, sn * sn * mu20 - 2 * cs * sn * mu11 + cs * cs * mu02)
    length = math.sqrt(rot_a * inv) * 4
    width = math.sqrt(rot_c * inv) * 4
    if length < width:  # the axes' order: length is the longer (the sizes below do not mind)
        length, width = width, length
        cs, sn = sn, cs
    w = min(max(_round(abs(length * cs)), _round(abs(width * sn))) + 2, (W - xc) * 2)
    h = min(max(_round(abs(length * sn)), _round(abs(width * cs))) + 2, (H - yc) * 2)
    x = max(0, xc - _half(w))
    y = max(0, yc - _half(h))
    # Error bounds, generous: e_a on a, b, c (the moments' cancellation), et on theta.
    e_a = 1e-14 * (m20 + m02 + abs(m11)) * inv
    spread = abs(a - c) + 2 * abs(b)
    sure = spread > 1e-6 * (a + c) and spread > 1e3 * e_a
    if sure:
        tol = 1e-6 + 8 * length * e_a / spread + 8 * math.sqrt(e_a)
        sure = not (_near_half(ux, 1e-6) or _near_half(uy, 1e-6)
                    or _near_half(abs(length * cs), tol) or _near_half(abs(width * sn), tol)
                    or _near_half(abs(length * sn), tol) or _near_half(abs(width * cs), tol))
    return x, y, min(W - x, w), min(H - y, h), sure

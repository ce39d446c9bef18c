"""Marker segmentation: HSV gate (hue bins, saturation range, value floor) and the
forward neighbour search (FNS) noise filter of the thesis (sections 2.1.3.2.2, 3.1.2.1).

Masks are uint8 images, 0 = rejected; any non-zero value = accepted. Several markers can
share one integer image as bit planes (bit k = marker k); every function here is bitwise,
so it filters all planes at once and independently.

Forward neighbour search, the definition implemented (the thesis text leaves details open):

* A *forward path* is a sequence of accepted pixels in which each next pixel is the
  South (x, y+1), South-East (x+1, y+1) or East (x+1, y) neighbour of the previous one.
* The *run* started at an accepted pixel s, F(s), is the set of accepted pixels reached
  from s by forward paths (s included).
* Its *extent* is the Chebyshev distance from s to the furthest pixel of the run:
  ext(s) = max over q in F(s) of max(q.x - s.x, q.y - s.y) (the "ending pixel at the
  lower right").
* An accepted pixel p is **kept** iff it belongs to the run of some start s whose extent is
  at least ``min_extent`` (L); all pixels only in short runs are discarded. L = 0 keeps
  every accepted pixel; an isolated pixel has extent 0; an n x n block has extent n - 1.

Fast evaluation, exactly equal to the definition (tests compare it with the plain
pixel-by-pixel flood fill): (1) ext(s) >= L iff some pixel at Chebyshev offset exactly L
is reachable from s, because a forward path never decreases max(dx, dy) and increases it
by at most 1 per step, so it can be cut where that value first reaches L, inside the
(L+1) x (L+1) box below-right of s. (2) If p is in F(s) for a good s, the last pixel s' on
the path s -> p with max(p - s') >= L (or s itself) is also good, lies in the box above-left
of p, and reaches p inside it. So both tests are bounded: M[a][b](s) = "s + (a, b) is
reachable from s" obeys M[a][b] = A(s + (a, b)) & (M[a-1][b] | M[a][b-1] | M[a-1][b-1]),
and kept(p) = OR over (a, b) in [0, L]^2 of (M[a][b] & good)(p - (a, b)). That is about
3 (L + 1)^2 whole-array bitwise operations, independent of the image content.
"""

from __future__ import annotations

import cv2
import numpy as np

from .colors import ColorModel, MarkerColor


def to_hsv(bgr: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR -> (H, W, 3) uint8 HSV, OpenCV's 8-bit hue 0-179."""
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)


def channel_luts(markers: list[MarkerColor], bits: list[int] | None = None) -> np.ndarray:
    """(256, 1, 3) LUT for cv2.LUT on an HSV image: channel c maps value -> bit set of the
    markers whose gate on channel c (hue bins / saturation range / value floor) passes.

    ``bits`` gives each marker's bit (default 0, 1, ...); at most 8 markers (uint8).
    """
    bits = list(range(len(markers))) if bits is None else bits
    lut = np.zeros((256, 1, 3), np.uint8)
    v = np.arange(256)
    for m, b in zip(markers, bits):
        flag = np.uint8(1 << b)
        lut[m.hue_lut() > 0, 0, 0] |= flag
        lut[(v >= m.sat_range[0]) & (v <= m.sat_range[1]), 0, 1] |= flag
        lut[v >= m.val_min, 0, 2] |= flag
    return lut


def gate_bits(hsv: np.ndarray, lut: np.ndarray) -> np.ndarray:
    """(H, W, 3) HSV -> (H, W) uint8 bit set: bit k = marker k's hue, S and V gates all pass."""
    g = cv2.LUT(hsv, lut)
    # numpy on the strided channel views: cv2 would first copy each channel (measured
    # 10-35 % slower from 40 x 40 windows to whole 640 x 480 frames).
    return g[:, :, 0] & g[:, :, 1] & g[:, :, 2]


def hsv_boxes(marker: MarkerColor) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """The marker's gate as inclusive HSV boxes ((h, s, v) low, (h, s, v) high) for
    ``cv2.inRange``, one per run of consecutive selected hues: a pixel passes the gate
    exactly when it lies in one of them (red, split across 0/180, takes two)."""
    sel = np.flatnonzero(marker.hue_lut()[:180])
    lo_s, hi_s = int(marker.sat_range[0]), int(marker.sat_range[1])
    v = int(marker.val_min)
    if len(sel) == 0:
        return [((255, 255, 255), (0, 0, 0))]  # an empty box: nothing passes
    breaks = np.flatnonzero(np.diff(sel) > 1)
    starts = np.concatenate(([sel[0]], sel[breaks + 1]))
    ends = np.concatenate((sel[breaks], [sel[-1]]))
    return [((int(a), lo_s, v), (int(b), hi_s, 255)) for a, b in zip(starts, ends)]


def marker_mask(bgr: np.ndarray, marker: MarkerColor) -> np.ndarray:
    """(H, W, 3) uint8 BGR -> (H, W) uint8 mask (255 = the marker's back-projection passes)."""
    bits = gate_bits(to_hsv(bgr), channel_luts([marker]))
    return np.where(bits > 0, np.uint8(255), np.uint8(0))


def model_masks(bgr: np.ndarray, model: ColorModel, min_extent: int = 3) -> dict[str, np.ndarray]:
    """Every marker's FNS-cleaned mask over the whole image: name -> (H, W) uint8 0/255."""
    names = model.names()
    bits = gate_bits(to_hsv(bgr), channel_luts([model[n] for n in names]))
    bits = forward_neighbour_filter(bits, min_extent)
    return {n: np.where(bits & (1 << k), np.uint8(255), np.uint8(0)) for k, n in enumerate(names)}


def forward_neighbour_filter(mask: np.ndarray, min_extent: int) -> np.ndarray:
    """Forward neighbour search on a mask or a stack of bit planes (see module docstring).

    mask: (H, W) unsigned integer array; non-zero bits are accepted pixels of their plane.
    min_extent: L, the shortest start-to-end extent (pixels, Chebyshev) a run needs.
    Returns an array like ``mask`` holding only the kept pixels (their original values).
    """
    L = int(min_extent)
    if L <= 0:
        return mask.copy()
    h, w = mask.shape
    # Row-major with L zero columns after each row, a shift by (a, b) is the offset b W + a
    # of one flat buffer: every step runs on contiguous slices (measured 1.6x faster than
    # 2D strided views on tracking windows) and no shift carries a pixel into the next
    # row's start (it lands in the zero columns).
    W = w + L
    buf = np.zeros((h + L + 1) * W, mask.dtype)
    buf[:h * W].reshape(h, W)[:, :w] = mask
    return forward_neighbour_flat(buf, h * W, W, L).reshape(h, W)[:, :w].copy()


def forward_neighbour_flat(buf: np.ndarray, n: int, W: int, L: int) -> np.ndarray:
    """The forward neighbour search (module docstring) on a padded flat buffer, L >= 1:
    buf ((h + L + 1) W,) holds h rows of width W whose last L columns are zero (shifts by
    (a, b) are then the offsets b W + a), n = h W. Returns the (n,) kept pixels.

    Operations that cannot change a pixel are left out: every M[a, b] lies within
    M[0, 0] = the mask, so M[0, 0] & good = good, and the M[a, b] that make up good
    (a == L or b == L) need no "& good"; kept needs no final "& mask" (M[a, b] at s lies
    within the mask at s + (a, b), where it is put)."""
    M: dict[tuple[int, int], np.ndarray] = {}
    good = None
    for a in range(L + 1):
        for b in range(L + 1):
            if a == 0 and b == 0:
                M[0, 0] = buf[:n]
                continue
            if a == 0:
                prev = M[0, b - 1]
            elif b == 0:
                prev = M[a - 1, 0]
            else:
                prev = M[a - 1, b] | M[a, b - 1]
                prev |= M[a - 1, b - 1]
            o = b * W + a
            cur = M[a, b] = np.bitwise_and(buf[o:o + n], prev, out=prev if a and b else None)
            if a == L or b == L:
                if good is None:
                    good = cur.copy()
                else:
                    good |= cur
    kept = np.zeros_like(buf)
    kept[:n] = good
    for (a, b), mm in M.items():
        if a == 0 and b == 0:
            continue
        o = b * W + a
        if a < L and b < L:
            mm &= good  # M[a, b] is not needed again
        kept[o:o + n] |= mm
    return kept[:n]


def skin_mask(hsv: np.ndarray) -> np.ndarray:
    """(H, W) uint8 0/1: skin-like pixels (reddish-orange hue, moderate saturation, lit).

    Markers sit on fingertips, so skin around a blob is evidence that it is a marker.
    """
    h, s, v = hsv[:, :, 0], hsv[:, :, 1], hsv[:, :, 2]
    return (((h <= 25) | (h >= 172)) & (s >= 40) & (s <= 175) & (v >= 50)).astype(np.uint8)


def ring_fraction(mask01: np.ndarray, uv, r: float, inner: float = 1.3, outer: float = 2.6) -> float:
    """Fraction of ``mask01`` pixels in the ring inner*r < d <= outer*r around uv (x, y)."""
    H, W = mask01.shape
    x0, y0 = int(max(0, uv[0] - outer * r)), int(max(0, uv[1] - outer * r))
    x1, y1 = int(min(W, uv[0] + outer * r + 1)), int(min(H, uv[1] + outer * r + 1))
    if x1 <= x0 or y1 <= y0:
        return 0.0
    # Squared distances on an open grid: no (h, w) coordinate arrays, no square roots.
    d2 = (np.arange(x0, x1, dtype=np.float64)[None, :] - uv[0]) ** 2 \
        + (np.arange(y0, y1, dtype=np.float64)[:, None] - uv[1]) ** 2
    ring = (d2 > (inner * r) ** 2) & (d2 <= (outer * r) ** 2)
    return float(mask01[y0:y1, x0:x1][ring].mean()) if ring.any() else 0.0

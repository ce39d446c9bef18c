"""Marker centre from sub-pixel limb points on radial rays, by local colour unmixing.

Why: an HSV mask cuts a marker's blurred edge at a place that depends on the colour behind
it (MJPG blurs chroma over ~2 px, and the background differs per side and per view), so a
mask centroid or a mask-outline circle carries view-dependent x biases of 0.3-0.5 px that
do not cancel in the disparity (1 px of disparity is ~3.7 mm of depth at 45 cm). Raw BGR
values mix linearly at the limb: a pixel straddling the edge is alpha * marker + (1 - alpha)
* background. On a ray crossing the limb, with the marker's colour M taken just inside and
the background's B just outside *on that ray*, alpha(t) = (p(t) - B).(M - B) / |M - B|^2
rises from 0 to 1, and its integral over the window puts the edge where a symmetric blur of
the true step would, whatever B is and whatever the local shading of M (the ball's dark side
is just a darker M). A robust (Tukey) circle fit to the rays' edge points then gives no
weight to rays whose edge is not on the ball's circle: an occluding finger's cut (inside),
a look-alike or a background the mask ran into (outside). The same estimator serves whole
and partly hidden discs.

Measured on blobs recorded from the tracker on eight rendered sessions (rigs, palettes,
dim light, 1280x720), against the ball's projected centre: per-view error median 0.46 ->
0.18 px, whole-disc x_left - x_right error RMS 0.30-0.62 -> 0.12-0.43 px.

All markers of a frame pair are refined in one batch: every numpy/cv2 call serves all of
them, so the cost is that of the data (~10 balls x 48 rays x ~30 samples), not of ~60 calls
per ball.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

N_RAYS = 48
STEP = 0.5            # px between samples along a ray
HALF = 2.5            # px either side of the limb for the local levels: MJPG's chroma blur
SEARCH_IN, SEARCH_OUT = 1.0, 2.0  # px about the mask's edge where the limb is sought
SHIFT = 1             # samples: the window sits this far outward of the steepest step
GAP = 2               # samples: colour step measured over +-1 px (steadier on blocky MJPG)
TUKEY = 1.5           # px: edge points farther than this from the circle get no weight
FULL_CONTRAST = 40.0  # BGR levels |M - B| at which a ray gets full weight
MIN_CONTRAST = 20.0   # BGR levels: below this a ray's edge is not measurable
ROUNDS = 3            # reweighting rounds of the circle fit
MIN_RAYS = 8          # rays with a measurable limb needed for a centre

_ANG = np.arange(N_RAYS) * (2 * np.pi / N_RAYS)
_DX = np.cos(_ANG).astype(np.float32)[None, :, None]  # (1, K, 1)
_DY = np.sin(_ANG).astype(np.float32)[None, :, None]
_A = np.stack([np.ones(N_RAYS), np.cos(_ANG), np.sin(_ANG)], 1)  # (K, 3): te = r + a c + b s
_HM = int(round(HALF / STEP))
_NW = 2 * _HM + 1                       # samples in a limb window
_RIDGE = 1e-9 * np.eye(3)
_STEPS = STEP * np.arange(1024, dtype=np.float32)
# Rays run from the outside in, so the first mask sample is the mask's outer edge. The
# steepest colour step is sought from SEARCH_OUT outside it to SEARCH_IN inside.
_SOFF = np.arange(-int(round(SEARCH_OUT / STEP)), int(round(SEARCH_IN / STEP)) + 1) - GAP
# Samples taken about the mask's edge (offsets from it along the ray): all that the step
# search and the limb windows read.
_Q0 = -int(_SOFF.min()) - (GAP - _HM - SHIFT)  # samples before the edge
_Q = np.arange(-_Q0, max(int(_SOFF.max()) + 2 * GAP, int(_SOFF.max()) + GAP - _HM - SHIFT + _NW - 1) + 1)
_P = _SOFF + _Q0  # the step search's positions in the samples taken

Item = tuple[tuple[int, int, int, int], np.ndarray, tuple[int, int], tuple[float, float]]


def limb_centres(bgr: np.ndarray, items: list[Item]) -> list[tuple[float, float, float] | None]:
    """Sub-pixel centre and radius of marker balls' discs in one image.

    bgr: (H, W, 3) uint8 image holding every marker (e.g. the tile of all search windows).
    items: per marker (box, blob, blob_off, start): box (x0, y0, x1, y1) px, end exclusive,
        the part of ``bgr`` the rays may sample (its border is replicated beyond it; a margin
        of >= 0.6 r + 3 px round the ball is best); blob (bh, bw) uint8, non-zero on the
        marker's mask pixels (one connected blob), corner at blob_off (x, y) px; start (x, y)
        px, a first centre within ~0.3 r of the ball's (the centroid of a whole disc, the
        circle-fit centre of a partly hidden one). All in ``bgr``'s pixels, pixel centres at
        integers (as ``cv2.moments`` gives).
    Returns per item (x, y, r) px, or None: fewer than 8 rays with a measurable limb, too
    few of them on one circle, or a circle unlike the blob.
    """
    out: list[tuple[float, float, float] | None] = [None] * len(items)
    idx, areas = [], []
    for i, (_, blob, _, _) in enumerate(items):
        a = cv2.countNonZero(blob)
        if a >= 20:
            idx.append(i)
            areas.append(a)
    N = len(idx)
    if N == 0:
        return out
    H, W = bgr.shape[:2]
    mask = np.zeros((H, W), np.uint8)  # the blobs alone: a neighbour's pixels are not limb
    lim = np.empty((N, 6), np.float32)  # x0, y0, x1 - 1, y1 - 1, start x, start y
    for n, i in enumerate(idx):
        (x0, y0, x1, y1), blob, (ox, oy), (sx, sy) = items[i]
        bh, bw = blob.shape
        mask[oy:oy + bh, ox:ox + bw] |= blob
        lim[n] = (x0, y0, x1 - 1, y1 - 1, sx, sy)
    r0 = np.sqrt(np.array(areas, np.float32) / np.float32(math.pi))
    # Samples per ray, from 1.6 r0 + 3 in: to 0.55 r0, and at least the 10 px that the
    # search about the mask's edge reads (small, far markers: rays run on past the start).
    Ji = np.ceil(np.maximum(1.05 * r0 + 3.0, 10.0) / STEP).astype(int)
    J = int(Ji.max())
    if J > len(_STEPS) or J < _NW + 2 * GAP + 4:
        return out
    T = (1.6 * r0 + 3.0)[:, None] - _STEPS[:J]  # (N, J) distances from the start, outside in
    # Sample points, held inside each marker's box (beyond it: other windows, or nothing).
    mx = lim[:, 4, None, None] + _DX * T[:, None]  # (N, K, J)
    my = lim[:, 5, None, None] + _DY * T[:, None]
    np.minimum(np.maximum(mx, lim[:, 0, None, None], out=mx), lim[:, 2, None, None], out=mx)
    np.minimum(np.maximum(my, lim[:, 1, None, None], out=my), lim[:, 3, None, None], out=my)
    R = N * N_RAYS
    mx, my = mx.reshape(R, J), my.reshape(R, J)
    # The mask first: its outer edge on each ray bounds where the limb is sought, so the
    # colours are sampled only from 10 samples outside it to 6 inside (17 of ~30).
    inside = cv2.remap(mask, mx, my, cv2.INTER_NEAREST) > 127
    rows = np.arange(R)
    jc = np.argmax(inside, axis=1)  # the mask's outer edge on each ray
    ok = inside[rows, jc]
    at = np.minimum(np.maximum(jc[:, None] + _Q, 0), J - 1) + (rows * J)[:, None]  # (R, NQ)
    S = cv2.remap(bgr, mx.ravel()[at], my.ravel()[at], cv2.INTER_LINEAR)  # (R, NQ, 3) uint8
    # |colour step| over +-GAP samples centred at sample jc + SOFF + GAP
    p0, p1 = int(_P[0]), int(_P[-1]) + 1  # the search positions are consecutive
    dv = S[:, p0 + 2 * GAP:p1 + 2 * GAP].astype(np.int32) - S[:, p0:p1]  # (R, NS, 3)
    ks = np.argmax(np.einsum("ijk,ijk->ij", dv, dv), axis=1)
    ia = _P[ks] + (GAP - _HM - SHIFT)  # outer end of each ray's limb window, in S
    ja = jc + (ia - _Q0)  # the same on the ray
    ok &= (ja >= 0) & (ja + _NW <= np.repeat(Ji, N_RAYS))
    B = S[rows, ia].astype(np.float32)  # the window's outer end: background
    d = S[rows, ia + (_NW - 1)] - B  # its inner end, the marker: M - B
    dd = np.einsum("ij,ij->i", d, d)
    ok &= dd > MIN_CONTRAST ** 2
    # The window's sum per channel from the samples' integral image (rows are rays: a
    # row's running sum is the difference of two integral rows), no window gathered.
    I = cv2.integral(S)  # (R + 1, NQ + 1, 3) int32
    Ws = ((I[rows + 1, ia + _NW] - I[rows, ia + _NW]) - (I[rows + 1, ia] - I[rows, ia])).astype(np.float32)
    # sum of alpha over the window = (sum(p) - NW B).(M - B) / |M - B|^2; alpha's trapezoid
    # integral (0 and 1 at the ends) is how far inside the window's inner end the edge lies.
    sa = np.einsum("ij,ij->i", Ws - _NW * B, d) / np.maximum(dd, 1e-6)
    ja = np.minimum(np.maximum(ja + (_NW - 1), 0), J - 1)  # the window's inner end
    te = T.ravel()[ja + (rows // N_RAYS) * J] + STEP * (sa - 0.5)
    te = te.reshape(N, N_RAYS)  # limb distance from the start on each ray, px
    ok = ok.reshape(N, N_RAYS)
    n_ok = np.count_nonzero(ok, axis=1)
    # Fit te = r + a cos + b sin (a circle centred (a, b) from the start, to first order: the
    # neglected term is mostly a cos 2 theta ripple, which moves r, not the centre) by least
    # squares reweighted with Tukey's biweight; rays weighted up to FULL_CONTRAST.
    X = np.empty((N, N_RAYS, 4))
    X[:, :, :3] = _A
    X[:, :, 3] = te
    Xw = X.transpose(0, 2, 1) * (np.minimum(dd.reshape(N, N_RAYS), FULL_CONTRAST ** 2) * ok)[:, None]
    med = np.sort(np.where(ok, te, np.inf), axis=1)[np.arange(N), np.minimum(n_ok // 2, N_RAYS - 1)]
    res = te - med[:, None]
    t2 = TUKEY * TUKEY
    for _ in range(ROUNDS):
        tk = np.square(np.maximum(t2 - np.square(res), 0.0))
        Mm = np.matmul(Xw * tk[:, None], X)  # (N, 4, 4) weighted moments
        # The ridge keeps a degenerate item (no weight left) from failing the whole batch;
        # such an item has too few rays on its circle and is refused below.
        sol = np.linalg.solve(Mm[:, :3, :3] + _RIDGE, Mm[:, :3, 3:])[:, :, 0]  # (N, 3): r, a, b
        res = te - sol.dot(_A.T)
    r = sol[:, 0]
    good = np.isfinite(r) & (n_ok >= MIN_RAYS) & (r > 1.0)
    good &= np.count_nonzero((np.abs(res) < 0.6 * TUKEY) & ok, axis=1) >= 6
    # a circle much larger than a whole blob: not this marker's limb
    good &= ~((r > 1.5 * r0 + 2) & (np.array(areas) > 0.8 * math.pi * r * r))
    for n in np.flatnonzero(good).tolist():
        rr, a, b = sol[n].tolist()
        out[idx[n]] = (float(lim[n, 4]) + a, float(lim[n, 5]) + b, rr)
    return out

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

All markers of a frame pair are refined in one batch, in three calls: a compiled loop
(:mod:`handrecon.core.jit`) walks each ray to the mask's edge and lays out the samples about it;
one ``cv2.remap`` reads their colours (its SIMD bilinear is ~4x faster than a compiled
scalar loop: OpenCV 5's INTER_LINEAR is float32 with fused multiply-adds, not 4.x's 5-bit
fixed-point tables, and a kernel matching it to the bit took ~10 ns a point against
remap's ~2.5); a second compiled loop finds each ray's limb and fits each circle. As numpy
calls the same work cost ~60 of them with their overheads (~0.4 ms a pair); now ~0.10 ms.
The walk skips the samples that cannot meet the blob (before the rectangle its nearest
lookups can land on), and every step keeps the float32 arithmetic and the rounding of the
numpy and OpenCV calls it replaced: centres agree with them to 1e-13 px.
"""

from __future__ import annotations

import cv2
import numpy as np

from handrecon.core.jit import kernel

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
MIN_BLOB_PX = 20      # a blob smaller has too short a limb to fit

_ANG = np.arange(N_RAYS) * (2 * np.pi / N_RAYS)
_DX = np.cos(_ANG).astype(np.float32)  # (K,) ray directions
_DY = np.sin(_ANG).astype(np.float32)
_COS, _SIN = np.cos(_ANG), np.sin(_ANG)  # float64, for the fit: te = r + a cos + b sin
_HM = int(round(HALF / STEP))
_NW = 2 * _HM + 1                       # samples in a limb window
_STEPS = STEP * np.arange(1024, dtype=np.float32)
# Rays run from the outside in, so the first mask sample is the mask's outer edge. The
# steepest colour step is sought from SEARCH_OUT outside it to SEARCH_IN inside.
_SOFF = np.arange(-int(round(SEARCH_OUT / STEP)), int(round(SEARCH_IN / STEP)) + 1) - GAP
# Samples taken about the mask's edge (offsets from it along the ray): all that the step
# search and the limb windows read.
_Q0 = -int(_SOFF.min()) - (GAP - _HM - SHIFT)  # samples before the edge
_Q = np.arange(-_Q0, max(int(_SOFF.max()) + 2 * GAP, int(_SOFF.max()) + GAP - _HM - SHIFT + _NW - 1) + 1)
_NQ = len(_Q)
_P = _SOFF + _Q0  # the step search's positions in the samples taken
_P0, _NS = int(_P[0]), len(_P)
assert np.all(np.diff(_P) == 1)  # consecutive positions
assert _Q0 <= _NW - 1  # a window's inner end is never before the ray's start
assert _P0 + _NS - 1 + 2 * GAP < _NQ and _P0 + GAP - _HM - SHIFT >= 0  # all read from the samples
_T2 = TUKEY * TUKEY
_W_MAX = np.float32(FULL_CONTRAST ** 2)
_DD_MIN = np.float32(MIN_CONTRAST ** 2)
_FIT_BAND = 0.6 * TUKEY  # px: a ray this close to the circle counts as on it
_MAX_MAP = 32766  # cv2.remap's limit on a map's rows and columns (SHRT_MAX)


@kernel
def _ray_point(dx, dy, t, lim, n):
    """A ray's sample point, held inside the item's box: float32 as the start and box."""
    x = min(max(np.float32(dx * t) + lim[n, 4], lim[n, 0]), lim[n, 2])
    y = min(max(np.float32(dy * t) + lim[n, 5], lim[n, 1]), lim[n, 3])
    return x, y


@kernel
def _ray_lengths(it):
    """Per item of ``it`` (see :func:`_limb_samples`): the box and start as float32 (N, 6),
    the blob's radius r0 (N,) float32 px from its area, the rays' first sample c0 = 1.6 r0
    + 3 px from the start, and the samples Ji its rays run, to 0.55 r0 inside and at least
    the 10 px that the search about the mask's edge reads (small, far markers: rays run on
    past the start). All float32, as the rays are cast."""
    N = it.shape[0]
    lim = np.empty((N, 6), np.float32)
    r0 = np.empty(N, np.float32)
    c0 = np.empty(N, np.float32)
    Ji = np.empty(N, np.int64)
    for n in range(N):
        for c in range(6):
            lim[n, c] = np.float32(it[n, c])
        r0[n] = np.sqrt(np.float32(it[n, 6]) / np.float32(np.pi))
        c0[n] = np.float32(1.6) * r0[n] + np.float32(3.0)
        Ji[n] = int(np.ceil(max(np.float32(1.05) * r0[n] + np.float32(3.0), np.float32(10.0)) / np.float32(STEP)))
    return lim, r0, c0, Ji


@kernel
def _last_inside(sx, sy, dx, dy, x0, y0, x1, y1):
    """The largest t with (sx, sy) + t (dx, dy) in the box [x0, x1] x [y0, y1] px (-inf if
    the line misses it; no bound on an axis the ray runs along)."""
    lo, hi = -np.inf, np.inf
    for s, d, a, b in ((sx, dx, x0, x1), (sy, dy, y0, y1)):
        if d == 0.0:
            if s < a or s > b:
                return -np.inf
            continue
        ta, tb = (a - s) / d, (b - s) / d
        lo, hi = max(lo, min(ta, tb)), min(hi, max(ta, tb))
    return hi if hi >= lo else -np.inf


@kernel
def _limb_samples(mask, it):
    """Where each ray's colours are read: N items x K rays, ray r = n K + k.

    mask (H, W) uint8, the blobs; it (N, 11) float64 per item: its box x0, y0, x1 - 1,
    y1 - 1 and start x, y px, its blob's area px, and x0, y0, x1, y1 px bounding every
    mask pixel of its box (NaN: not known). Returns jc (R,) int64: the sample where the
    ray, outside in, first meets the mask (-1: never); x, y (R NQ,) float32 px: the NQ
    sample points about it, ray-major; and :func:`_ray_lengths`' c0, Ji, r0 and the most
    samples a ray runs, J (0: rays too long for the table of steps, none cast).
    """
    N = it.shape[0]
    R = N * N_RAYS
    jc = np.full(R, -1, np.int64)
    xs = np.zeros(R * _NQ, np.float32)
    ys = np.zeros(R * _NQ, np.float32)
    lim, r0, c0, Ji = _ray_lengths(it)
    J = 0
    for n in range(N):
        J = max(J, Ji[n])
    if J > len(_STEPS):
        return jc, xs, ys, c0, Ji, r0, 0
    bb = it[:, 7:]
    for n in range(N):
        sx, sy = np.float64(lim[n, 4]), np.float64(lim[n, 5])
        for k in range(N_RAYS):
            r = n * N_RAYS + k
            dx, dy = _DX[k], _DY[k]
            # Most of a ray's first samples lie outside the blob: where the ray has not yet
            # left the box (the point is not held on its edge) and not yet reached the
            # rectangle of pixels the blob's nearest lookups could land on, there is no
            # mask pixel to find (margins of 0.01 px keep float32 rounding on the safe side).
            t_skip, t_from = np.inf, np.inf
            if bb[n, 0] == bb[n, 0]:
                t_from = _last_inside(sx, sy, dx, dy, lim[n, 0], lim[n, 1], lim[n, 2], lim[n, 3]) - 0.01
                t_skip = _last_inside(sx, sy, dx, dy, bb[n, 0] - 0.5, bb[n, 1] - 0.5,
                                      bb[n, 2] + 0.5, bb[n, 3] + 0.5) + 0.01
            for j in range(J):
                t = c0[n] - _STEPS[j]
                if t_skip < t <= t_from:
                    continue
                x, y = _ray_point(dx, dy, t, lim, n)
                if mask[int(np.rint(y)), int(np.rint(x))] > 127:  # cv2's nearest: half to even
                    jc[r] = j
                    break
            if jc[r] < 0:
                continue
            # (jc[r] and the item's values in locals, and STEP j for the table's _STEPS[j],
            # the same float32: a loop the compiler can vectorize)
            jr, c0n, base = jc[r], c0[n], r * _NQ
            for q in range(_NQ):
                j = min(max(jr + _Q[q], 0), J - 1)
                xs[base + q], ys[base + q] = _ray_point(dx, dy, c0n - np.float32(j) * np.float32(STEP), lim, n)
    return jc, xs, ys, c0, Ji, r0, J


@kernel
def _fit_limbs(S, jc, it, c0, Ji, r0, J):
    """The limb point on each ray and the circle fit of each item (see :func:`limb_centres`).

    S (R NQ, 4) uint8, C-contiguous: the colours (BGR, and a channel not used) at
    :func:`_limb_samples`' points; jc, c0, Ji, r0, J: what it returned; it (N, 11) its items. Returns (N, 3)
    float64: the centre x, y and radius px of each item's circle, NaN where refused (fewer
    than MIN_RAYS rays with a measurable limb, under 6 of them on the circle, or a circle
    much larger than a whole blob: not this marker's limb).
    """
    N = c0.shape[0]
    K = N_RAYS
    out = np.full((N, 3), np.nan)
    te = np.empty(K)
    wt = np.empty(K)
    tb = np.empty(K)  # the measured te, sorted
    ok = np.zeros(K, np.bool_)
    Sf = S.reshape(-1)  # flat, indexed unsigned: no negative-index checks
    for n in range(N):
        for k in range(K):
            r = n * K + k
            ok[k] = False
            te[k] = 0.0
            wt[k] = 0.0
            if jc[r] < 0:
                continue
            s0 = r * _NQ
            # The first steepest colour step over +-GAP samples, outer positions first.
            best, bi = -1, 0
            for i in range(_NS):
                p = np.uint64(4 * (s0 + _P0 + i))
                v = 0
                for c in range(3):
                    e = np.int64(Sf[p + np.uint64(8 * GAP + c)]) - np.int64(Sf[p + np.uint64(c)])
                    v += e * e
                if v > best:
                    best, bi = v, i
            ia = _P0 + bi + GAP - _HM - SHIFT  # the limb window's outer end, in the samples
            ja = jc[r] + ia - _Q0  # the same on the ray
            if ja < 0 or ja > Ji[n] - _NW:
                continue
            # Its outer end is the background B, its inner end the marker M; the sum of
            # alpha over it = (sum(p) - NW B).(M - B) / |M - B|^2, and alpha's trapezoid
            # integral (0 and 1 at the ends) is how far inside the inner end the edge lies.
            dd = 0
            num = 0
            for c in range(3):
                pa = np.uint64(4 * (s0 + ia) + c)
                B = np.int64(Sf[pa])
                d = np.int64(Sf[pa + np.uint64(4 * (_NW - 1))]) - B
                tot = 0
                for q in range(_NW):
                    tot += np.int64(Sf[pa + np.uint64(4 * q)])
                dd += d * d
                num += (tot - _NW * B) * d
            if not dd > _DD_MIN:
                continue
            sa = np.float32(num) / np.float32(dd)
            jin = min(ja + _NW - 1, J - 1)
            te[k] = np.float64((c0[n] - _STEPS[jin]) + np.float32(STEP) * (sa - np.float32(0.5)))
            wt[k] = np.float64(min(dd, _W_MAX))
            ok[k] = True
        m = 0
        for k in range(K):
            m += ok[k]
        if m < MIN_RAYS:
            continue
        # Fit te = r + a cos + b sin (a circle centred (a, b) from the start, to first
        # order: the neglected term is mostly a cos 2 theta ripple, which moves r, not the
        # centre) by least squares reweighted with Tukey's biweight, from the median.
        # (by insertion into a kept buffer: np.sort of te[ok] allocated twice per item, and
        # took longer than the fit's three rounds)
        i = 0
        for k in range(K):
            if ok[k]:
                tk, j = te[k], i
                while j > 0 and tb[j - 1] > tk:
                    tb[j] = tb[j - 1]
                    j -= 1
                tb[j] = tk
                i += 1
        r, a, b = tb[m // 2], 0.0, 0.0
        for _ in range(ROUNDS):
            s0 = s1 = s2 = s11 = s12 = s22 = y0 = y1 = y2 = 0.0
            for k in range(K):
                if not ok[k]:
                    continue
                res = te[k] - (r + a * _COS[k] + b * _SIN[k])
                u = _T2 - res * res
                if u <= 0.0:
                    continue
                w = wt[k] * u * u
                c, s = _COS[k], _SIN[k]
                s0 += w
                s1 += w * c
                s2 += w * s
                s11 += w * c * c
                s12 += w * c * s
                s22 += w * s * s
                y0 += w * te[k]
                y1 += w * te[k] * c
                y2 += w * te[k] * s
            # The normal equations by the adjugate; the ridge keeps an item with no weight
            # left off a zero determinant (it is refused for its rays).
            s0 += 1e-9
            s11 += 1e-9
            s22 += 1e-9
            A00, A01, A02 = s11 * s22 - s12 * s12, s2 * s12 - s1 * s22, s1 * s12 - s2 * s11
            A11, A12, A22 = s0 * s22 - s2 * s2, s1 * s2 - s0 * s12, s0 * s11 - s1 * s1
            det = s0 * A00 + s1 * A01 + s2 * A02
            r = (A00 * y0 + A01 * y1 + A02 * y2) / det
            a = (A01 * y0 + A11 * y1 + A12 * y2) / det
            b = (A02 * y0 + A12 * y1 + A22 * y2) / det
        f = 0
        for k in range(K):
            if ok[k] and abs(te[k] - (r + a * _COS[k] + b * _SIN[k])) < _FIT_BAND:
                f += 1
        if not (np.isfinite(r) and r > 1.0 and f >= 6):
            continue
        if r > np.float32(1.5) * r0[n] + np.float32(2.0) and it[n, 6] > 0.8 * np.pi * r * r:
            continue
        # float32 starts, as the rays were cast from
        out[n, 0] = np.float64(np.float32(it[n, 4])) + a
        out[n, 1] = np.float64(np.float32(it[n, 5])) + b
        out[n, 2] = r
    return out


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
    H, W = bgr.shape[:2]
    mask = np.zeros((H, W), np.uint8)  # the blobs alone: a neighbour's pixels are not limb
    idx, rows, cols = [], [], []
    for i, ((x0, y0, x1, y1), blob, (ox, oy), (sx, sy)) in enumerate(items):
        a = cv2.countNonZero(blob)
        if a >= MIN_BLOB_PX:
            idx.append(i)
            bh, bw = blob.shape
            rows.append((x0, y0, x1 - 1, y1 - 1, sx, sy, a, ox, oy, ox + bw - 1, oy + bh - 1))
            cols.append((ox, ox + bw, oy, blob))
    if not idx:
        return out
    # Blobs in columns of their own (each in its window of a tile) are copied in, which is
    # twice as fast as or-ing them in; blobs that may overlap are or-ed. Where the blobs
    # have columns of their own, an item's box holds only its blob, whose array bounds the
    # mask there; elsewhere no bound is known.
    cols.sort(key=lambda c: c[0])
    alone = all(a[1] <= b[0] for a, b in zip(cols, cols[1:]))
    for ox, ox1, oy, blob in cols:
        if alone:
            mask[oy:oy + blob.shape[0], ox:ox1] = blob
        else:
            mask[oy:oy + blob.shape[0], ox:ox1] |= blob
    it = np.array(rows, np.float64)
    if not alone:
        it[:, 7:] = np.nan
    for n, (cx, cy, r) in enumerate(limb_fit(bgr, mask, it).tolist()):
        if r == r:
            out[idx[n]] = (cx, cy, r)
    return out


def limb_fit(bgr: np.ndarray, mask: np.ndarray, it: np.ndarray) -> np.ndarray:
    """:func:`limb_centres` on its arrays, for a caller that has them: bgr (H, W, 3) uint8;
    mask (H, W) uint8, non-zero on the blobs (within an item's box, its blob's pixels only);
    it (N, 11) float64 per item: its box x0, y0, x1 - 1, y1 - 1 and start x, y px, its
    blob's area px (>= 20), and x0, y0, x1, y1 px bounding every mask pixel of its box
    (NaN: not known). Returns (N, 3) float64: centre x, y and radius px, NaN where refused."""
    jc, x, y, c0, Ji, r0, J = _limb_samples(mask, it)
    if J == 0:
        return np.full((len(it), 3), np.nan)
    # The colours by OpenCV's remap (SIMD, several times faster than a compiled loop at
    # this): BGRA, whose remap is twice as fast as BGR's; maps as one long row where they fit.
    bgra = cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)
    if x.size <= _MAX_MAP:
        S = cv2.remap(bgra, x.reshape(1, -1), y.reshape(1, -1), cv2.INTER_LINEAR)
    else:
        S = cv2.remap(bgra, x.reshape(-1, _NQ), y.reshape(-1, _NQ), cv2.INTER_LINEAR)
    return _fit_limbs(S.reshape(-1, 4), jc, it, c0, Ji, r0, J)

"""A lost marker's search region scanned by compiled loops: its colour gate, the mask's
opening or dilation, and the blobs' labelling, each as OpenCV gives them, in one call.

Why: a search region's coarse gate and each of its colour patches were half a dozen
OpenCV calls (cvtColor, the gate, dilate or morphologyEx, connectedComponentsWithStats),
each paying ~5-60 us of fixed cost on masks of a few thousand pixels. The same steps as
plain loops cost their pixels. Every step gives OpenCV's exact output (tests compare
them): the HSV conversion is OpenCV's integer one (8-bit, hue 0-180, its rounded
reciprocal tables), the morphology treats pixels beyond the mask as OpenCV's default
border does (not there), and blobs are numbered as OpenCV's block-based labelling
(BBDT, :func:`handrecon.markers.segment.blob_stats`) numbers them: by the first 2 x 2
block of the labelled box, in raster order of blocks, that holds a pixel of theirs.
"""

from __future__ import annotations

import cv2
import numpy as np

from handrecon.core.jit import kernel

_HSV_SHIFT = 12


def _hsv_tables() -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's 8-bit BGR -> HSV reciprocals: (256,) int64 saturation and (256,) int64
    hue (range 180) tables, rounded to nearest as its saturate_cast does."""
    i = np.arange(1, 256, dtype=np.float64)
    sdiv, hdiv = np.zeros(256, np.int64), np.zeros(256, np.int64)
    sdiv[1:] = np.rint((255 << _HSV_SHIFT) / i)
    hdiv[1:] = np.rint((180 << _HSV_SHIFT) / (6.0 * i))
    return sdiv, hdiv


SDIV, HDIV = _hsv_tables()


@kernel
def hsv_pixel(b, g, r, sdiv, hdiv):  # pragma: no cover (compiled)
    """(h, s, v) of one 8-bit BGR pixel exactly as cv2.COLOR_BGR2HSV gives it."""
    b, g, r = np.int64(b), np.int64(g), np.int64(r)
    v = max(b, g, r)
    diff = v - min(b, g, r)
    s = (diff * sdiv[v] + (1 << (_HSV_SHIFT - 1))) >> _HSV_SHIFT
    if v == r:
        h = g - b
    elif v == g:
        h = b - r + 2 * diff
    else:
        h = r - g + 4 * diff
    h = (h * hdiv[diff] + (1 << (_HSV_SHIFT - 1))) >> _HSV_SHIFT
    if h < 0:
        h += 180
    return h, s, v


@kernel
def hsv_image(bgr, sdiv, hdiv):  # pragma: no cover (compiled)
    """(H, W, 3) uint8 HSV of an (H, W, 3) uint8 BGR image (cv2.COLOR_BGR2HSV's output;
    for the test that holds the conversion to it)."""
    h_, w_ = bgr.shape[:2]
    out = np.empty((h_, w_, 3), np.uint8)
    for y in range(h_):
        for x in range(w_):
            h, s, v = hsv_pixel(bgr[y, x, 0], bgr[y, x, 1], bgr[y, x, 2], sdiv, hdiv)
            out[y, x, 0], out[y, x, 1], out[y, x, 2] = h, s, v
    return out


@kernel
def _gate(bgr, x0, y0, h, w, step, lut, bit, sdiv, hdiv):  # pragma: no cover (compiled)
    """(h, w) uint8 0/1: pixel (y0 + step i, x0 + step j) of the raw BGR image passes
    marker ``bit``'s gate (the LUT of :func:`segment.channel_luts`, (256, 3)): its value,
    saturation and hue, each as cv2.COLOR_BGR2HSV gives it (:func:`hsv_pixel`), tested in
    that order (most pixels fail on the cheap first two)."""
    m = np.zeros((h, w), np.uint8)
    b8 = np.uint8(1 << bit)
    half = 1 << (_HSV_SHIFT - 1)
    for i in range(h):
        y = y0 + step * i
        for j in range(w):
            x = x0 + step * j
            b, g, r = np.int64(bgr[y, x, 0]), np.int64(bgr[y, x, 1]), np.int64(bgr[y, x, 2])
            v = max(b, g, r)
            if not lut[v, 2] & b8:
                continue
            diff = v - min(b, g, r)
            if not lut[(diff * sdiv[v] + half) >> _HSV_SHIFT, 1] & b8:
                continue
            if v == r:
                hh = g - b
            elif v == g:
                hh = b - r + 2 * diff
            else:
                hh = r - g + 4 * diff
            hh = (hh * hdiv[diff] + half) >> _HSV_SHIFT
            if hh < 0:
                hh += 180
            if lut[hh, 0] & b8:
                m[i, j] = 1
    return m


@kernel
def _rows(m, k, erode):  # pragma: no cover (compiled)
    """Each row of a 0/1 mask eroded (AND; beyond the row: set) or dilated (OR; beyond
    the row: unset) over columns -k..k."""
    h, w = m.shape
    out = m.copy()
    for y in range(h):
        o, r = out[y], m[y]
        for dx in range(-k, k + 1):
            if dx == 0:
                continue
            lo, hi = max(0, -dx), min(w, w - dx)
            if erode:
                for x in range(lo, hi):
                    o[x] &= r[x + dx]
            else:
                for x in range(lo, hi):
                    o[x] |= r[x + dx]
    return out


@kernel
def _morph(m, half, erode):  # pragma: no cover (compiled)
    """Erosion or dilation of a 0/1 mask by the symmetric structuring element whose row
    dy (-r..r, r = len(half) // 2) spans columns -half[dy + r]..half[dy + r]. Pixels
    beyond the mask are not there, as with OpenCV's default border: set for an erosion,
    unset for a dilation."""
    h, w = m.shape
    r = len(half) // 2
    kmax = 0
    for i in range(len(half)):
        kmax = max(kmax, half[i])
    rows = np.empty((kmax + 1, h, w), np.uint8)  # per half-width, the rows' result
    done = np.zeros(kmax + 1, np.bool_)
    for i in range(len(half)):
        k = half[i]
        if not done[k]:
            rows[k] = _rows(m, k, erode)
            done[k] = True
    out = np.empty((h, w), np.uint8)
    for y in range(h):
        o = out[y]
        o[:] = 1 if erode else 0
        for dy in range(-r, r + 1):
            yy = y + dy
            if yy < 0 or yy >= h:
                continue
            src = rows[half[dy + r], yy]
            if erode:
                for x in range(w):
                    o[x] &= src[x]
            else:
                for x in range(w):
                    o[x] |= src[x]
    return out


@kernel
def _find(parent, i):  # pragma: no cover (compiled)
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@kernel
def label_box(m, box_blocks):  # pragma: no cover (compiled)
    """8-connected blobs of a 0/1 (or 0/255) mask, labelled on the mask's bounding box:
    (n with the background, (h, w) int32 labels over the box, (n, 5) int32 stats x, y,
    w, h, area px and (n, 2) float64 centroids, both in the box's pixels, the box (x, y,
    w, h) in the mask's). Row 0: the background (zero: its stats are not kept). Blobs
    are numbered as OpenCV's BBDT labelling numbers them when it labels the box
    (``box_blocks``) or the whole mask (its 2 x 2 blocks start at the mask's corner)."""
    H, W = m.shape
    bx0, by0, bx1, by1 = W, H, -1, -1
    for y in range(H):
        for x in range(W):
            if m[y, x]:
                bx0, bx1 = min(bx0, x), max(bx1, x)
                by0, by1 = min(by0, y), max(by1, y)
    if bx1 < 0:
        return (1, np.zeros((0, 0), np.int32), np.zeros((1, 5), np.int32), np.zeros((1, 2), np.float64),
                (0, 0, 0, 0))
    w, h = bx1 - bx0 + 1, by1 - by0 + 1
    prov = np.zeros((h, w), np.int64)
    parent = np.zeros(h * w + 1, np.int64)
    nl = 0
    for y in range(h):
        for x in range(w):
            if m[by0 + y, bx0 + x] == 0:
                continue
            lab = 0
            for dy, dx in ((-1, -1), (-1, 0), (-1, 1), (0, -1)):
                yy, xx = y + dy, x + dx
                if yy < 0 or xx < 0 or xx >= w:
                    continue
                q = prov[yy, xx]
                if q == 0:
                    continue
                if lab == 0:
                    lab = _find(parent, q)
                else:
                    a, b = _find(parent, lab), _find(parent, q)
                    if a < b:
                        parent[b] = a
                        lab = a
                    elif b < a:
                        parent[a] = b
                        lab = b
            if lab == 0:
                nl += 1
                parent[nl] = nl
                lab = nl
            prov[y, x] = lab
    # Each blob's first 2 x 2 block in raster order of blocks: OpenCV's numbering.
    ox, oy = (0, 0) if box_blocks else (bx0 % 2, by0 % 2)
    nbx = (w + 3) // 2
    first = np.full(nl + 1, (h + 3) * nbx, np.int64)
    for y in range(h):
        for x in range(w):
            q = prov[y, x]
            if q:
                root = _find(parent, q)
                key = ((y + oy) // 2) * nbx + (x + ox) // 2
                if key < first[root]:
                    first[root] = key
    roots = np.empty(nl, np.int64)
    keys = np.empty(nl, np.int64)
    n = 0
    for i in range(1, nl + 1):
        if parent[i] == i:
            roots[n], keys[n] = i, first[i]
            n += 1
    order = np.argsort(keys[:n], kind="mergesort")
    final = np.zeros(nl + 1, np.int64)
    for k in range(n):
        final[roots[order[k]]] = k + 1
    labels = np.zeros((h, w), np.int32)
    st = np.zeros((n + 1, 5), np.int64)
    sx = np.zeros(n + 1, np.int64)
    sy = np.zeros(n + 1, np.int64)
    for k in range(1, n + 1):
        st[k, 0], st[k, 1] = w, h
    for y in range(h):
        for x in range(w):
            q = prov[y, x]
            if q == 0:
                continue
            k = final[_find(parent, q)]
            labels[y, x] = k
            st[k, 0] = min(st[k, 0], x)
            st[k, 1] = min(st[k, 1], y)
            st[k, 2] = max(st[k, 2], x)
            st[k, 3] = max(st[k, 3], y)
            st[k, 4] += 1
            sx[k] += x
            sy[k] += y
    stats = np.zeros((n + 1, 5), np.int32)
    cents = np.zeros((n + 1, 2), np.float64)
    for k in range(1, n + 1):
        a = st[k, 4]
        stats[k, 0], stats[k, 1] = st[k, 0], st[k, 1]
        stats[k, 2], stats[k, 3] = st[k, 2] - st[k, 0] + 1, st[k, 3] - st[k, 1] + 1
        stats[k, 4] = a
        cents[k, 0] = sx[k] / a
        cents[k, 1] = sy[k] / a
    return n + 1, labels, stats, cents, (bx0, by0, w, h)


@kernel
def coarse_patches(bgr, x0, y0, w, h, step, lut, bit, cross, sdiv, hdiv):  # pragma: no cover (compiled)
    """The coarse pass of a region search: marker ``bit``'s gate on every ``step``-th
    pixel of the region (x0, y0, w, h) of the raw BGR image, dilated by ``cross`` (the
    3 x 3 ellipse's row half-widths), labelled. Returns (n, (n, 5) stats x, y, w, h,
    area) in the sampled grid's pixels, as OpenCV gives them for the whole grid."""
    m = _morph(_gate(bgr, x0, y0, -(-h // step), -(-w // step), step, lut, bit, sdiv, hdiv), cross, False)
    n, _, stats, _, (bx, by, _, _) = label_box(m, False)
    for k in range(1, n):
        stats[k, 0] += bx
        stats[k, 1] += by
    return n, stats


@kernel
def opened_patch(bgr, x0, y0, w, h, lut, bit, half, sdiv, hdiv):  # pragma: no cover (compiled)
    """A patch of a region search at full resolution: marker ``bit``'s gate on the region
    (x0, y0, w, h) of the raw BGR image, opened (erosion, dilation) by the ellipse of
    row half-widths ``half``, labelled on its bounding box (:func:`label_box`)."""
    g = _gate(bgr, x0, y0, h, w, 1, lut, bit, sdiv, hdiv)
    return label_box(_morph(_morph(g, half, True), half, False), True)


def row_halves(se: np.ndarray) -> np.ndarray:
    """(k,) int64: per row of a symmetric, row-convex structuring element (an ellipse of
    cv2.getStructuringElement) its half-width, columns -half..half of the centre."""
    c = se.shape[1] // 2
    out = np.empty(se.shape[0], np.int64)
    for i, row in enumerate(se):
        on = np.flatnonzero(row)
        if len(on) == 0 or on[0] != c - (on[-1] - c) or len(on) != on[-1] - on[0] + 1:
            raise ValueError("the structuring element must be symmetric with no gaps in a row")
        out[i] = on[-1] - c
    return out


def warm_up() -> None:
    """Compile, or load from the cache, the scan's kernels with the types the search passes."""
    bgr = np.zeros((8, 8, 3), np.uint8)
    lut = np.zeros((256, 3), np.uint8)
    half = row_halves(cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)))
    coarse_patches(bgr, 0, 0, 8, 8, 2, lut, 0, half, SDIV, HDIV)
    opened_patch(bgr, 0, 0, 8, 8, lut, 0, half, SDIV, HDIV)

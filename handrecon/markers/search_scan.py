"""A lost marker's search region scanned by compiled loops: its colour gate, the mask's
opening or dilation, and the blobs' labelling, each as OpenCV gives them, in one call.

Why: a search region's coarse gate and each of its colour patches were half a dozen
OpenCV calls (cvtColor, the gate, dilate or morphologyEx, connectedComponentsWithStats),
each paying ~5-60 us of fixed cost on masks of a few thousand pixels. The same steps as
plain loops cost their pixels. Every step gives OpenCV's exact output (tests compare
them): the HSV conversion is OpenCV's integer one (:mod:`.hsv`), the morphology treats
pixels beyond the mask as OpenCV's default border does (not there), and blobs are
numbered as OpenCV's block-based labelling (BBDT,
:func:`handrecon.markers.segment.blob_stats`) numbers them: by the first 2 x 2 block of
the labelled box, in raster order of blocks, that holds a pixel of theirs.
"""

from __future__ import annotations

import cv2
import numpy as np

from handrecon.core.jit import kernel
from handrecon.markers.blob_label import find_root
from handrecon.markers.hsv import hsv_of

@kernel
def _gate(bgr, x0, y0, h, w, step, lut, bit):  # pragma: no cover (compiled)
    """(h, nw) uint64 packed rows (pixel j at bit j % 64 of word j // 64, zero beyond w):
    pixel (y0 + step i, x0 + step j) of the raw BGR image passes marker ``bit``'s gate
    (the LUT of :func:`segment.channel_luts`, (256, 3)) on its HSV as cv2.COLOR_BGR2HSV
    gives it (:func:`handrecon.markers.hsv.hsv_of`)."""
    m = np.zeros((h, (w + 63) // 64), np.uint64)
    b8 = np.uint8(1 << bit)
    i32 = np.int32
    for i in range(h):
        y = y0 + step * i
        for j in range(w):
            x = x0 + step * j
            hh, s, v = hsv_of(i32(bgr[y, x, 0]), i32(bgr[y, x, 1]), i32(bgr[y, x, 2]))
            if lut[v, 2] & b8 and lut[s, 1] & b8 and lut[hh, 0] & b8:
                m[i, j >> 6] |= np.uint64(1) << np.uint64(j & 63)
    return m


@kernel
def gate_count(bgr, x0, y0, w, h, lut, bit):  # pragma: no cover (compiled)
    """How many pixels of the region (x0, y0, w, h) of the raw BGR image pass marker
    ``bit``'s gate (cvtColor, the LUT gate and countNonZero in one pass)."""
    p = _gate(bgr, x0, y0, h, w, 1, lut, bit)
    n = 0
    for y in range(p.shape[0]):
        for i in range(p.shape[1]):
            word = p[y, i]
            while word:
                word &= word - np.uint64(1)
                n += 1
    return n


@kernel
def pack(m):  # pragma: no cover (compiled)
    """(h, w) 0/non-zero mask -> (h, (w + 63) // 64) uint64 packed rows (as :func:`_gate`)."""
    h, w = m.shape
    out = np.zeros((h, (w + 63) // 64), np.uint64)
    for y in range(h):
        for x in range(w):
            if m[y, x]:
                out[y, x >> 6] |= np.uint64(1) << np.uint64(x & 63)
    return out


@kernel
def unpack(p, w):  # pragma: no cover (compiled)
    """Packed rows (:func:`pack`) -> (h, w) uint8 0/1."""
    h = p.shape[0]
    out = np.zeros((h, w), np.uint8)
    for y in range(h):
        for x in range(w):
            out[y, x] = (p[y, x >> 6] >> np.uint64(x & 63)) & np.uint64(1)
    return out


@kernel
def _rows(p, w, k, erode, out):  # pragma: no cover (compiled)
    """Each packed row (w pixels) eroded (AND; beyond the row: set) or dilated (OR;
    beyond the row: unset) over columns -k..k, 0 <= k < 64, into ``out`` (as ``p``);
    zero beyond w."""
    h, nw = p.shape
    ones = ~np.uint64(0)
    fill = ones if erode else np.uint64(0)
    tail = w - 64 * (nw - 1)  # pixels in the last word
    last = ones if tail == 64 else (np.uint64(1) << np.uint64(tail)) - np.uint64(1)
    row = np.empty(nw + 2, np.uint64)  # the row with a word of border either side
    for y in range(h):
        row[0] = fill
        row[nw + 1] = fill
        for i in range(nw):
            row[i + 1] = p[y, i]
        if erode:
            row[nw] |= ~last
        for i in range(nw):
            acc = row[i + 1]
            for d in range(1, k + 1):
                sd, sc = np.uint64(d), np.uint64(64 - d)
                right = (row[i + 1] >> sd) | (row[i + 2] << sc)  # bit x: pixel x + d
                left = (row[i + 1] << sd) | (row[i] >> sc)  # bit x: pixel x - d
                if erode:
                    acc &= right & left
                else:
                    acc |= right | left
            out[y, i] = acc
        out[y, nw - 1] &= last


@kernel
def _morph(p, w, half, erode):  # pragma: no cover (compiled)
    """Erosion or dilation of packed rows (w pixels) by the symmetric structuring element
    whose row dy (-r..r, r = len(half) // 2) spans columns -half[dy + r]..half[dy + r].
    Pixels beyond the mask are not there, as with OpenCV's default border: set for an
    erosion, unset for a dilation."""
    h, nw = p.shape
    r = len(half) // 2
    kmax = 0
    for i in range(len(half)):
        kmax = max(kmax, half[i])
    rows = np.empty((kmax + 1, h, nw), np.uint64)  # per half-width, the rows' result
    done = np.zeros(kmax + 1, np.uint8)
    for i in range(len(half)):
        k = half[i]
        if not done[k]:
            _rows(p, w, k, erode, rows[k])
            done[k] = 1
    out = np.empty((h, nw), np.uint64)
    for y in range(h):
        for i in range(nw):
            acc = ~np.uint64(0) if erode else np.uint64(0)
            for dy in range(-r, r + 1):
                yy = y + dy
                if 0 <= yy < h:
                    if erode:
                        acc &= rows[half[dy + r], yy, i]
                    else:
                        acc |= rows[half[dy + r], yy, i]
            out[y, i] = acc
    return out


_DEBRUIJN = np.uint64(0x03F79D71B4CB0A89)
CTZ = np.zeros(64, np.int64)
for _i in range(64):
    CTZ[((1 << _i) * 0x03F79D71B4CB0A89 % (1 << 64)) >> 58] = _i


@kernel
def _ctz(x, table):  # pragma: no cover (compiled)
    """Index of the lowest set bit of a non-zero uint64 (de Bruijn multiplication)."""
    return table[((x & (~x + np.uint64(1))) * _DEBRUIJN) >> np.uint64(58)]


@kernel
def _runs(p, w, table):  # pragma: no cover (compiled)
    """The runs of set pixels of packed rows: (k, 3) int64 row, first and last column,
    in raster order, and (h + 1,) int64 offsets (row y's runs: first[y]:first[y + 1])."""
    h, nw = p.shape
    runs = np.empty((h * ((w + 1) // 2) + 1, 3), np.int64)
    first = np.empty(h + 1, np.int64)
    n = 0
    ones = ~np.uint64(0)
    for y in range(h):
        first[y] = n
        i, off = 0, 0  # scan position: word i, bits below off done
        while i < nw:
            word = p[y, i] & (ones << np.uint64(off)) if off < 64 else np.uint64(0)
            if word == 0:
                i, off = i + 1, 0
                continue
            s = 64 * i + _ctz(word, table)
            # The run's end: the first unset bit from s on, across words.
            j, b = i, s - 64 * i
            while True:
                rest = ~p[y, j] & (ones << np.uint64(b))
                if rest != 0:
                    e = 64 * j + _ctz(rest, table) - 1
                    break
                j, b = j + 1, 0
                if j == nw:
                    e = 64 * nw - 1
                    break
            runs[n, 0], runs[n, 1], runs[n, 2] = y, s, e
            n += 1
            i, off = (e + 1) // 64, (e + 1) % 64
    first[h] = n
    return runs[:n], first


@kernel
def label_box(p, w, box_blocks, table):  # pragma: no cover (compiled)
    """8-connected blobs of packed rows (w pixels), labelled on their bounding box: (n
    with the background, (bh, bw) int32 labels over the box, (n, 5) int32 stats x, y, w,
    h, area px and (n, 2) float64 centroids, both in the box's pixels, the box (x, y, w,
    h) in the mask's). Row 0: the background (zero: its stats are not kept). Blobs are
    numbered as OpenCV's BBDT labelling numbers them when it labels the box
    (``box_blocks``) or the whole mask (its 2 x 2 blocks start at the mask's corner):
    by the first block, in raster order of blocks, that holds a pixel of theirs."""
    runs, first = _runs(p, w, table)
    nr = runs.shape[0]
    h = p.shape[0]
    if nr == 0:
        return (1, np.zeros((0, 0), np.int32), np.zeros((1, 5), np.int32), np.zeros((1, 2), np.float64),
                (0, 0, 0, 0))
    bx0, by0, bx1, by1 = w, h, -1, -1
    for i in range(nr):
        by0, by1 = min(by0, runs[i, 0]), max(by1, runs[i, 0])
        bx0, bx1 = min(bx0, runs[i, 1]), max(bx1, runs[i, 2])
    ox, oy = (bx0, by0) if box_blocks else (0, 0)
    parent = np.empty(nr, np.int64)
    for i in range(nr):
        parent[i] = i
    for y in range(1, h):
        for i in range(first[y], first[y + 1]):
            s, e = runs[i, 1], runs[i, 2]
            for j in range(first[y - 1], first[y]):  # the runs above it that touch it
                if runs[j, 2] >= s - 1 and runs[j, 1] <= e + 1:
                    a, b = find_root(parent, i), find_root(parent, j)
                    if a < b:
                        parent[b] = a
                    elif b < a:
                        parent[a] = b
    nbx = (bx1 - ox) // 2 + 1
    key = np.empty(nr, np.int64)
    for i in range(nr):
        key[i] = (h + 2) * (nbx + 1)
    for i in range(nr):
        root = find_root(parent, i)
        k = ((runs[i, 0] - oy) // 2) * nbx + (runs[i, 1] - ox) // 2
        if k < key[root]:
            key[root] = k
    roots = np.empty(nr, np.int64)
    n = 0
    for i in range(nr):
        if parent[i] == i:
            roots[n] = i
            n += 1
    # Blobs by key (insertion sort: a handful of blobs, and numba's argsort costs seconds
    # of compilation); keys are distinct, each block holding one blob's first pixel.
    for k in range(1, n):
        r = roots[k]
        j = k - 1
        while j >= 0 and key[roots[j]] > key[r]:
            roots[j + 1] = roots[j]
            j -= 1
        roots[j + 1] = r
    final = np.zeros(nr, np.int64)
    for k in range(n):
        final[roots[k]] = k + 1
    bw, bh = bx1 - bx0 + 1, by1 - by0 + 1
    labels = np.zeros((bh, bw), np.int32)
    st = np.zeros((n + 1, 5), np.int64)
    sx = np.zeros(n + 1, np.int64)
    sy = np.zeros(n + 1, np.int64)
    for k in range(1, n + 1):
        st[k, 0], st[k, 1] = bw, bh
    for i in range(nr):
        k = final[find_root(parent, i)]
        y, s, e = runs[i, 0] - by0, runs[i, 1] - bx0, runs[i, 2] - bx0
        for x in range(s, e + 1):
            labels[y, x] = k
        st[k, 0] = min(st[k, 0], s)
        st[k, 1] = min(st[k, 1], y)
        st[k, 2] = max(st[k, 2], e)
        st[k, 3] = max(st[k, 3], y)
        st[k, 4] += e - s + 1
        sx[k] += (s + e) * (e - s + 1) // 2
        sy[k] += y * (e - s + 1)
    stats = np.zeros((n + 1, 5), np.int32)
    cents = np.zeros((n + 1, 2), np.float64)
    for k in range(1, n + 1):
        a = st[k, 4]
        stats[k, 0], stats[k, 1] = st[k, 0], st[k, 1]
        stats[k, 2], stats[k, 3] = st[k, 2] - st[k, 0] + 1, st[k, 3] - st[k, 1] + 1
        stats[k, 4] = a
        cents[k, 0] = sx[k] / a
        cents[k, 1] = sy[k] / a
    return n + 1, labels, stats, cents, (bx0, by0, bw, bh)


@kernel
def coarse_patches(bgr, x0, y0, w, h, step, lut, bit, cross, table):  # pragma: no cover (compiled)
    """The coarse pass of a region search: marker ``bit``'s gate on every ``step``-th
    pixel of the region (x0, y0, w, h) of the raw BGR image, dilated by ``cross`` (the
    3 x 3 ellipse's row half-widths), labelled. Returns (n, (n, 5) stats x, y, w, h,
    area) in the sampled grid's pixels, as OpenCV gives them for the whole grid."""
    ws = -(-w // step)
    m = _morph(_gate(bgr, x0, y0, -(-h // step), ws, step, lut, bit), ws, cross, False)
    n, _, stats, _, (bx, by, _, _) = label_box(m, ws, False, table)
    for k in range(1, n):
        stats[k, 0] += bx
        stats[k, 1] += by
    return n, stats


@kernel
def opened_patch(bgr, x0, y0, w, h, lut, bit, half, table):  # pragma: no cover (compiled)
    """A patch of a region search at full resolution: marker ``bit``'s gate on the region
    (x0, y0, w, h) of the raw BGR image, opened (erosion, dilation) by the ellipse of
    row half-widths ``half``, labelled on its bounding box (:func:`label_box`)."""
    g = _gate(bgr, x0, y0, h, w, 1, lut, bit)
    return label_box(_morph(_morph(g, w, half, True), w, half, False), w, True, table)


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
    coarse_patches(bgr, 0, 0, 8, 8, 2, lut, 0, half, CTZ)
    opened_patch(bgr, 0, 0, 8, 8, lut, 0, half, CTZ)
    gate_count(bgr, 0, 0, 8, 8, lut, 0)

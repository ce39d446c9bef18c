"""8-connected blobs of a small mask as runs, compiled: the pixel sets, areas, bounding
boxes and centroids ``cv2.connectedComponentsWithStats`` gives, for the per-pair detection
kernel (:mod:`.window_blobs`), which labels CAMSHIFT's crop in each window.

A blob is held as its runs (a row's consecutive set pixels): a marker's blob has one or
two a row, so joining the runs that touch the previous row's (8-connected: they overlap
once widened by a pixel) costs little beyond reading the pixels once, and the blob's
statistics and its pixels (for its weighted moments) come from its runs.

Labels are numbered by each blob's first pixel in raster order, which need not be
OpenCV's numbering (its block-based scans number blobs by the 2 x 2 block they start in);
the pixel sets and their statistics are the same (the tests compare them). A caller that
depends on OpenCV's order, e.g. to break ties, asks OpenCV.
"""

from __future__ import annotations

import numpy as np

from handrecon.core.jit import kernel


@kernel
def find_root(parent, i):  # pragma: no cover (compiled)
    """The root of label ``i`` in the union-find forest ``parent`` (paths halved on the way)."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@kernel
def max_runs(w, h):  # pragma: no cover (compiled)
    """The most runs a w x h mask can hold (a run is followed by a gap)."""
    return h * ((w + 1) // 2)


_ALL = np.uint64(0xFFFFFFFFFFFFFFFF)


@kernel
def mask_runs(img, c, x0, y0, x1, y1, runs):  # pragma: no cover (compiled)
    """The runs of set pixels of the region img[y0:y1, c + x0:c + x1] (img 2-D uint8, C
    order, c a multiple of 8 and rows a multiple of 8 bytes long; non-zero: set) into
    runs (>= max_runs, 4) int64: row, first and last column (region px), 0. Returns the
    runs used and first (y1 - y0 + 1,) int64: row y's runs are first[y]:first[y + 1].

    Masks are mostly unset with a solid blob: whole 8-byte words of 0 (or of 255) are
    stepped over at once."""
    w = img.view(np.uint64)
    first = np.empty(y1 - y0 + 1, np.int64)
    nr = 0
    for y in range(y1 - y0):
        first[y] = nr
        row, words = img[y0 + y, c:], w[y0 + y, c // 8:]
        x = x0
        while x < x1:
            if (x & 7) == 0 and x + 8 <= x1 and words[x >> 3] == 0:
                x += 8
                continue
            if row[x] == 0:
                x += 1
                continue
            s = x
            while x < x1 and row[x] != 0:
                if (x & 7) == 0 and x + 8 <= x1 and words[x >> 3] == _ALL:
                    x += 8
                else:
                    x += 1
            runs[nr, 0], runs[nr, 1], runs[nr, 2], runs[nr, 3] = y, s - x0, x - 1 - x0, 0
            nr += 1
    first[y1 - y0] = nr
    return nr, first


@kernel
def blob_runs(img, c, x0, y0, x1, y1, runs):  # pragma: no cover (compiled)
    """The 8-connected blobs of the region img[y0:y1, c + x0:c + x1] (img as for
    :func:`mask_runs`).

    runs (>= max_runs(x1 - x0, y1 - y0), 4) int64, filled: per run its row, first and
    last column (region px) and its blob's label (1..n, blobs by first pixel in raster
    order), in raster order. Returns (runs used, n, stats (n + 1, 7) int64: per label x0,
    y0, x1, y1 (inclusive), area, sum of x, sum of y px; row 0 unused)."""
    w, h = x1 - x0, y1 - y0
    nr, first = mask_runs(img, c, x0, y0, x1, y1, runs)
    parent = np.empty(nr + 1, np.int64)
    for y in range(h):
        for i in range(first[y], first[y + 1]):
            s, e = runs[i, 1], runs[i, 2]
            lab = i + 1
            parent[lab] = lab
            runs[i, 3] = lab
            for j in range(first[y - 1] if y else 0, first[y] if y else 0):  # each run above it touches
                if runs[j, 2] >= s - 1 and runs[j, 1] <= e + 1:
                    a, b = find_root(parent, lab), find_root(parent, j + 1)
                    if a < b:  # the smaller root stays
                        parent[b] = a
                    elif b < a:
                        parent[a] = b
    # A set's root is its smallest provisional label, made at the blob's first pixel.
    final = np.zeros(nr + 1, np.int64)
    n = 0
    for i in range(1, nr + 1):
        r = find_root(parent, i)
        if r == i:
            n += 1
            final[i] = n
        else:
            final[i] = final[r]
    stats = np.zeros((n + 1, 7), np.int64)
    for k in range(1, n + 1):
        stats[k, 0], stats[k, 1] = w, h
    for i in range(nr):
        k = final[runs[i, 3]]
        runs[i, 3] = k
        y, s, e = runs[i, 0], runs[i, 1], runs[i, 2]
        st = stats[k]
        st[0] = min(st[0], s)
        st[1] = min(st[1], y)
        st[2] = max(st[2], e)
        st[3] = max(st[3], y)
        st[4] += e - s + 1
        st[5] += (s + e) * (e - s + 1) // 2
        st[6] += y * (e - s + 1)
    return nr, n, stats

"""CAMSHIFT, the marker's blob and its weighted moments in every window of one gate call:
one compiled pass after the gate (:mod:`.window_gate`, ``handrecon.markers.detect``).

Why: per window this was a ``cv2.CamShift``, a labelling (``cv2.connectedComponents`` and, for several blobs,
its statistics), a count, a bounding box, a weight table, two moment kernels and a dozen
numpy slices and arrays: each costing its overhead rather than its ~2,000 pixels, ten
windows a pair. The kernel does the same steps window after window (see
``handrecon.markers.detect.Detector`` for what they mean):

1. CAMSHIFT (:func:`.camshift.cam_shift`) on the window's mask from a window of 1.6 radii
   plus 1 px about the prediction;
2. 8-connected labelling (:func:`.blob_label.blob_runs`) of the cleaned mask in
   CAMSHIFT's window grown by 2 px; the blobs of at least ``need`` px are candidates,
   those of a quarter of the marker's area preferred, nearest the prediction first (the
   largest first while the marker's area is unknown); three at most;
3. per candidate, its mean saturation sets the weight table (cached per view and marker
   while that mean moves less than 4 levels, in the order the windows are processed), and
   the table's weights give the moments m00, m10, m01.

The first candidate's pixels are written (255) into ``blobmask``, the tile-sized mask the
limb fit (:func:`.limb.limb_fit`) reads and the circle fit and merged-blob estimate take
views of; each window's part of it holds that window's blob alone.

Two cases go back to OpenCV, so that results stay OpenCV's to the last bit: a CAMSHIFT
window that floating-point error could move (:func:`.camshift.cam_shift` says when; the
caller puts ``cv2.CamShift``'s window in the row and calls again from that window), and
candidates tied on their sort key (numpy's sort of OpenCV's labels ordered them, which
number blobs otherwise than the runs do; the caller measures that window with OpenCV and
calls again from the next). The kernel stops before such a window and says why.
"""

from __future__ import annotations

import math

import numpy as np

from handrecon.core.jit import kernel
from handrecon.markers.blob_label import blob_runs, max_runs
from handrecon.markers.camshift import cam_shift

# Columns of the per-window integer inputs (iw) and outputs (oi): see window_blobs.
IW = ("mcol", "plane", "col", "w", "h", "slot", "cx", "cy", "cw", "ch", "given")
FW = ("px", "py", "need", "area", "lo", "rad")
MAX_PICK = 3
OI_PICK = 5  # oi's first column of the candidates (5 each)
OI_COLS = OI_PICK + 5 * MAX_PICK
NEED_CAMSHIFT, NEED_ORDER = 1, 2  # why the kernel stopped before a window

_CAM_ITERS, _CAM_EPS = 10, 1.0  # CAMSHIFT's criterion (detect.CAMSHIFT_CRITERIA)


@kernel
def start_window(px, py, rad, wd, h):  # pragma: no cover (compiled)
    """CAMSHIFT's first window (x, y, w, h) px: 1.6 radii + 1 px about the prediction
    (px, py), clipped to the window's (wd, h); the whole window if that is empty."""
    r = rad * 1.6 + 1
    wx0, wy0 = max(int(px - r), 0), max(int(py - r), 0)
    wx1, wy1 = min(int(px + r) + 2, wd), min(int(py + r) + 2, h)
    if wx1 - wx0 < 1 or wy1 - wy0 < 1:
        wx0, wy0, wx1, wy1 = 0, 0, wd, h
    return wx0, wy0, wx1 - wx0, wy1 - wy0


@kernel
def weight_lut(lo, ref, out):  # pragma: no cover (compiled)
    """out (256,) uint8: saturation -> weight, 13 at ``lo``, 255 from ``ref`` up, 0 at 0,
    in float32 as the numpy expression clip((v - lo) / max(ref - lo, 8), 0.05, 1) * 255
    on a float32 ramp computes it."""
    d = np.float32(max(ref - lo, 8.0))
    l32 = np.float32(lo)
    f05, f1, f255 = np.float32(0.05), np.float32(1.0), np.float32(255.0)
    for v in range(256):
        x = (np.float32(v) - l32) / d
        out[v] = np.uint8(min(max(x, f05), f1) * f255)
    out[0] = 0


@kernel
def _order(st, n, need, area, pcx, pcy, keys, ok):  # pragma: no cover (compiled)
    """The candidate labels (ok[:m], best first) among blobs 1..n of the stats ``st``
    (see blob_runs); m, and whether two candidates tie on their sort key."""
    m = 0
    for k in range(1, n + 1):
        if st[k, 4] >= need:
            ok[m] = k
            m += 1
    if m > 1 and area > 0:
        b = 0
        for j in range(m):
            if st[ok[j], 4] >= 0.25 * area:
                b += 1
        if b:
            b = 0
            for j in range(m):
                if st[ok[j], 4] >= 0.25 * area:
                    ok[b] = ok[j]
                    b += 1
            m = b
        for j in range(m):
            k = ok[j]
            keys[j] = math.hypot(st[k, 5] / st[k, 4] - pcx, st[k, 6] / st[k, 4] - pcy)
    else:
        for j in range(m):
            keys[j] = -float(st[ok[j], 4])
    for j in range(1, m):  # insertion sort by key (ties are the caller's: numpy decided them)
        kk, lab = keys[j], ok[j]
        i = j - 1
        while i >= 0 and keys[i] > kk:
            keys[i + 1], ok[i + 1] = keys[i], ok[i]
            i -= 1
        keys[i + 1], ok[i + 1] = kk, lab
    tie = False
    for j in range(1, m):
        tie |= keys[j] == keys[j - 1]
    return m, tie


@kernel
def window_blobs(planes, hsv, iw, fw, lut_ref, luts, start, blobmask, oi, of,
                 lut0):  # pragma: no cover (compiled)
    """Windows start.. of iw (n, 11) int64 / fw (n, 6) float64 rows (columns IW / FW: the
    window's mask column in planes (2, th, *) uint8 and the plane of its cleaned mask, its
    column in the tile, size px, weight-table slot, CAMSHIFT's window x, y, w, h px in it,
    and whether that is given (OpenCV's) or to be found (it is written there); the
    prediction px in the window, the fewest pixels of a candidate, the marker's running
    area px, its colour's saturation floor, its radius px). hsv (th, 3 tw) uint8: the tile's HSV rows.
    lut_ref (S,) / luts (S, 256): the weight tables' cache (NaN: none), updated.

    Fills oi (n, OI_COLS) int64: candidates m (0: no blob), the crop x0, y0, x1, y1 px in
    the window, then per candidate its box x, y, w, h and area px in the crop; of (n, 3
    MAX_PICK): per candidate m00, m10, m01 (crop px); lut0 (n, 256): the first candidate's
    weights; blobmask (th, tw) uint8 (zero): 255 on the first candidate's pixels.
    Returns (the window it stopped before, why: NEED_*), or (n, 0).
    """
    n = iw.shape[0]
    keys = np.empty(64)
    for i in range(start, n):
        c, pl, a, wd, h, slot = iw[i, 0], iw[i, 1], iw[i, 2], iw[i, 3], iw[i, 4], iw[i, 5]
        o = oi[i]
        o[:] = 0
        if wd <= 0 or h <= 0:  # an empty window holds no blob (cv2.CamShift refuses it)
            continue
        if iw[i, 10] == 0:
            sx, sy, sw, sh = start_window(fw[i, 0], fw[i, 1], fw[i, 5], wd, h)
            cx, cy, cw, ch, sure = cam_shift(planes[0], c, wd, h, sx, sy, sw, sh, _CAM_ITERS, _CAM_EPS)
            if not sure:
                return i, NEED_CAMSHIFT
            iw[i, 6], iw[i, 7], iw[i, 8], iw[i, 9] = cx, cy, cw, ch
        cx, cy, cw, ch = iw[i, 6], iw[i, 7], iw[i, 8], iw[i, 9]
        if cw <= 0 or ch <= 0:
            continue
        cx0, cy0 = max(cx - 2, 0), max(cy - 2, 0)
        cx1, cy1 = min(cx + cw + 2, wd), min(cy + ch + 2, h)
        o[1], o[2], o[3], o[4] = cx0, cy0, cx1, cy1
        runs = np.empty((max_runs(cx1 - cx0, cy1 - cy0), 4), np.int64)
        nr, nb, st = blob_runs(planes[pl], c, cx0, cy0, cx1, cy1, runs)
        if nb == 0:
            continue
        ok = np.empty(nb, np.int64)
        if nb > keys.shape[0]:
            keys = np.empty(nb)
        m, tie = _order(st, nb, fw[i, 2], fw[i, 3], fw[i, 0] - cx0, fw[i, 1] - cy0, keys, ok)
        if tie:
            return i, NEED_ORDER
        m = min(m, MAX_PICK)
        o[0] = m
        for j in range(m):
            k = ok[j]
            q = OI_PICK + 5 * j
            o[q], o[q + 1], o[q + 2], o[q + 3] = st[k, 0], st[k, 1], st[k, 2] + 1 - st[k, 0], st[k, 3] + 1 - st[k, 1]
            o[q + 4] = area = st[k, 4]
            s = 0
            for r in range(nr):
                if runs[r, 3] == k:
                    row = hsv[cy0 + runs[r, 0]]
                    for x in range(runs[r, 1], runs[r, 2] + 1):
                        s += np.int64(row[3 * (a + cx0 + x) + 1])
            ref = float(s) / float(area)
            r0 = lut_ref[slot]
            lut = luts[slot]
            if not (r0 == r0 and abs(r0 - ref) < 4):
                weight_lut(fw[i, 4], ref, lut)
                lut_ref[slot] = ref
            m00 = m10 = m01 = 0
            for r in range(nr):
                if runs[r, 3] == k:
                    y = runs[r, 0]
                    row = hsv[cy0 + y]
                    r_0 = r_1 = 0
                    for x in range(runs[r, 1], runs[r, 2] + 1):
                        v = np.int64(lut[row[3 * (a + cx0 + x) + 1]])
                        r_0 += v
                        r_1 += v * x
                    m00 += r_0
                    m10 += r_1
                    m01 += r_0 * y
            of[i, 3 * j], of[i, 3 * j + 1], of[i, 3 * j + 2] = float(m00), float(m10), float(m01)
            if j == 0:
                lut0[i, :] = lut
                for r in range(nr):
                    if runs[r, 3] == k:
                        blobmask[cy0 + runs[r, 0], a + cx0 + runs[r, 1]:a + cx0 + runs[r, 2] + 1] = 255
    return n, 0

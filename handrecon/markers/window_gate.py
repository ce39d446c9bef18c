"""Colour gate, forward neighbour search and spur opening of every marker's search window,
both views, in one compiled pass.

Tracking touches only small windows (40-50 px square at 45 cm, ten per stereo pair). As
numpy/OpenCV calls, each step on such a window costs its fixed call overhead (~7 us for
``cvtColor``), not its pixels, and these steps took dozens of calls per pair. So the
windows are copied side by side into one tile image (``_GAP`` columns apart) and converted
to HSV once by OpenCV (its HSV is the reference the colour model was tuned on); everything
after that is one compiled kernel (:mod:`handrecon.core.jit`) looping over the windows: the
gate (the marker's inclusive HSV boxes, :func:`segment.hsv_boxes`), the neighbour search
(:func:`segment.fns_bits`, the code that also filters whole images) and the opening.
Masks are searched and opened as packed bit rows (64 pixels a word, so a 47 px row is
one word and each step one short loop).

The result is bit for bit what the numpy/OpenCV calls gave before the kernel (the tests
keep that implementation as their reference): the opening of the window's mask by the
k x k ``MORPH_ELLIPSE``, dilated by the 3 x 3 ellipse and and-ed with the mask, as
``cv2.morphologyEx`` computed it on the strip of all windows side by side. That strip set
the window's border, so the kernel reproduces it: OpenCV's erosion reads 255 beyond an
array's edge, so a window's erosion sees 255 above its top row (always), below its bottom
row where it is as tall as the tallest window (the strip's height), and left of its first
column for the strip's first window, and zeros elsewhere (the gap columns, the rows below
a shorter window, more than the element's radius away from the strip's edge). Dilation
reads zeros beyond the edge, and the opening lies within what the erosion read as set,
i.e. within the mask: nothing outside the window matters after the erosion. The tile's
layout is kept as well: limb_centres samples ``tile`` at the window's column ``col``, and
that column is where its float32 sample points are rounded.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from handrecon.core.jit import kernel
from handrecon.markers.segment import fns_bits, shift_bits, words_per_row

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 px, end exclusive

_BOX0 = 10  # geom's column of the first HSV box (see _gate_kernel)
_GAP = 4  # zero columns between windows in the tile (the layout limb_centres' rounding saw)


@dataclass(slots=True)
class GatedWindow:
    """One marker's window in the shared arrays of its gate call: ``planes`` (2, th, *)
    uint8, masks in plane 0 and cleaned masks in plane 1, this window's from byte column
    ``mcol`` (its cleaned mask is plane 0's where ``opened`` is false); ``hsv_tile`` and
    ``tile`` (th, tw, 3) uint8, the HSV and BGR pixels of every window side by side, this
    one's from column ``col`` (its rows start at 0); w, h its size px. The views of its
    own pixels (made when asked for: compiled passes read the shared arrays): mask (h, w)
    uint8 0/255 after the neighbour search; clean, the same with thin spurs opened away
    (the marker's blob outline restored, see :func:`gate_windows`); hsv (h, w, 3) uint8."""

    planes: np.ndarray
    mcol: int
    opened: bool
    hsv_tile: np.ndarray
    tile: np.ndarray  # (th, tw, 3) uint8 BGR: every window of the call, side by side
    col: int
    w: int
    h: int

    @property
    def mask(self) -> np.ndarray:
        return self.planes[0, :self.h, self.mcol:self.mcol + self.w]

    @property
    def clean(self) -> np.ndarray:
        return self.planes[int(self.opened), :self.h, self.mcol:self.mcol + self.w]

    @property
    def hsv(self) -> np.ndarray:
        return self.hsv_tile[:self.h, self.col:self.col + self.w]


def gate_windows(views: list[tuple[np.ndarray, list[tuple[int, list, Box | None, int]]]],
                 min_extent: int) -> list[list[GatedWindow | None]]:
    """Gate the windows of up to two views.

    views: per view (bgr (H, W, 3) uint8, [(bit, hsv_boxes, box or None, k), ...]): the
    window's marker, its bit plane (0-7) and its colour gate as HSV boxes (see
    :func:`segment.hsv_boxes`); k the size (odd, px) of the elliptic opening that cuts
    spurs (thin stripes of the marker's colour touching it) off its mask, 0 for none. After
    the opening, pixels of the mask next to what survived are put back: the opening alone
    would nibble the disc's outline, and the outline is what the centre estimate rests on.
    min_extent: L of the forward neighbour search (px, see :mod:`segment`).
    Returns per view, per window, a :class:`GatedWindow` (None where the box was None).
    Each window is gated on its own (two windows of one view and bit do not interact).
    """
    if len(views) > 2:
        raise ValueError("at most two views per call")
    # The order of the old shared-canvas code (marker, then view): the windows' columns in
    # the tile, and so limb_centres' float32 sample points, stay what they were.
    items = sorted((bit, v, hb, box, k, i) for v, (_, ws) in enumerate(views)
                   for i, (bit, hb, box, k) in enumerate(ws) if box is not None)
    out: list[list[GatedWindow | None]] = [[None] * len(ws) for _, ws in views]
    if not items:
        return out
    nb = max(len(it[2]) for it in items)
    L = max(int(min_extent), 0)
    rows, a, ra, th, kmax = [], 0, 0, 0, 0
    for _, v, hb, (x0, y0, x1, y1), k, _ in items:
        if k < 0 or (k and k % 2 == 0):
            raise ValueError(f"opening size must be 0 or odd, got {k}")
        w, h = x1 - x0, y1 - y0
        nw = words_per_row(w, max(L, k - 1))  # the packed row, padded by k // 2 each side
        row = [a, w, h, k, len(hb), ra, nw, v, x0, y0]
        for lo, hi in hb:
            row += lo
            row += hi
        if len(hb) < nb:
            row += [1, 0, 0, 0, 0, 0] * (nb - len(hb))  # never used: beyond len(hb)
        rows.append(row)
        a += w + _GAP
        ra += 64 * nw
        th = h if h > th else th
        kmax = k if k > kmax else kmax
    geom = np.array(rows, np.int64)
    tw = a
    tile = np.empty((th, tw, 3), np.uint8)  # gaps and rows below a short window: never read
    frames = [bgr for bgr, _ in views]
    if all(f.flags.c_contiguous and f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3 for f in frames):
        f0 = frames[0].reshape(frames[0].shape[0], -1)
        f1 = frames[-1].reshape(frames[-1].shape[0], -1)
        _copy_windows(f0, f1, geom, tile.reshape(th, 3 * tw))  # (ten numpy copies cost ~10 us)
    else:
        for (_, v, _, (x0, y0, x1, y1), _, _), g in zip(items, rows):
            tile[:y1 - y0, g[0]:g[0] + x1 - x0] = frames[v][y0:y1, x0:x1]
    hsv = cv2.cvtColor(tile, cv2.COLOR_BGR2HSV)
    # Masks in 64-byte aligned columns of their own: the kernel writes 8 pixels per word.
    res = np.zeros((2, th, ra), np.uint8)
    _gate_kernel(hsv.reshape(th, 3 * tw), geom, _halves(max(kmax, 3)), L, _BYTES, res.view(np.uint64))
    for (_, v, _, _, k, i), g in zip(items, rows):
        out[v][i] = GatedWindow(res, g[5], k > 0, hsv, tile, g[0], g[1], g[2])
    return out


_HALVES: dict[int, np.ndarray] = {}


def _halves(kmax: int) -> np.ndarray:
    """(kmax + 1, kmax) int64: row j of the k x k ``MORPH_ELLIPSE`` (odd k <= kmax) is the
    run of columns -s..s about its centre, s = [k, j]. The kernel erodes and dilates row
    run by row run; its border reasoning needs what OpenCV's ellipses are: one run per row,
    centred, full centre row and column."""
    t = _HALVES.get(kmax)
    if t is None:
        t = np.zeros((kmax + 1, kmax), np.int64)
        for k in range(1, kmax + 1, 2):
            e = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) > 0
            r = k // 2
            for j in range(k):
                cols = np.flatnonzero(e[j]) - r
                s = int(cols[-1]) if len(cols) else -1
                if s < 0 or not np.array_equal(cols, np.arange(-s, s + 1)):
                    raise RuntimeError(f"unexpected {k} x {k} elliptic structuring element")
                t[k, j] = s
            if t[k, r] != r or not e[:, r].all():
                raise RuntimeError(f"unexpected {k} x {k} elliptic structuring element")
        _HALVES[kmax] = t
    return t


# Byte value -> its 8 bits as 8 bytes 0/255 (little-endian): unpacks a bit row 8 pixels at once.
_BYTES = np.array([sum(0xFF << (8 * t) for t in range(8) if b >> t & 1) for b in range(256)], np.uint64)


@kernel
def _gate_kernel(hsv: np.ndarray, geom: np.ndarray, halves: np.ndarray, L: int, lut: np.ndarray,
                 res: np.ndarray) -> None:  # pragma: no cover (compiled)
    """Per window i, geom[i] = (tile column a, width w, height h, opening k, box count nb,
    first byte c of its columns in res, words per packed row nw, view, x0, y0, then from
    column _BOX0 on nb boxes (h, s, v low, h, s, v high)): writes its mask (bytes 0/255) to
    res[0, :h, c:] and, if k, its cleaned mask to res[1, :h, c:]. hsv (th, 3 tw) uint8: the
    tile's HSV rows; lut: ``_BYTES``; res (2, th, *) uint64, zero.

    The gate runs on bytes (branch-free, vectorised, also over the interleaved channels);
    its rows are then packed to bits (8 bytes per multiply), and the neighbour search and
    the morphology run on 64-pixel words, each step one loop over the window's flat rows:
    a shift by (dx, dy) is dy rows of words plus a move by dx bits. The morphology works
    in the window padded by r = k // 2 bits and rows each side (bit x + r is pixel x), the
    padding set as the module docstring says. Moves carry bits across a row's end only
    from or into bits no pixel of the window reads: a row's words hold at least 2 r spare
    bits (and L for the search, see segment.fns_bits)."""
    th = hsv.shape[0]
    magic, top = np.uint64(0x0102040810204080), np.uint64(56)
    ones = ~np.uint64(0)
    for i in range(geom.shape[0]):
        a, w, h, k, nb = geom[i, 0], geom[i, 1], geom[i, 2], geom[i, 3], geom[i, 4]
        c0, nw = geom[i, 5] // 8, geom[i, 6]
        r = k // 2
        n = h * nw
        G = np.zeros(64 * n, np.uint8)  # the gate, 0/1 bytes, rows of 64 nw
        for j in range(nb):
            c = _BOX0 + 6 * j
            blo = np.empty(3, np.int64)  # the box's bounds on uint8 channels, as inRange's
            bhi = np.empty(3, np.int64)
            for ch in range(3):
                blo[ch], bhi[ch] = max(geom[i, c + ch], 0), min(geom[i, c + 3 + ch], 255)
            if blo[0] > bhi[0] or blo[1] > bhi[1] or blo[2] > bhi[2]:
                continue  # an empty box
            h0, s0, v0 = np.uint8(blo[0]), np.uint8(blo[1]), np.uint8(blo[2])
            h1, s1, v1 = np.uint8(bhi[0]), np.uint8(bhi[1]), np.uint8(bhi[2])
            for y in range(h):
                px, gw = hsv[y, 3 * a:3 * (a + w)], G[64 * nw * y:64 * nw * y + w]
                for x in range(w):
                    hh, ss, vv = px[3 * x], px[3 * x + 1], px[3 * x + 2]
                    gw[x] |= (np.uint8(hh >= h0) & np.uint8(hh <= h1) & np.uint8(ss >= s0)
                              & np.uint8(ss <= s1) & np.uint8(vv >= v0) & np.uint8(vv <= v1))
        gv = G.view(np.uint64)
        A = np.empty(n, np.uint64)
        for u in range(n):  # 8 bytes 0/1 -> 8 bits, 8 times a word
            v = np.uint64(0)
            for t in range(8):
                v |= ((gv[8 * u + t] * magic) >> top) << np.uint64(8 * t)
            A[u] = v
        kept = fns_bits(A, h, L) if L > 0 else A
        _unpack(kept, h, nw, lut, res[0], c0)
        if k == 0:
            continue
        R = h + 2 * r
        N = R * nw
        lo = r * nw  # the window's first row in the padded arrays
        inside = np.zeros(N, np.uint64)  # the mask, zero padding
        shift_bits(kept, -r, inside[lo:lo + n])
        ins = inside[lo:lo + n]
        V = inside.copy()  # what the erosion reads
        for yy in range(R):
            y = yy - r
            if y < 0 or y >= th:
                V[yy * nw:(yy + 1) * nw] = ones
            elif a == 0:
                V[yy * nw] |= (np.uint64(1) << np.uint64(r)) - np.uint64(1)
        hs = np.empty((r + 1, N), np.uint64)  # hs[s]: V eroded along rows by -s..s
        hs[0] = V
        for s in range(1, r + 1):
            _row_step(hs[s - 1], hs[s], True, s == 1)
        gs = np.zeros((r + 1, N), np.uint64)  # gs[s]: the erosion dilated along rows
        e = gs[0, lo:lo + n]
        e[:] = ins
        for jj in range(k):
            hr = hs[halves[k, jj], jj * nw:jj * nw + n]
            for x in range(n):
                e[x] &= hr[x]
        for s in range(1, r + 1):
            _row_step(gs[s - 1], gs[s], False, s == 1)
        op = np.zeros((2, N), np.uint64)  # the opening (within the mask), its row dilation
        o = op[0, lo:lo + n]
        for jj in range(k):
            gr = gs[halves[k, jj], jj * nw:jj * nw + n]
            for x in range(n):
                o[x] |= gr[x]
        for x in range(n):
            o[x] &= ins[x]
        _row_step(op[0], op[1], False, True)
        cl = np.zeros(N, np.uint64)  # dilated by the 3 x 3 ellipse, and-ed with the mask
        cw = cl[lo:lo + n]
        for jj in range(3):
            src = op[halves[3, jj], lo + (jj - 1) * nw:lo + (jj - 1) * nw + n]
            for x in range(n):
                cw[x] |= src[x]
        for x in range(n):
            cw[x] &= ins[x]
        shift_bits(cw, r, e)  # back to the window's bits (e is free)
        _unpack(e, h, nw, lut, res[1], c0)


@kernel
def _copy_windows(f0: np.ndarray, f1: np.ndarray, geom: np.ndarray,
                  tile: np.ndarray) -> None:  # pragma: no cover (compiled)
    """Copy each window (geom as for _gate_kernel) from its view's frame, f0 or f1 (H, 3 W)
    uint8 BGR rows, to its columns of ``tile`` (th, 3 tw)."""
    for i in range(geom.shape[0]):
        a, w, h, v, x0, y0 = geom[i, 0], geom[i, 1], geom[i, 2], geom[i, 7], geom[i, 8], geom[i, 9]
        f = f0 if v == 0 else f1
        for y in range(h):
            src, dst = f[y0 + y, 3 * x0:3 * (x0 + w)], tile[y, 3 * a:3 * (a + w)]
            for x in range(3 * w):
                dst[x] = src[x]


@kernel
def _row_step(p: np.ndarray, q: np.ndarray, erode: bool, first: bool) -> None:  # pragma: no cover
    """q = p (flat packed rows) eroded (or dilated) along rows by one more column each
    side, from -(s-1)..s-1 to -s..s: q(x) = p(x - 1) op p(x + 1), op p(x) too for the first
    step. Bits moved across a row's end are of no pixel's concern (see _gate_kernel)."""
    N = p.shape[0]
    one, last = np.uint64(1), np.uint64(63)
    for x in (0, N - 1):  # the two ends, reading nothing beyond the array
        left = p[x] << one
        if x > 0:
            left |= p[x - 1] >> last
        right = p[x] >> one
        if x + 1 < N:
            right |= p[x + 1] << last
        if erode:
            q[x] = left & right & p[x] if first else left & right
        else:
            q[x] = left | right | p[x] if first else left | right
    pm, pc, pp, qc = p[0:N - 2], p[1:N - 1], p[2:N], q[1:N - 1]
    if erode and first:
        for i in range(N - 2):
            qc[i] = ((pc[i] << one) | (pm[i] >> last)) & ((pc[i] >> one) | (pp[i] << last)) & pc[i]
    elif erode:
        for i in range(N - 2):
            qc[i] = ((pc[i] << one) | (pm[i] >> last)) & ((pc[i] >> one) | (pp[i] << last))
    elif first:
        for i in range(N - 2):
            qc[i] = ((pc[i] << one) | (pm[i] >> last)) | ((pc[i] >> one) | (pp[i] << last)) | pc[i]
    else:
        for i in range(N - 2):
            qc[i] = ((pc[i] << one) | (pm[i] >> last)) | ((pc[i] >> one) | (pp[i] << last))


@kernel
def _unpack(bits: np.ndarray, h: int, nw: int, lut: np.ndarray, out: np.ndarray,
            c0: int) -> None:  # pragma: no cover (compiled)
    """out[y, c0 + 8 j + t] (uint64: 8 pixels 0/255) from byte t of word j of packed row y
    of ``bits`` (h nw,)."""
    for y in range(h):
        for j in range(nw):
            v = bits[y * nw + j]
            for t in range(8):
                out[y, c0 + 8 * j + t] = lut[(v >> np.uint64(8 * t)) & np.uint64(255)]

"""Colour gate, forward neighbour search and spur opening of every marker's search window,
both views, in one compiled pass.

Tracking touches only small windows (40-50 px square at 45 cm, ten per stereo pair). As
numpy/OpenCV calls, each step on such a window costs its fixed call overhead, not its
pixels, and these steps took dozens of calls per pair. So one kernel call
(:mod:`handrecon.core.jit`) does a gate call's work: it copies the windows side by side
into one tile image (``_GAP`` columns apart), converts the tile to HSV with OpenCV's own
8-bit arithmetic (:func:`bgr_hsv`, bit for bit ``cv2.cvtColor``'s: that HSV is the
reference the colour model was tuned on) and gates it (the marker's inclusive HSV boxes,
:func:`segment.hsv_boxes`, laid out per tile column so that a tile row is one long loop),
then loops over the windows: the neighbour search (:func:`segment.fns_bits`, the code that
also filters whole images) and the opening. Masks are searched and opened as packed bit
rows (64 pixels a word, so a 47 px row is one word and each step one short loop).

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
from handrecon.markers.hsv import hsv_of
from handrecon.markers.segment import fns_bits, shift_bits

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 px, end exclusive

_GAP = 4  # zero columns between windows in the tile (the layout limb_centres' rounding saw)
_KMAX = 7  # the largest opening the ellipse table holds unless a call asks for more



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


def box_table(boxes: list[list]) -> np.ndarray:
    """(M, 1 + 6 nb) int64, one row per marker from its HSV boxes (:func:`segment.hsv_boxes`):
    how many of them can pass a pixel, then those (h, s, v low, h, s, v high), clipped to
    0..255 as ``cv2.inRange`` compares uint8 pixels with them; nb the most any has (>= 1)."""
    rows = []
    for hb in boxes:
        row = []
        for lo, hi in hb:
            lo, hi = [max(int(c), 0) for c in lo], [min(int(c), 255) for c in hi]
            if all(a <= b for a, b in zip(lo, hi)):
                row += lo + hi
        rows.append(row)
    nb = max([len(r) // 6 for r in rows] + [1])
    return np.array([[len(r) // 6] + r + [0] * (6 * nb - len(r)) for r in rows], np.int64)


def gate_pass(frames: list[np.ndarray], wins: np.ndarray, table: np.ndarray, min_extent: int,
              halves: np.ndarray | None = None) -> list[GatedWindow]:
    """Gate windows of up to two views in one compiled pass.

    frames: the views' (H, W, 3) uint8 BGR images; wins (n, 8) int64, one row per window:
    key, view, marker row of ``table`` (:func:`box_table`), x0, y0, x1, y1 px (end
    exclusive, inside the image), k. The windows lie side by side in the tile in the order
    of (key, view, box, k, row); k is the size (odd, px) of the elliptic opening that cuts
    spurs (thin stripes of the marker's colour touching it) off its mask, 0 for none. After
    the opening, pixels of the mask next to what survived are put back: the opening alone
    would nibble the disc's outline, and the outline is what the centre estimate rests on.
    min_extent: L of the forward neighbour search (px, see :mod:`segment`); halves:
    :func:`_halves` of the largest k (default the table for k <= 7). Returns a
    :class:`GatedWindow` per row. Each window is gated on its own (two windows of one view
    and bit do not interact).
    """
    if not 1 <= len(frames) <= 2:
        raise ValueError("one or two views per call")
    fs = []
    for f in frames:
        if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
            raise ValueError(f"frames must be (H, W, 3) uint8 BGR, got {f.dtype} {f.shape}")
        f = f if f.flags.c_contiguous else np.ascontiguousarray(f)
        fs.append(f.reshape(f.shape[0], -1))
    tile, hsv, planes, lay = _gate_pass(fs[0], fs[-1], wins, table, _halves(_KMAX) if halves is None else halves,
                                        max(int(min_extent), 0), _BYTES)
    return [GatedWindow(planes, m, k > 0, hsv, tile, c, w, h) for c, m, k, w, h in lay.tolist()]


def gate_windows(views: list[tuple[np.ndarray, list[tuple[int, list, Box | None, int]]]],
                 min_extent: int) -> list[list[GatedWindow | None]]:
    """Gate the windows of up to two views (:func:`gate_pass`, given per window).

    views: per view (bgr (H, W, 3) uint8, [(bit, hsv_boxes, box or None, k), ...]): the
    window's marker, its bit plane (0-7) and its colour gate as HSV boxes (see
    :func:`segment.hsv_boxes`), k as for :func:`gate_pass`. min_extent: L of the forward
    neighbour search (px). Returns per view, per window, a :class:`GatedWindow` (None
    where the box was None). The tile holds the windows in the order of (bit, view, boxes,
    box, k, index).
    """
    if len(views) > 2:
        raise ValueError("at most two views per call")
    items = sorted((bit, v, hb, box, k, i) for v, (_, ws) in enumerate(views)
                   for i, (bit, hb, box, k) in enumerate(ws) if box is not None)
    out: list[list[GatedWindow | None]] = [[None] * len(ws) for _, ws in views]
    if not items:
        return out
    gates: list[list] = []
    rows = []
    for rank, (_, v, hb, box, k, _) in enumerate(items):
        if k < 0 or (k and k % 2 == 0):
            raise ValueError(f"opening size must be 0 or odd, got {k}")
        if hb not in gates:
            gates.append(hb)
        rows.append((rank, v, gates.index(hb), *box, k))
    kmax = max(it[4] for it in items)
    gated = gate_pass([bgr for bgr, _ in views], np.array(rows, np.int64), box_table(gates), min_extent,
                      _halves(max(kmax, _KMAX)))
    for (_, v, _, _, _, i), g in zip(items, gated):
        out[v][i] = g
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
def bgr_hsv(src: np.ndarray, dst: np.ndarray, x0: int, x1: int) -> None:  # pragma: no cover (compiled)
    """dst's pixels x0..x1-1 = OpenCV's 8-bit ``COLOR_BGR2HSV`` of src's (both (3 n,)
    uint8, pixels of 3 bytes; hue 0-179; :func:`handrecon.markers.hsv.hsv_of`)."""
    i32 = np.int32
    px, out = src[3 * x0:3 * x1], dst[3 * x0:3 * x1]  # (a loop from 0 is what LLVM vectorises)
    for x in range(x1 - x0):
        h, s, v = hsv_of(i32(px[3 * x]), i32(px[3 * x + 1]), i32(px[3 * x + 2]))
        out[3 * x], out[3 * x + 1], out[3 * x + 2] = np.uint8(h), np.uint8(s), np.uint8(v)


@kernel
def _gate_span(hsv: np.ndarray, par: np.ndarray, gate: np.ndarray, x0: int,
               x1: int) -> None:  # pragma: no cover (compiled)
    """gate[x] = 1 where HSV pixel x of the tile row ``hsv`` (3 tw,) lies in one of the
    boxes of its column in ``par`` (6 nb, tw) (box j: rows 6 j.. h, s, v low, h, s, v
    high; an empty box's low hue above its high one), else 0; x0 <= x < x1."""
    px, g = hsv[3 * x0:3 * x1], gate[x0:x1]  # (loops from 0, as in bgr_hsv)
    for j in range(0, par.shape[0], 6):
        h0, s0, v0 = par[j, x0:x1], par[j + 1, x0:x1], par[j + 2, x0:x1]
        h1, s1, v1 = par[j + 3, x0:x1], par[j + 4, x0:x1], par[j + 5, x0:x1]
        keep = np.uint8(0 if j == 0 else 1)  # the first box sets the byte, the others add
        for x in range(x1 - x0):
            hh, ss, vv = px[3 * x], px[3 * x + 1], px[3 * x + 2]
            g[x] = (g[x] & keep) | (np.uint8(hh >= h0[x]) & np.uint8(hh <= h1[x]) & np.uint8(ss >= s0[x])
                                    & np.uint8(ss <= s1[x]) & np.uint8(vv >= v0[x]) & np.uint8(vv <= v1[x]))


@kernel
def _precedes(wins: np.ndarray, i: int, j: int) -> bool:  # pragma: no cover (compiled)
    """Whether window i comes before window j in the tile: by key, view, box, k, row."""
    for c in (0, 1, 3, 4, 5, 6, 7):
        if wins[i, c] != wins[j, c]:
            return wins[i, c] < wins[j, c]
    return i < j


@kernel
def _gate_pass(f0: np.ndarray, f1: np.ndarray, wins: np.ndarray, table: np.ndarray, halves: np.ndarray,
               L: int, lut: np.ndarray):  # pragma: no cover (compiled)
    """The gate call (see :func:`gate_pass`): f0, f1 the views' (H, 3 W) uint8 BGR rows;
    wins (n, 8) int64 the windows' rows; table: :func:`box_table`; halves: :func:`_halves`;
    lut: ``_BYTES``. Returns tile and hsv (th, tw, 3) uint8, planes (2, th, *) uint8 and
    per window (its tile column, its first byte column in the planes, k, w, h) (n, 5) int64.

    The tile is copied window by window, then converted and gated row by row: each tile
    row's run of windows at least that tall is one loop (the gap columns pass no box), and
    its gate bytes are packed to bits, 8 bytes per multiply. From a window's bits in the
    packed tile rows, the neighbour search and the opening then run on its rows of nw
    64-pixel words (:func:`_opening`)."""
    n = wins.shape[0]
    order = np.empty(n, np.int64)  # the tile's order (insertion sort: ten windows)
    for i in range(n):
        j = i
        while j > 0 and _precedes(wins, i, order[j - 1]):
            order[j] = order[j - 1]
            j -= 1
        order[j] = i
    lay = np.empty((n, 5), np.int64)
    width, height = wins[:, 5] - wins[:, 3], wins[:, 6] - wins[:, 4]
    nws = np.empty(n, np.int64)
    tw, ra, th = 0, 0, 0
    for p in range(n):
        i = order[p]
        w, h, k = width[i], height[i], wins[i, 7]
        f = f0 if wins[i, 1] == 0 else f1
        if (w < 1 or h < 1 or wins[i, 3] < 0 or wins[i, 4] < 0 or 3 * wins[i, 5] > f.shape[1]
                or wins[i, 6] > f.shape[0]):
            raise ValueError("a window is empty or leaves its image")
        if k < 0 or k % 2 == 0 and k != 0 or k >= halves.shape[0]:
            raise ValueError("opening size must be 0 or odd and in the ellipse table")
        nws[i] = (w + max(L, k - 1)) // 64 + 1  # segment.words_per_row: room for the shifts
        lay[i, 0], lay[i, 1], lay[i, 2], lay[i, 3], lay[i, 4] = tw, ra, k, w, h
        tw += w + _GAP
        ra += 64 * nws[i]
        th = max(th, h)
    tile = np.empty((th, tw, 3), np.uint8)  # gaps and rows below a short window: never read
    hsv = np.empty((th, tw, 3), np.uint8)
    t2, h2 = tile.reshape(th, 3 * tw), hsv.reshape(th, 3 * tw)
    for i in range(n):
        f = f0 if wins[i, 1] == 0 else f1
        a, x0, y0, w = 3 * lay[i, 0], 3 * wins[i, 3], wins[i, 4], 3 * width[i]
        for y in range(height[i]):
            src, dst = f[y0 + y, x0:x0 + w], t2[y, a:a + w]
            for x in range(w):  # (a slice assignment costs more here)
                dst[x] = src[x]
    nb = (table.shape[1] - 1) // 6
    par = np.zeros((6 * nb, tw), np.uint8)  # per tile column, its window's boxes
    for j in range(nb):
        par[6 * j] = 1  # empty: low hue 1, high 0 (the gaps, and beyond a marker's boxes)
    for i in range(n):
        m, a, w = wins[i, 2], lay[i, 0], width[i]
        for j in range(table[m, 0]):
            for c in range(6):
                par[6 * j + c, a:a + w] = table[m, 1 + 6 * j + c]
    gate = np.zeros(8 * (tw // 8 + 1), np.uint8)  # a tile row's gate, 0/1 per column
    gw = gate.view(np.uint64)
    nt = tw // 64 + 2  # packed words per tile row (one spare: a window's word spans two)
    bits = np.zeros((th, nt), np.uint64)
    packed = bits.view(np.uint8)  # byte u of a row: its pixels 8 u..8 u + 7 (little-endian)
    magic, top = np.uint64(0x0102040810204080), np.uint64(56)
    for y in range(th):
        p = 0
        while p < n:
            if height[order[p]] <= y:
                p += 1
                continue
            x0 = lay[order[p], 0]
            x1 = x0
            while p < n and height[order[p]] > y:
                x1 = lay[order[p], 0] + width[order[p]]
                p += 1
            bgr_hsv(t2[y], h2[y], x0, x1)
            _gate_span(h2[y], par, gate, x0, x1)
        row = packed[y]
        for u in range(gw.shape[0]):  # 8 bytes 0/1 -> 8 bits (bytes outside the runs: stale)
            row[u] = np.uint8((gw[u] * magic) >> top)
    res = np.zeros((2, th, ra // 8), np.uint64)
    one = np.uint64(1)
    for i in range(n):
        w, h, k, nw, a = width[i], height[i], wins[i, 7], nws[i], lay[i, 0]
        A = np.zeros(h * nw, np.uint64)  # the window's gate, packed rows of nw words
        sh = np.uint64(a & 63)
        for y in range(h):
            row = bits[y]
            for j in range(nw):
                b0 = 64 * j
                if b0 >= w:
                    break
                q = (a + b0) >> 6
                word = row[q] >> sh
                if sh:
                    word |= row[q + 1] << (np.uint64(64) - sh)
                if w - b0 < 64:  # its neighbour's pixels off
                    word &= (one << np.uint64(w - b0)) - one
                A[y * nw + j] = word
        kept = fns_bits(A, h, L) if L > 0 else A
        c0 = lay[i, 1] // 8
        _unpack(kept, h, nw, lut, res[0], c0)
        if k:
            _unpack(_opening(kept, h, nw, k, a == 0, th, halves), h, nw, lut, res[1], c0)
    return tile, hsv, res.view(np.uint8), lay


@kernel
def _opening(kept: np.ndarray, h: int, nw: int, k: int, first: bool, th: int,
             halves: np.ndarray) -> np.ndarray:  # pragma: no cover (compiled)
    """The window's mask ``kept`` (h nw,) uint64 (packed rows of nw words) opened by the
    k x k ellipse, dilated by the 3 x 3 one and and-ed with the mask, packed alike; first:
    the window is the tile's first (its left border reads 255); th: the tile's height.

    The morphology works in the window padded by r = k // 2 bits and rows each side (bit
    x + r is pixel x), the padding set as the module docstring says, each step one loop
    over the flat rows: a shift by (dx, dy) is dy rows of words plus a move by dx bits.
    Moves carry bits across a row's end only from or into bits no pixel of the window
    reads: a row's words hold at least 2 r spare bits."""
    ones = ~np.uint64(0)
    r = k // 2
    n = h * nw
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
        elif first:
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
    return e


@kernel
def _row_step(p: np.ndarray, q: np.ndarray, erode: bool, first: bool) -> None:  # pragma: no cover
    """q = p (flat packed rows) eroded (or dilated) along rows by one more column each
    side, from -(s-1)..s-1 to -s..s: q(x) = p(x - 1) op p(x + 1), op p(x) too for the first
    step. Bits moved across a row's end are of no pixel's concern (see _opening)."""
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

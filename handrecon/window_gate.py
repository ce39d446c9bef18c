"""Colour gate and forward neighbour search of every marker's search window, both views,
in one pass.

Tracking touches only small windows (40-50 px square at 45 cm, ten per stereo pair), and
an OpenCV call on such a window costs its fixed overhead (~7 us for ``cvtColor``), not
its pixels. So the windows are copied side by side into one tile image and converted to
HSV once, each is gated by its marker's HSV boxes, and the gated windows are stacked as
bit planes of one small canvas (marker k of view v on bit 8 v + k) for a single forward
neighbour search. Every step is per pixel (HSV, the gate) or per bit plane (the neighbour
search), so each window's mask is exactly what treating it on its own gives; the spur
opening runs once per opening size over the strip (the columns of its windows), where zero
columns between the windows keep them apart.

The canvas is built as the neighbour search's padded flat buffer
(:func:`segment.forward_neighbour_flat`), so the search runs on it without a copy.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .segment import forward_neighbour_flat

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 px, end exclusive

_GAP = 4  # zero columns between windows in the strip: no morphology reaches across


@dataclass
class GatedWindow:
    """One marker's window, views into shared strips: mask (h, w) uint8 0/255 after the
    neighbour search; clean, the same with thin spurs opened away (the marker's blob
    outline restored, see :func:`gate_windows`); hsv (h, w, 3) uint8 of the same pixels;
    the BGR pixels are ``tile[:h, col:col + w]``."""

    mask: np.ndarray
    clean: np.ndarray
    hsv: np.ndarray
    tile: np.ndarray  # (th, tw, 3) uint8 BGR: every window of the call, side by side
    col: int  # this window's first column in ``tile`` (its rows start at 0)


def gate_windows(views: list[tuple[np.ndarray, list[tuple[int, list, Box | None, int]]]],
                 min_extent: int) -> list[list[GatedWindow | None]]:
    """Gate the windows of up to two views.

    views: per view (bgr (H, W, 3) uint8, [(bit, hsv_boxes, box or None, k), ...]): the
    window's marker, its bit plane (0-7) and its colour gate as HSV boxes (see
    :func:`segment.hsv_boxes`); k the size of the elliptic opening that cuts spurs (thin
    stripes of the marker's colour touching it) off its mask, 0 for none. After the
    opening, pixels of the mask next to what survived are put back: the opening alone would
    nibble the disc's outline, and the outline is what the centre estimate rests on.
    Returns per view, per window, a :class:`GatedWindow` (None where the box was None).
    """
    if len(views) > 2:
        raise ValueError("at most two views share a 16-bit canvas")
    # A marker's windows side by side (left then right): one inRange covers both.
    items = sorted((bit, v, hb, box, k, i) for v, (_, ws) in enumerate(views)
                   for i, (bit, hb, box, k) in enumerate(ws) if box is not None)
    out: list[list[GatedWindow | None]] = [[None] * len(ws) for _, ws in views]
    if not items:
        return out
    widths = [it[3][2] - it[3][0] for it in items]
    heights = [it[3][3] - it[3][1] for it in items]
    offs, a = [], 0
    for w in widths:
        offs.append(a)
        a += w + _GAP
    th, tw = max(heights), a
    tile = np.empty((th, tw, 3), np.uint8)  # gaps and rows below a short window: never used
    for (_, v, _, (x0, y0, x1, y1), _, _), a, w, h in zip(items, offs, widths, heights):
        tile[:h, a:a + w] = views[v][0][y0:y1, x0:x1]
    hsv = cv2.cvtColor(tile, cv2.COLOR_BGR2HSV)
    # Both views' windows on one canvas: view v's markers on byte v of a 16-bit pixel, laid
    # out as the neighbour search's flat buffer (L zero columns end each row, L + 1 zero
    # rows follow; see segment.forward_neighbour_flat).
    L = max(int(min_extent), 0)
    cw = max(widths) + L
    nc = th * cw
    planes = [np.zeros((th, cw), np.uint8) for _ in views]
    bits = np.zeros(tw, np.uint16)  # per strip column: the one bit its window keeps
    j = 0
    while j < len(items):
        e = j + 1
        while e < len(items) and items[e][0] == items[j][0] and items[e][2] == items[j][2]:
            e += 1
        a0, hh = offs[j], max(heights[j:e])
        span = hsv[:hh, a0:offs[e - 1] + widths[e - 1]]
        hb = items[j][2]
        m = cv2.inRange(span, *hb[0])
        for lo, hi in hb[1:]:
            m |= cv2.inRange(span, lo, hi)
        m &= np.uint8(1 << items[j][0])
        for (bit, v, _, _, _, _), a, w, h in zip(items[j:e], offs[j:e], widths[j:e], heights[j:e]):
            planes[v][:h, :w] |= m[:h, a - a0:a - a0 + w]
            bits[a:a + w] = 1 << (bit + 8 * v)
        j = e
    buf = np.zeros((th + L + 1) * cw, np.uint16)
    if len(planes) > 1:  # interleaved bytes, little-endian: view 0 the low byte
        dst = buf[:nc].view(np.uint8).reshape(th, cw, 2)
        got = cv2.merge(planes, dst=dst)
        if got.ctypes.data != dst.ctypes.data:  # (OpenCV wrote elsewhere)
            dst[...] = got
    else:
        buf[:nc] = planes[0].ravel()
    clean = (forward_neighbour_flat(buf, nc, cw, L) if L > 0 else buf[:nc]).reshape(th, cw)
    strip16 = np.zeros((th, tw), np.uint16)
    for a, w, h in zip(offs, widths, heights):
        strip16[:h, a:a + w] = clean[:h, :w]
    strip16 &= bits
    strip = cv2.compare(strip16, 0, cv2.CMP_GT)
    # Each opening on the columns from its first window to its last only, from the _GAP
    # zero columns before the first (or the strip's left edge) to the end of the last's:
    # no pixel of those windows reads further (3 px at most for erosion, 3 more for
    # dilation, 1 for the last one, all in zero columns), so they get what the opening of
    # the whole strip gives them. (The windows keep their order: a window's column in the
    # tile is where limb_centres' float32 start points are rounded.)
    spans: dict[int, list[int]] = {}
    for it, a, w in zip(items, offs, widths):
        if it[4]:
            sp = spans.setdefault(it[4], [max(a - _GAP, 0), 0])
            sp[1] = a + w + _GAP
    opened = {}
    for k, (c0, c1) in spans.items():
        sub = strip[:, c0:c1]
        core = cv2.morphologyEx(sub, cv2.MORPH_OPEN, _ellipse(k))
        opened[k] = (cv2.bitwise_and(cv2.dilate(core, _ellipse(3)), sub), c0)
    for (_, v, _, _, ks, i), a, w, h in zip(items, offs, widths, heights):
        m = strip[:h, a:a + w]
        if ks:
            o, c0 = opened[ks]
            c = o[:h, a - c0:a - c0 + w]
        else:
            c = m
        out[v][i] = GatedWindow(m, c, hsv[:h, a:a + w], tile, a)
    return out


_ELLIPSES: dict[int, np.ndarray] = {}


def _ellipse(k: int) -> np.ndarray:
    e = _ELLIPSES.get(k)
    if e is None:
        e = _ELLIPSES[k] = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    return e

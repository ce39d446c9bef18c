"""Marker candidates beyond the search windows: compact blobs of a marker's colour in a
region of one raw view (the first frame, re-acquisition of a lost marker).

The region is gated (HSV boxes + forward neighbour search, :mod:`.segment`), opened with
an ellipse (which cuts thin look-alikes such as stripes and cables touching a marker), and
its connected blobs kept when compact; inside elongated blobs, marker-sized discs at
distance-transform peaks. Large regions are first gated at half or quarter resolution,
only to find where the colours are; every candidate is then measured at full resolution
exactly as a full-resolution search would measure it (a blob's pixels all lie inside its
patch). Which candidate is the marker is not decided here: the tracker pairs candidates
across the views and labels them with the hand (:mod:`handrecon.tracking`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from handrecon.core.jit import kernel
from handrecon.markers.colors import ColorModel
from handrecon.markers.search_scan import CTZ, coarse_patches, opened_patch, row_halves
from handrecon.markers.search_scan import warm_up as _warm_scan
from handrecon.markers.segment import (blob_stats, channel_luts, fns_bits, forward_neighbour_filter, gate_bits,
                                       ring_fraction, skin_mask, words_per_row)

MAX_CANDIDATES = 9  # per marker and region: more are look-alikes the labelling drops anyway
_COARSE_MIN_AREA = 140 * 140  # px: smaller boxes are searched at full resolution at once
_COARSE_MAX_BOXES = 24  # more colour patches than this: one full-resolution pass is cheaper
_KERNELS = {k: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) for k in (3, 5, 7)}
_HALVES = {k: row_halves(se) for k, se in _KERNELS.items()}  # the same ellipses for the kernels


@dataclass
class Candidate:
    """A compact blob of a marker's colour: centroid (x, y) px, area px, bbox (x, y, w, h)."""

    uv: np.ndarray
    area: float
    bbox: tuple[int, int, int, int]
    skin: float = 0.0  # fraction of skin pixels around it (markers sit on fingertips)

    @property
    def radius(self) -> float:
        return math.sqrt(self.area / math.pi)


def find_candidates(bgr: np.ndarray, model: ColorModel, names: list[str], lut: np.ndarray | None = None,
                    region: tuple[int, int, int, int] | None = None,
                    kernel_size: int | None = None, coarse: bool = True,
                    coarse_step: int = 2, max_n: int = MAX_CANDIDATES,
                    min_extent: int = 2, radius: tuple[float, float] | None = None,
                    skin: bool = True) -> dict[str, list[Candidate]]:
    """Compact blobs per marker name in the whole image or ``region`` (x, y, w, h) of a
    raw (H, W, 3) uint8 BGR image; largest first, at most ``max_n`` per marker, each with
    its skin surround (``skin``; without it ``Candidate.skin`` stays 0: measuring it costs
    ~50 us a candidate, and only the start-up's layout uses it). ``min_extent``: the
    forward neighbour search's L (px); ``radius``: (lo, hi) px, the radii a marker may
    have here (blobs outside it are dropped before the ``max_n`` largest are kept: a
    background of its colour in many large pieces must not crowd the marker out).

    Large areas are first gated at half resolution (a quarter of the HSV conversion and
    look-up work, the expensive part of a whole-image search) only to find where any of
    the markers' colours are; each such patch, grown a few pixels, is then searched at
    full resolution, so every candidate is measured exactly as a full-resolution search
    would (a blob's pixels all lie inside its patch)."""
    lut = channel_luts([model[n] for n in model.all_names()]) if lut is None else lut
    if coarse:
        rx, ry, rw, rh = region if region is not None else (0, 0, bgr.shape[1], bgr.shape[0])
        if rw * rh >= _COARSE_MIN_AREA:
            k = kernel_size or (5 if bgr.shape[1] >= 480 else 3)
            boxes = _colour_patches(bgr[ry:ry + rh, rx:rx + rw], model, names, lut,
                                    pad=k + coarse_step + 1, step=coarse_step,
                                    origin=(bgr, rx, ry) if min(rx, ry) >= 0 and bgr.flags.c_contiguous else None)
            if boxes is not None:
                merged: dict[str, list[Candidate]] = {n: [] for n in names}
                for bx, by, bw, bh in boxes:
                    part = find_candidates(bgr, model, names, lut, (rx + bx, ry + by, bw, bh), k, False,
                                           max_n=max_n, min_extent=min_extent, radius=radius, skin=skin)
                    for n, cs in part.items():
                        merged[n].extend(cs)
                for n in names:
                    merged[n].sort(key=lambda c: -c.area)
                    del merged[n][max_n:]
                return merged
    if kernel_size is None:
        # The opening's size follows the camera's resolution, not the searched box's.
        kernel_size = 5 if bgr.shape[1] >= 480 else 3
    L = min_extent if min_extent > 2 else 0
    if region is not None:
        rx, ry, rw, rh = region
        if rw < 2 or rh < 2:
            return {n: [] for n in names}
        if len(names) == 1 and not L and not skin and min(rx, ry) >= 0 and bgr.flags.c_contiguous:
            # A lost marker's search patch: gate, opening and labelling in one compiled call.
            return {names[0]: _scanned_blobs(bgr, region, lut, model.all_names().index(names[0]), kernel_size,
                                             max_n, radius)}
        out = find_candidates(bgr[ry:ry + rh, rx:rx + rw], model, names, lut, None, kernel_size, False,
                              max_n=max_n, min_extent=min_extent, radius=radius, skin=skin)
        for cs in out.values():
            for c in cs:
                c.uv = c.uv + (rx, ry)
                c.bbox = (c.bbox[0] + rx, c.bbox[1] + ry, c.bbox[2], c.bbox[3])
        return out
    all_names = model.all_names()
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    k = kernel_size
    # (L: the opening below keeps only pixels covered by a whole k x k disc of accepted
    # pixels, and every pixel of such a disc lies on a forward run of extent >= 2: for
    # L <= 2 the neighbour search would remove nothing the opening keeps, so it is skipped.)
    if len(names) == 1:  # a lost marker's search: its one plane in one compiled pass
        masks = [plane_mask(hsv, lut, all_names.index(names[0]), L)]
    else:
        bits = gate_bits(hsv, lut)
        want = 0
        for n in names:
            want |= 1 << all_names.index(n)
        bits &= np.uint8(want)
        clean = forward_neighbour_filter(bits, L) if L else bits
        masks = [cv2.compare(clean & np.uint8(1 << all_names.index(n)), 0, cv2.CMP_GT) for n in names]
    out: dict[str, list[Candidate]] = {}
    kernel = _KERNELS[k]
    for n, mask in zip(names, masks):
        # Opening cuts thin look-alikes (stripes, cables) that touch a marker and would
        # make its blob elongated; marker discs are many times wider than the kernel.
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
        cs = blobs(mask, max_n, min_area=8, radius=radius,
                   min_disc_r=max(3.0, 0.9 * k))
        if skin:
            for c in cs:
                c.skin = _skin_around(hsv, c.uv, c.radius)
        out[n] = cs
    return out


def _colour_patches(bgr: np.ndarray, model: ColorModel, names: list[str], lut: np.ndarray,
                    pad: int, step: int = 2, origin: tuple[np.ndarray, int, int] | None = None
                    ) -> list[tuple[int, int, int, int]] | None:
    """Disjoint boxes (x, y, w, h) in ``bgr``'s pixels around every patch of the named
    markers' colours, from a gate on every ``step``-th pixel (half or quarter resolution);
    None when there are too many patches. ``origin``: (the C-contiguous image ``bgr`` is
    a crop of, the crop's x, y px), which lets one marker's gate run compiled.

    The coarse gate is dilated before labelling so that nearby samples of one patch join;
    ``pad`` (px) covers the unsampled rows and columns at its edge.
    """
    H, W = bgr.shape[:2]
    # Sampled pixels, not averages: they gate exactly as at full resolution (no colours
    # blended with the background), and a marker disc that survives the later opening
    # always contains some of them.
    all_names = model.all_names()
    if len(names) == 1 and origin is not None:  # one plane, compiled (search_scan)
        n, stats = coarse_patches(origin[0], int(origin[1]), int(origin[2]), W, H, step, _lut3(lut),
                                  all_names.index(names[0]), _HALVES[3], CTZ)
    else:
        small = _every(bgr, step)
        want = 0
        for nm in names:
            want |= 1 << all_names.index(nm)
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        if len(names) == 1:
            m = plane_mask(hsv, lut, all_names.index(names[0]), 0)
        else:
            m = cv2.compare(gate_bits(hsv, lut) & np.uint8(want), 0, cv2.CMP_GT)
        m = cv2.dilate(m, _KERNELS[3])
        n, _, stats, _ = blob_stats(m)
    boxes = []
    for x, y, w, h, a in stats[1:n].tolist():
        if a < 9:  # 3 x 3 after the dilation: not even one half-resolution pixel inside
            continue
        boxes.append([max(0, step * x - pad), max(0, step * y - pad),
                      min(W, step * (x + w) + pad), min(H, step * (y + h) + pad)])
    # Overlapping boxes are merged so that no blob is found twice (or cut in two).
    changed = True
    while changed and len(boxes) > 1:
        changed = False
        out = []
        for b in boxes:
            for o in out:
                if b[0] < o[2] and o[0] < b[2] and b[1] < o[3] and o[1] < b[3]:
                    o[0], o[1], o[2], o[3] = min(o[0], b[0]), min(o[1], b[1]), max(o[2], b[2]), max(o[3], b[3])
                    changed = True
                    break
            else:
                out.append(b)
        boxes = out
    if len(boxes) > _COARSE_MAX_BOXES:
        return None
    return [(x0, y0, x1 - x0, y1 - y0) for x0, y0, x1, y1 in boxes]


def plane_mask(hsv: np.ndarray, lut: np.ndarray, bit: int, L: int) -> np.ndarray:
    """(H, W) uint8 0/255: the pixels of an (H, W, 3) HSV image that marker ``bit``'s gate
    passes (``lut``: :func:`segment.channel_luts`), kept by the forward neighbour search
    of extent ``L`` (0: none). What ``gate_bits``, the search and ``compare`` give for the
    one plane, as one kernel (on a search patch those calls cost their overhead)."""
    h, w = hsv.shape[:2]
    out = np.empty((h, w), np.uint8)
    if h and w:
        _plane_kernel(np.ascontiguousarray(hsv), np.ascontiguousarray(lut.reshape(256, 3)), bit, L,
                      words_per_row(w, L), out)
    return out


@kernel
def _plane_kernel(hsv: np.ndarray, lut: np.ndarray, bit: int, L: int, nw: int,
                  out: np.ndarray) -> None:  # pragma: no cover (compiled)
    """out = 255 where bit ``bit`` of the three channels' LUT entries (256, 3) is set in
    all three, after :func:`segment.fns_bits` of extent L on the rows packed nw words
    each (L > 0), else 0."""
    h, w = out.shape
    b = np.uint8(1 << bit)
    if L == 0:
        for y in range(h):
            for x in range(w):
                on = lut[hsv[y, x, 0], 0] & lut[hsv[y, x, 1], 1] & lut[hsv[y, x, 2], 2] & b
                out[y, x] = 255 if on else 0
        return
    A = np.zeros(h * nw, np.uint64)
    for y in range(h):
        for x in range(w):
            if lut[hsv[y, x, 0], 0] & lut[hsv[y, x, 1], 1] & lut[hsv[y, x, 2], 2] & b:
                A[y * nw + x // 64] |= np.uint64(1) << np.uint64(x % 64)
    kept = fns_bits(A, h, L)
    for y in range(h):
        for x in range(w):
            out[y, x] = 255 if (kept[y * nw + x // 64] >> np.uint64(x % 64)) & np.uint64(1) else 0


def warm_up() -> None:
    """Compile, or load from the cache, the one-plane gate with the types the search passes."""
    hsv = np.zeros((4, 4, 3), np.uint8)
    lut = np.zeros((256, 1, 3), np.uint8)
    for L in (0, 3):
        plane_mask(hsv, lut, 0, L)
    _warm_scan()


def _every(bgr: np.ndarray, step: int) -> np.ndarray:
    """``bgr[::step, ::step]`` as a contiguous array. numpy copies a strided array of 3-byte
    pixels at ~7 ns a pixel (and OpenCV copies it so before converting it); OpenCV's
    nearest-neighbour resize takes exactly pixel ``step * i`` where the size is a multiple
    of ``step`` (its source index is floor(i * step)) at ~2 ns; the rows and columns
    beyond that multiple come from numpy."""
    H, W = bgr.shape[:2]
    h, w = H // step, W // step
    if h == 0 or w == 0:
        return np.ascontiguousarray(bgr[::step, ::step])
    out = np.empty((-(-H // step), -(-W // step)) + bgr.shape[2:], bgr.dtype)
    out[:h, :w] = cv2.resize(bgr[:step * h, :step * w], (w, h), interpolation=cv2.INTER_NEAREST)
    if w < out.shape[1]:
        out[:, w] = bgr[::step, step * w]
    if h < out.shape[0]:
        out[h, :] = bgr[step * h, ::step]
    return out


def _skin_around(hsv: np.ndarray, uv, r: float, outer: float = 2.6) -> float:
    """:func:`segment.ring_fraction` of the skin mask around uv, computing skin only in the
    ring's box (a whole-image skin mask costs ~1 ms at 640x480)."""
    H, W = hsv.shape[:2]
    x0, y0 = int(max(0, uv[0] - outer * r)), int(max(0, uv[1] - outer * r))
    x1, y1 = int(min(W, uv[0] + outer * r + 1)), int(min(H, uv[1] + outer * r + 1))
    if x1 <= x0 or y1 <= y0:
        return 0.0
    return ring_fraction(skin_mask(hsv[y0:y1, x0:x1]), (uv[0] - x0, uv[1] - y0), r, outer=outer)


def _scanned_blobs(bgr: np.ndarray, region: tuple[int, int, int, int], lut: np.ndarray, bit: int, k: int,
                   max_n: int, radius: tuple[float, float] | None) -> list[Candidate]:
    """:func:`find_candidates` of one marker (bit ``bit``) in ``region`` (x, y, w, h) of a
    C-contiguous raw BGR image, without the neighbour search or the skin: its gate, the
    opening and the labelling by :func:`.search_scan.opened_patch`, the blobs judged as
    :func:`blobs` judges them, in the image's pixels."""
    rx, ry, rw, rh = (int(c) for c in region)
    rw, rh = min(rw, bgr.shape[1] - rx), min(rh, bgr.shape[0] - ry)  # as a crop of the image clips it
    n, lab, stats, cents, (bx, by, _, _) = opened_patch(bgr, rx, ry, rw, rh, _lut3(lut), bit, _HALVES[k], CTZ)
    cs = _judged(n, lab, stats, cents, bx, by, max_n, 8, max(3.0, 0.9 * k), radius)
    for c in cs:  # (the same float steps as the crop's search moved to the image)
        c.uv = c.uv + (rx, ry)
        c.bbox = (c.bbox[0] + rx, c.bbox[1] + ry, c.bbox[2], c.bbox[3])
    return cs


def _lut3(lut: np.ndarray) -> np.ndarray:
    """The (256, 1, 3) channel LUT as the (256, 3) C-order array the kernels take."""
    return np.ascontiguousarray(lut.reshape(256, 3))


def blobs(mask: np.ndarray, max_n: int = 4, min_area: int = 8, min_disc_r: float = 3.5,
          radius: tuple[float, float] | None = None) -> list[Candidate]:
    """Marker-like blobs of a 0/255 mask: compact connected blobs (fill >= 0.45 of the box,
    aspect <= 2.2) as they are, and marker-sized discs inside the others (see
    :func:`_discs_in_blob`): a marker touched by a same-coloured stripe or cable makes one
    elongated blob whose marker part is still a disc. ``min_disc_r`` (px): the smallest
    inscribed radius taken as a disc (a stripe the opening let through is thinner)."""
    # Label only the box holding the mask's pixels: labelling costs per pixel of the image.
    bx, by, bw, bh = cv2.boundingRect(mask)
    if bw == 0 or bh == 0:
        return []
    n, lab, stats, cents = blob_stats(mask[by:by + bh, bx:bx + bw])
    return _judged(n, lab, stats, cents, bx, by, max_n, min_area, min_disc_r, radius)


def _judged(n: int, lab: np.ndarray, stats: np.ndarray, cents: np.ndarray, bx: int, by: int, max_n: int,
            min_area: int, min_disc_r: float, radius: tuple[float, float] | None) -> list[Candidate]:
    """:func:`blobs` on a labelling of the mask's box at (bx, by) px (n labels with the
    background, (h, w) labels, (n, 5) stats, (n, 2) centroids, as OpenCV gives them)."""
    cands = []
    for i in range(1, n):
        x, y, w, h, a = stats[i].tolist()
        if a < min_area:
            continue
        if a < 0.45 * w * h or max(w, h) > 2.2 * min(w, h):
            if a >= math.pi * min_disc_r ** 2:
                cands.extend(_discs_in_blob(lab[y:y + h, x:x + w] == i, bx + x, by + y, min_disc_r, min_area))
            continue
        cands.append(Candidate(np.array(cents[i], float) + (bx, by), float(a), (bx + x, by + y, w, h)))
    if radius is not None:
        cands = [c for c in cands if radius[0] <= c.radius <= radius[1]]
    cands.sort(key=lambda c: -c.area)
    return cands[:max_n]


def _discs_in_blob(blob: np.ndarray, x0: int, y0: int, min_r: float, min_area: int,
                   max_discs: int = 2) -> list[Candidate]:
    """Marker-sized discs inside one non-compact blob ((h, w) bool crop at x0, y0 px).

    Peaks of the distance transform are the centres of the largest inscribed discs: a
    3-5 px stripe peaks at ~2 px, a marker disc at its radius. Around a peak of inscribed
    radius r the candidate is the blob's pixels within 1.4 (r + 0.5) (centroid and area)
    after an opening with a disc of diameter ~1.6 r, which removes the stripe's stub and
    keeps the marker's outline; the peak is kept only when the blob's pixels fill little
    of a ring at 1.6-2.0 (r + 0.5) around it (a disc with thin appendages, not a corner
    of a large same-coloured area).
    """
    m = np.zeros((blob.shape[0] + 2, blob.shape[1] + 2), np.uint8)
    m[1:-1, 1:-1] = blob
    dt = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    H, W = m.shape
    yy, xx = np.mgrid[0:H, 0:W]
    out = []
    opened = None
    for _ in range(max_discs):
        _, val, _, (px, py) = cv2.minMaxLoc(dt)
        if val < min_r:
            break
        r = val + 0.5
        if opened is None:
            ks = 2 * int(0.8 * r) + 1
            opened = cv2.morphologyEx(m, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (ks, ks)))
        d2 = (xx - px) ** 2 + (yy - py) ** 2
        dt[d2 <= (2.0 * r) ** 2] = 0  # the next peak must be another disc
        ring = (d2 >= (1.6 * r) ** 2) & (d2 <= (2.0 * r) ** 2)
        if ring.any() and float(m[ring].mean()) > 0.3:
            continue
        disc = (d2 <= (1.4 * r) ** 2) & (opened > 0)
        a = int(disc.sum())
        if a < min_area:
            continue
        cy, cx = np.nonzero(disc)
        uv = np.array([cx.mean() - 1 + x0, cy.mean() - 1 + y0])
        bx0, by0 = int(cx.min()) - 1 + x0, int(cy.min()) - 1 + y0
        out.append(Candidate(uv, float(a), (bx0, by0, int(cx.max() - cx.min()) + 1, int(cy.max() - cy.min()) + 1)))
    return out

"""Per-view detection inside search windows: gate, CAMSHIFT, the marker's blob, its centre.

Each marker with a position in a view gets a small window around its predicted centre.
All windows of both views are gated in one pass (:func:`handrecon.markers.window_gate.gate_windows`:
HSV boxes, forward neighbour search, spur opening); then in each window:

1. CAMSHIFT on the mask from the prediction (thesis 2.1.3.2.3);
2. the marker's blob is the connected component of CAMSHIFT's crop nearest the
   prediction (a look-alike touching the window does not pull it); the other sizeable
   components are kept as alternatives for the tracker's labelling;
3. its centre: the saturation-weighted centroid (1-3 in one compiled pass over the
   windows, :mod:`.window_blobs`), moved onto the ball's limb by colour
   unmixing (:mod:`.limb`, all windows of a pair in one batch), started from last frame's
   limb offset or from a circle fit of a partly hidden disc (:mod:`.circle_fit`).

A blob much larger than the marker is flagged ``merged`` (the marker runs into an object
of its own colour: colour cannot separate them), a crescent without a measurable limb
``doubtful``. Neither is a measurement of the ball's centre; which blob is the marker is
decided by the tracker in 3D, not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from handrecon.markers.blob_moments import saturation_sum, weighted_moments
from handrecon.markers.circle_fit import fit_circle
from handrecon.markers.colors import MarkerColor
from handrecon.markers.limb import MIN_BLOB_PX, limb_fit
from handrecon.markers.look import Template
from handrecon.markers.segment import blob_stats, hsv_boxes
from handrecon.markers.window_blobs import (MAX_PICK, NEED_CAMSHIFT, NEED_ORDER, OI_COLS, OI_PICK, start_window,
                                            weight_lut, window_blobs)
from handrecon.markers.window_gate import GatedWindow, box_table, gate_pass

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 px, end exclusive

# A whole disc that keeps its size is taken as whole without a circle fit this many
# frames: something coming in front takes pixels away, something touching it adds some.
_WHOLE_FOR = 30
# OpenCV's mean shift compares the squared integer shift with round(eps^2): eps 1 stops
# once the window stays put.
CAMSHIFT_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 1.0)


@dataclass(slots=True)
class ViewMarker:
    """What one marker's window following in one view remembers between frames.

    uv: (2,) raw px, its centre last frame (measured, or where it was predicted);
    vel: (vx, vy) px per frame; area: running blob area px while measured cleanly; missing:
    frames since its last clean measurement; the rest is the centre estimators' memory
    (circle-fit radius, last whole disc, last limb offset) and its kept look.
    """

    name: str
    bit: int
    uv: np.ndarray | None = None
    vel: tuple[float, float] = (0.0, 0.0)
    area: float = 0.0
    missing: int = 0
    window: tuple[int, int, int, int] = (0, 0, 0, 0)
    last_frame: int = -10**9  # frame of its last clean measurement
    r_fit: float | None = None  # radius px of recent circle fits
    fit_misses: int = 0
    whole: tuple[int, float] | None = None  # (frame, area px) of its last clearly whole disc
    limb_offset: tuple[float, float] | None = None  # px: last limb centre - its blob's centroid
    limb_frame: int = -1
    look: Template | None = None  # patch of the ball from a clean frame
    peer_area: float = 0.0  # its area in the other view where that one holds it cleanly
    # px: the ball's disc area at its predicted depth from its learnt size (0: unknown);
    # the reference a blob is judged merged against, when known.
    expect_area: float = 0.0

    @property
    def radius(self) -> float:
        """Its radius in px from the running area (at least 2 px)."""
        # max() as conditionals (the first of equal values, NaN kept as max keeps it): read
        # some thirty times a pair, and the builtin's call costs more than the arithmetic.
        a = self.area
        r = math.sqrt((1.0 if a < 1.0 else a) / math.pi)
        return r if r > 2.0 else 2.0

    @property
    def whole_area(self) -> float:
        """Its area when whole: the disc its learnt size gives at its predicted depth where
        known, else its own running area, or the other view's when larger (a marker coming
        out from behind a finger grows back to that)."""
        if self.expect_area > 0:
            return self.expect_area
        return self.area if self.area >= self.peer_area else self.peer_area


@dataclass(slots=True)
class Blob:
    """One measurement in one view.

    uv: (2,) raw px, the ball's centre (on the limb where ``limb``; None only inside
    :meth:`Detector.run`, between a blob's moments and its limb fit); centroid: (x, y) raw px
    of the saturation-weighted centroid; area: px; radius: px (the limb circle's where
    measured, else from the area, which a hidden part makes short); window: CAMSHIFT's
    (x, y, w, h) px; merged: ran into a look-alike of its colour; doubtful: a crescent
    with no measurable limb (no centre to trust).
    """

    uv: np.ndarray | None
    centroid: tuple[float, float]
    area: float
    radius: float
    window: tuple[int, int, int, int]
    merged: bool = False
    doubtful: bool = False
    limb: bool = False
    fitted: bool = False  # uv came from a circle fit (a partly hidden disc)
    found_by: str = "window"  # or "look", "search": how this view's measurement was made


@dataclass(slots=True)
class Window:
    """One marker's search in one view this frame: its box (x0, y0, x1, y1) raw px (None
    when empty), the predicted centre (x, y) raw px CAMSHIFT starts from, and the
    results: the marker's blob and the window's other sizeable blobs."""

    vm: ViewMarker
    box: Box | None
    start: tuple[float, float]
    blob: Blob | None = None
    others: list[Blob] = field(default_factory=list)
    # The blob's limb fit to come: (blobmask, tile, its limb.limb_fit row, the window's
    # column in the tile, corner x0, y0 raw px, start x, y raw px); see _take.
    _job: tuple | None = None


@dataclass
class DetectConfig:
    """Per-view detection settings (px unless noted).

    min_extent: forward neighbour search L; min_pixels / min_area_fraction: fewest pixels
    (absolute, and of the marker's running area) that count as the marker; open_spurs: cut
    thin same-coloured stripes off a blob; limb_centre: refine centres on the limb.
    """

    min_extent: int = 2
    min_pixels: int = 4
    # Under 30 % of its running size a blob is a sliver of a marker going behind
    # something, or a speck of its colour the window holds: its centre is not the marker's.
    min_area_fraction: float = 0.3
    open_spurs: bool = True
    limb_centre: bool = True


class Detector:
    """Window detection for the markers of one colour model (both views share it)."""

    def __init__(self, boxes: dict[str, list], sat_lo: dict[str, float], config: DetectConfig | None = None):
        self.cfg = config or DetectConfig()
        self._boxes = boxes  # name -> HSV boxes (segment.hsv_boxes)
        # The gate's per-marker boxes, made once: a marker's row in the table by name.
        self._gate_row = {n: i for i, n in enumerate(boxes)}
        self._box_table = box_table(list(boxes.values()))
        self._sat_lo = sat_lo  # name -> the colour model's saturation floor
        # The saturation weight tables (see _measure), per view and marker: the blob mean
        # each was made for (NaN: none yet) and the (256,) uint8 table.
        self._slot = {n: (2 * i, float(sat_lo[n])) for i, n in enumerate(boxes)}  # first slot, floor
        self._lut_ref = np.full(2 * len(boxes), np.nan)
        self._luts = np.zeros((2 * len(boxes), 256), np.uint8)

    @staticmethod
    def warm_up() -> None:
        """Compile, or load from numba's cache, the detection pass' kernels (gate, window
        blobs, limb fit) on a tiny scene with the array types tracking passes: a yellow
        ball in each of two windows, in two views."""
        bgr = np.full((48, 96, 3), (40, 60, 50), np.uint8)
        for cx in (24, 72):
            cv2.circle(bgr, (cx, 24), 9, (30, 200, 220), -1)
        boxes = hsv_boxes(MarkerColor("w", [0.0] * 16, [2, 3], (100, 255), 40))
        det = Detector({"a": boxes, "b": boxes}, {"a": 100.0, "b": 100.0})
        views = []
        for img in (bgr, bgr.copy()):
            vms = [ViewMarker("a", 0, area=250.0), ViewMarker("b", 1, area=250.0)]
            views.append((img, [Window(vms[0], (2, 2, 46, 46), (24.0, 24.0)),
                                Window(vms[1], (50, 2, 94, 46), (72.0, 24.0))]))
        det.run(views, 1)

    # ------------------------------------------------------------------ one frame

    def run(self, views: list[tuple[np.ndarray, list[Window]]], frame: int) -> None:
        """Detect in every window of one or two views: (raw (H, W, 3) uint8 BGR image, its
        windows). Fills each window's ``blob`` and ``others``."""
        gated = self._gate(views)
        self._measure([(w, g, w.start, v, bgr.shape) for v, ((bgr, ws), gs) in enumerate(zip(views, gated))
                       for w, g in zip(ws, gs) if g is not None], frame)
        # A marker that ran out of its window (it moved further than predicted) is measured
        # again in a window widened about the colour on the edge, the same frame.
        cut = [[w for w, g in zip(ws, gs) if self._ran_out(w, g, bgr.shape)] for (bgr, ws), gs in zip(views, gated)]
        if any(cut):
            again = self._gate([(bgr, c) for (bgr, _), c in zip(views, cut)])
            jobs = []
            for v, ((bgr, _), c, gs) in enumerate(zip(views, cut, again)):
                for w, g in zip(c, gs):
                    if g is not None:
                        x0, y0, x1, y1 = w.box
                        jobs.append((w, g, (0.5 * (x0 + x1), 0.5 * (y0 + y1)), v, bgr.shape))
            before = [(w.blob, w.others, w._job) for w, *_ in jobs]
            self._measure(jobs, frame)
            for (w, *_), b in zip(jobs, before):
                if b[0] is not None and (w.blob is None or w.blob.area <= b[0].area):
                    w.blob, w.others, w._job = b
        self._refine_on_limbs([w for _, ws in views for w in ws], frame)

    def _gate(self, views: list[tuple[np.ndarray, list[Window]]]) -> list[list[GatedWindow | None]]:
        """Gate every window of the views in one pass (:func:`window_gate.gate_pass`):
        per view, per window, its :class:`GatedWindow` (None where its box is None). The
        tile holds the windows by marker bit, then view (the layout the limb fit's
        rounding was made on)."""
        flat: list[int] = []  # the pass' rows, one flat list (numpy takes that faster)
        spurs, row = self.cfg.open_spurs, self._gate_row
        for v, (_, ws) in enumerate(views):
            for w in ws:
                if w.box is not None:
                    vm = w.vm
                    flat += (vm.bit, v, row[vm.name], *w.box, _opening(vm.area) if spurs else 0)
        if not flat:
            return [[None] * len(ws) for _, ws in views]
        gated = iter(gate_pass([bgr for bgr, _ in views], np.array(flat, np.int64).reshape(-1, 8),
                               self._box_table, self.cfg.min_extent))
        return [[None if w.box is None else next(gated) for w in ws] for _, ws in views]

    def _gate_items(self, ws: list[Window]) -> list[tuple[int, list, Box | None, int]]:
        """(bit, HSV boxes, box, opening size) per window, as :func:`window_gate.gate_windows`
        takes them (what :meth:`_gate` passes, in that function's terms)."""
        spurs = self.cfg.open_spurs
        return [(w.vm.bit, self._boxes[w.vm.name], w.box, _opening(w.vm.area) if spurs else 0) for w in ws]

    @staticmethod
    def _ran_out(w: Window, g: GatedWindow | None, shape) -> bool:
        """Whether the marker ran out of its window: nothing or under 70 % of it found,
        and marker colour on a window edge that is not the image's. The window is then
        widened in place (1.6x, centred on that colour; not held to any rectangle, which the
        marker may have left too). A blob cut at the edge was either refused (under 30 % of
        the marker) or measured off-centre."""
        vm, b = w.vm, w.blob
        if w.box is None or g is None or vm.area <= 0 or vm.missing > 0:
            return False
        if b is not None and (b.merged or b.area >= 0.7 * vm.area):
            return False
        H, W = shape[:2]
        m = g.mask
        x0, y0, x1, y1 = w.box
        if not ((x0 > 0 and m[:, 0].any()) or (y0 > 0 and m[0].any())
                or (x1 < W and m[:, -1].any()) or (y1 < H and m[-1].any())):
            return False
        mo = cv2.moments(m, True)
        if mo["m00"] <= 0:
            return False
        cx, cy = x0 + mo["m10"] / mo["m00"], y0 + mo["m01"] / mo["m00"]
        half = 0.8 * max(x1 - x0, y1 - y0)
        nb = clip_box(cx - half, cy - half, cx + half + 1, cy + half + 1, W, H)
        if nb[2] - nb[0] < 2 or nb[3] - nb[1] < 2:
            return False
        w.box = nb
        return True

    def _measure(self, jobs: list[tuple[Window, GatedWindow, tuple[float, float], int, tuple]],
                 frame: int) -> None:
        """CAMSHIFT from each job's start (x, y) raw px, then the marker's blob and centre
        (jobs: window, its gated window, start, view, image shape; all of one gate call).

        CAMSHIFT (thesis 2.1.3.2.3, from a window of 1.6 radii + 1 px about the start),
        the blob choice and the moments of all windows run in one compiled pass
        (:mod:`.window_blobs`), OpenCV answering the rare windows it returns for. The
        centroid weights each pixel by its saturation, ramping from the model's lower bound
        to the blob's mean: edge pixels, part marker and part background, count in
        proportion (a binary mask loses more of the shaded side than of the lit side).
        """
        if not jobs:
            return
        cfg, g0, slots = self.cfg, jobs[0][1], self._slot
        min_px, min_frac = cfg.min_pixels, cfg.min_area_fraction
        iw, fw = [], []
        for w, g, start, v, _ in jobs:
            vm = w.vm
            slot, lo = slots[vm.name]
            a = vm.area
            iw.append((g.mcol, int(g.opened), g.col, g.w, g.h, slot + v, 0, 0, 0, 0, 0))
            fw.append((start[0] - w.box[0], start[1] - w.box[1], max(min_px, min_frac * a), a, lo, vm.radius))
        n = len(jobs)
        th, tw = g0.tile.shape[:2]
        blobmask = np.zeros((th, tw), np.uint8)
        oi = np.empty((n, OI_COLS), np.int64)
        of = np.zeros((n, 3 * MAX_PICK))
        lut0 = np.empty((n, 256), np.uint8)
        iw_a, fw_a = np.array(iw, np.int64), np.array(fw, np.float64)
        hsv = g0.hsv_tile.reshape(th, 3 * tw)
        i = 0
        while i < n:
            i, why = window_blobs(g0.planes, hsv, iw_a, fw_a, self._lut_ref, self._luts, i, blobmask, oi, of, lut0)
            if why == NEED_CAMSHIFT:  # OpenCV's window, where rounding could go either way
                g, r = jobs[i][1], iw_a[i]
                try:
                    _, win = cv2.CamShift(g.mask, start_window(*fw[i][:2], fw[i][5], g.w, g.h),
                                          CAMSHIFT_CRITERIA)
                except cv2.error:
                    win = (0, 0, 0, 0)
                r[6:11] = (*win, 1)
            elif why == NEED_ORDER:
                self._measure_tied(jobs[i], iw_a[i].tolist(), fw[i], blobmask, oi[i], of[i], lut0[i])
                i += 1
        for j, ((w, g, _, _, shape), ri, rf, o, f) in enumerate(zip(jobs, iw_a.tolist(), fw, oi.tolist(), of.tolist())):
            self._take(w, g, shape, ri, rf, o, f, lut0, j, blobmask, frame)

    def _measure_tied(self, job: tuple, iw: tuple, fw: tuple, blobmask: np.ndarray, o: np.ndarray,
                      f: np.ndarray, lut0: np.ndarray) -> None:
        """window_blobs' step for one window whose candidates tie on their sort key, by
        OpenCV's labelling (whose order breaks the tie): o, f, lut0 its rows, filled."""
        w, g = job[0], job[1]
        _, _, a, wd, h, slot, cx, cy, cw, ch, _ = iw
        cx0, cy0 = max(cx - 2, 0), max(cy - 2, 0)
        cx1, cy1 = min(cx + cw + 2, wd), min(cy + ch + 2, h)
        picked = self._pick_blobs(w.vm, g.clean[cy0:cy1, cx0:cx1], (fw[0] - cx0, fw[1] - cy0))
        sat = g.hsv[cy0:cy1, cx0:cx1, 1]
        o[:] = 0
        o[:OI_PICK] = (len(picked), cx0, cy0, cx1, cy1)
        for k, (sel8, stats) in enumerate(picked):
            o[OI_PICK + 5 * k:OI_PICK + 5 * k + 5] = stats
            ref = saturation_sum(sel8, sat) / float(stats[4])
            r0 = self._lut_ref[slot]
            if not (r0 == r0 and abs(r0 - ref) < 4):
                weight_lut(fw[4], ref, self._luts[slot])
                self._lut_ref[slot] = ref
            f[3 * k:3 * k + 3] = weighted_moments(sel8, sat, self._luts[slot])
            if k == 0:
                lut0[:] = self._luts[slot]
                blobmask[cy0:cy1, a + cx0:a + cx1][sel8 > 0] = 255

    def _take(self, w: Window, g: GatedWindow, shape: tuple, iw: list, fw: tuple, o: list, f: list,
              luts: np.ndarray, j: int, blobmask: np.ndarray, frame: int) -> None:
        """The window's blobs from the compiled pass' rows o (ints) and f (moments): the
        marker's, judged merged or not, its centre before the limb fit (last frame's limb
        centre moved with the centroid, else the circle fit of a partly hidden disc, else
        the centroid), and the others (their centroids). luts[j]: the marker's blob's weight
        table. A blob left to the limb fit gets its ``uv`` there."""
        w.blob, w.others, w._job = None, [], None
        if o[0] == 0:
            return
        vm = w.vm
        x0, y0 = w.box[0], w.box[1]
        col, wd, h = iw[2], iw[3], iw[4]
        cx0, cy0, cx1, cy1 = o[1:5]
        window = (x0 + iw[6], y0 + iw[7], iw[8], iw[9])
        ox, oy = x0 + cx0, y0 + cy0
        for k in range(o[0]):
            m00 = f[3 * k]
            if m00 <= 0:
                continue
            q = OI_PICK + 5 * k
            area = float(o[q + 4])
            cen = (ox + f[3 * k + 1] / m00, oy + f[3 * k + 2] / m00)
            if k > 0:  # an alternative: its centroid is enough to judge it by
                w.others.append(Blob(np.array(cen), cen, area, math.sqrt(area / math.pi), window))
                continue
            bx, by, bw, bh = o[q] + cx0, o[q + 1] + cy0, o[q + 2], o[q + 3]  # in window coordinates
            H_img, W_img = shape[:2]
            at_edge = ((bx == 0 and x0 > 0) or (by == 0 and y0 > 0)
                       or (bx + bw == wd and x0 + wd < W_img) or (by + bh == h and y0 + h < H_img))
            ref = vm.whole_area
            if ref > 0 and (area > max(1.8 * ref, ref + 25) or (at_edge and area > 1.5 * ref)):
                sel8 = blobmask[cy0:cy1, col + cx0:col + cx1]
                sat = g.hsv[cy0:cy1, cx0:cx1, 1]
                uv = self._disc_mean_shift(g, sel8, sat, luts[j], cx0, cy0, cy1, cx1, fw[0], fw[1], vm.radius, x0, y0)
                w.blob = Blob(uv, cen, area, vm.radius, window, merged=True)
                continue
            u, v, fitted = cen[0], cen[1], False
            if self.cfg.limb_centre and vm.limb_offset is not None and vm.limb_frame == frame - 1:
                # The limb fit needs a start near the ball's centre; last frame's centre
                # moved with the blob is one (the offset from the centroid changes slowly).
                u, v = cen[0] + vm.limb_offset[0], cen[1] + vm.limb_offset[1]
            else:
                c = self._circle_centre(vm, blobmask[cy0:cy1, col + cx0:col + cx1], area, frame)
                if c is not None:
                    u, v, fitted = ox + c[0], oy + c[1], True
            if self.cfg.limb_centre:
                w.blob = Blob(None, cen, area, math.sqrt(area / math.pi), window, fitted=fitted)
                # In the tile: the window's corner (x0, y0) is at (col, 0), and its part of the
                # blob mask holds its blob alone, whose box bounds the mask there.
                row = (col, 0, col + wd - 1, h - 1, u - x0 + col, v - y0, area,
                       col + bx, by, col + bx + bw - 1, by + bh - 1)
                w._job = (blobmask, g.tile, row, col, x0, y0, u, v)
            else:
                w.blob = Blob(np.array((u, v)), cen, area, math.sqrt(area / math.pi), window, fitted=fitted)

    @staticmethod
    def _disc_mean_shift(g, sel8, sat, lut, cx0, cy0, cy1, cx1, px, py, rad, x0, y0) -> np.ndarray:
        """Mean shift of a marker-sized disc on the saturation weights from the prediction:
        a usable estimate (raw px) of where a merged marker is, never a measurement."""
        wgt = cv2.LUT(cv2.bitwise_and(sat, sel8), lut).astype(np.float32)
        yy, xx = np.mgrid[0:cy1 - cy0, 0:cx1 - cx0].astype(np.float32)
        c = np.array((px - cx0, py - cy0))
        for _ in range(3):
            disc = ((xx - c[0]) ** 2 + (yy - c[1]) ** 2) <= (1.15 * rad) ** 2
            ww = wgt * disc
            s = ww.sum()
            if s <= 0:
                break
            c = np.array([(ww * xx).sum() / s, (ww * yy).sum() / s])
        return np.array([x0 + cx0 + c[0], y0 + cy0 + c[1]])

    def _pick_blobs(self, vm: ViewMarker, sub: np.ndarray, pc: tuple[float, float]) -> list:
        """The connected blobs of CAMSHIFT's crop that may be the marker: [(mask (h, w)
        uint8 0/255, (x, y, w, h, area) px in the crop)], the one nearest the prediction
        ``pc`` first. Blobs under ``need`` pixels are noise.

        Most crops hold the marker alone: a bare labelling says so for less than the
        labelling with statistics (1.5 vs 4.7 us)."""
        need = max(self.cfg.min_pixels, self.cfg.min_area_fraction * vm.area)
        n, _ = cv2.connectedComponents(sub, connectivity=8)
        if n <= 1:
            return []
        if n == 2:
            area = cv2.countNonZero(sub)
            return [] if area < need else [(sub, (*cv2.boundingRect(sub), area))]
        n, lab, stats, cents = blob_stats(sub)
        areas = stats[1:, cv2.CC_STAT_AREA]
        ok = np.nonzero(areas >= need)[0]
        if len(ok) == 0:
            return []
        if len(ok) > 1 and vm.area > 0:
            big = ok[areas[ok] >= 0.25 * vm.area]
            ok = big if len(big) else ok
            cxy = cents[1 + ok] - pc
            order = ok[np.argsort(np.hypot(cxy[:, 0], cxy[:, 1]))]
        else:
            order = ok[np.argsort(-areas[ok])]
        return [(cv2.compare(lab, 1 + int(i), cv2.CMP_EQ), stats[1 + int(i)].tolist()) for i in order[:3]]

    @staticmethod
    def _circle_centre(vm: ViewMarker, blob: np.ndarray, area: float, frame: int) -> tuple[float, float] | None:
        """The ball's centre from a circle fit when its disc is partly hidden, else None
        (the weighted centroid stands). A disc found clearly whole within the last second
        that has kept its size since is still whole, which spares the fit for a quarter to
        a third of the blobs."""
        if area < math.pi * 4.0 ** 2:  # too small for an outline worth fitting
            return None
        wh = vm.whole
        if wh is not None and frame - wh[0] < _WHOLE_FOR and 0.98 <= area / wh[1] <= 1.06:
            return None
        fit = fit_circle(blob, vm.r_fit)
        if fit is None:
            vm.fit_misses += 1
            if vm.fit_misses > 10:  # the prior may be stale (the hand moved in depth)
                vm.r_fit = None
            return None
        cx, cy, r = fit
        vm.fit_misses = 0
        vm.r_fit = r if vm.r_fit is None else 0.8 * vm.r_fit + 0.2 * r
        disc = math.pi * (r + 0.5) ** 2
        vm.whole = (frame, area) if area >= 0.96 * disc else None
        return (cx, cy) if area < 0.92 * disc else None

    def _refine_on_limbs(self, windows: list[Window], frame: int) -> None:
        """Move each window blob's centre onto its ball's limb (:func:`limb.limb_fit`), all
        windows of a gate call in one batch; the limb radius becomes the blob's radius. A
        blob without a limb keeps its start as centre."""
        groups: dict[int, list[Window]] = {}  # one batch per gate call (its tile and blob mask)
        for w in windows:
            if w._job is not None:
                groups.setdefault(id(w._job[0]), []).append(w)
        for group in groups.values():
            mask, tile = group[0]._job[:2]
            rows = [w._job[2] for w in group if w._job[2][6] >= MIN_BLOB_PX]
            fits = iter(limb_fit(tile, mask, np.array(rows, np.float64)).tolist() if rows else ())
            for w in group:
                _, _, row, col, x0, y0, u, v = w._job
                b, vm = w.blob, w.vm
                c = next(fits) if row[6] >= MIN_BLOB_PX else None
                whole = vm.whole_area
                if c is not None and c[2] == c[2] and not c[2] * c[2] < 0.55 * whole / math.pi:
                    x, y = c[0] - col + x0, c[1] + y0
                    b.uv = np.array((x, y))
                    b.radius, b.limb = c[2], True
                    vm.limb_offset, vm.limb_frame = (x - b.centroid[0], y - b.centroid[1]), frame
                    continue
                # Refused, or a circle through a sliver's own edges (r < 0.75 of the ball's).
                b.uv = np.array((u, v))
                vm.limb_offset = None
                # Without a limb, a blob under 55 % of the ball has no centre to trust
                # (a crescent beside whatever hides the rest).
                b.doubtful = b.area < 0.55 * whole


def _opening(area: float) -> int:
    """The size px of the opening that cuts spurs off a marker's mask, from its running
    area px (``ViewMarker.radius``, whose 2 px floor lies below both steps): it grows with
    the marker (a thin stripe must be cut, the disc kept); 0 while its size is unknown."""
    if not area > 0:
        return 0
    r = math.sqrt((area if area > 1.0 else 1.0) / math.pi)
    return 3 if r < 6 else 5 if r < 9 else 7


def clip_box(x0: float, y0: float, x1: float, y1: float, W: int, H: int) -> Box:
    """(x0, y0, x1, y1) clipped to a W x H image, as ints (x1, y1 exclusive, rounded up)."""
    return max(0, int(x0)), max(0, int(y0)), min(W, int(math.ceil(x1))), min(H, int(math.ceil(y1)))

"""The former per-window detection (OpenCV and numpy calls window by window), kept as the
reference the compiled detection pass (handrecon.markers.window_blobs) is compared with:
verbatim from handrecon.markers.detect before that pass but for names (its run, CAMSHIFT
step, weight tables and limb batch; the unchanged steps, the blob choice among them, are
inherited)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from handrecon.markers.blob_moments import saturation_sum, weighted_moments
from handrecon.markers.detect import CAMSHIFT_CRITERIA, Blob, Detector, Window
from handrecon.markers.limb import limb_centres
from handrecon.markers.window_gate import GatedWindow, gate_windows


@dataclass(slots=True)
class _Job:
    g: GatedWindow
    blob: np.ndarray
    bx: int
    by: int
    x0: int
    y0: int


class ReferenceDetector(Detector):
    """Detector as it was: cv2.CamShift, cv2 labelling and numpy per window."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self._wlut = {}

    def run(self, views: list[tuple[np.ndarray, list[Window]]], frame: int) -> None:
        """Detect in every window of one or two views: (raw (H, W, 3) uint8 BGR image, its
        windows). Fills each window's ``blob`` and ``others``."""
        L = self.cfg.min_extent
        gated = gate_windows([(bgr, self._gate_items(ws)) for bgr, ws in views], L)
        for v, ((bgr, ws), gs) in enumerate(zip(views, gated)):
            H, W = bgr.shape[:2]
            for w, g in zip(ws, gs):
                if g is not None:
                    self._camshift(w, g, w.box[0], w.box[1], w.start, (H, W), frame, v)
        # A marker that ran out of its window (it moved further than predicted) is measured
        # again in a window widened about the colour on the edge, the same frame.
        cut = [[w for w, g in zip(ws, gs) if self._ran_out(w, g, bgr.shape)] for (bgr, ws), gs in zip(views, gated)]
        if any(cut):
            again = gate_windows([(bgr, self._gate_items(c)) for (bgr, _), c in zip(views, cut)], L)
            for v, ((bgr, _), c, gs) in enumerate(zip(views, cut, again)):
                for w, g in zip(c, gs):
                    if g is None:
                        continue
                    before = (w.blob, w.others, w._job)
                    x0, y0, x1, y1 = w.box
                    self._camshift(w, g, x0, y0, (0.5 * (x0 + x1), 0.5 * (y0 + y1)), bgr.shape[:2], frame, v)
                    if before[0] is not None and (w.blob is None or w.blob.area <= before[0].area):
                        w.blob, w.others, w._job = before
        self._refine_on_limbs([w for _, ws in views for w in ws], frame)

    def _camshift(self, w: Window, g: GatedWindow, x0: int, y0: int, start: tuple[float, float],
                  size: tuple[int, int], frame: int, view: int) -> None:
        """CAMSHIFT from ``start`` (x, y) raw px, then the marker's blob and centre.

        Its centroid weights each pixel by its saturation, ramping from the model's lower
        bound to the blob's mean: edge pixels, part marker and part background, count in
        proportion (a binary mask loses more of the shaded side than of the lit side). The
        centre before the limb fit: last frame's limb centre moved with that centroid, else
        the circle fit of a partly hidden disc, else the centroid.
        """
        vm = w.vm
        w.blob, w.others, w._job = None, [], None
        mask = g.mask
        h, wd = mask.shape
        px, py = start[0] - x0, start[1] - y0
        rad = vm.radius
        r = rad * 1.6 + 1
        wx0, wy0 = max(int(px - r), 0), max(int(py - r), 0)
        wx1, wy1 = min(int(px + r) + 2, wd), min(int(py + r) + 2, h)
        if wx1 - wx0 < 1 or wy1 - wy0 < 1:
            wx0, wy0, wx1, wy1 = 0, 0, wd, h
        try:
            _, win = cv2.CamShift(mask, (wx0, wy0, wx1 - wx0, wy1 - wy0), CAMSHIFT_CRITERIA)
        except cv2.error:
            return
        cx, cy, cw, ch = win
        if cw <= 0 or ch <= 0:
            return
        cx0, cy0 = max(cx - 2, 0), max(cy - 2, 0)
        cx1, cy1 = min(cx + cw + 2, wd), min(cy + ch + 2, h)
        picked = self._pick_blobs(vm, g.clean[cy0:cy1, cx0:cx1], (px - cx0, py - cy0))
        if not picked:
            return
        sat = g.hsv[cy0:cy1, cx0:cx1, 1]
        window = (x0 + cx, y0 + cy, cw, ch)
        H_img, W_img = size
        for k, (sel8, (bx, by, bw, bh, area)) in enumerate(picked):
            area = float(area)
            lut = self._weight_lut(view, vm.name, saturation_sum(sel8, sat) / area)
            m00, m10, m01 = weighted_moments(sel8, sat, lut)
            if m00 <= 0:
                continue
            ox, oy = x0 + cx0, y0 + cy0
            cen = (ox + m10 / m00, oy + m01 / m00)
            if k > 0:  # an alternative: its centroid is enough to judge it by
                w.others.append(Blob(np.array(cen), cen, area, math.sqrt(area / math.pi), window))
                continue
            bx, by = bx + cx0, by + cy0  # in window coordinates
            at_edge = ((bx == 0 and x0 > 0) or (by == 0 and y0 > 0)
                       or (bx + bw == wd and x0 + wd < W_img) or (by + bh == h and y0 + h < H_img))
            ref = vm.whole_area
            merged = ref > 0 and (area > max(1.8 * ref, ref + 25) or (at_edge and area > 1.5 * ref))
            if merged:
                w.blob = Blob(self._disc_mean_shift(g, sel8, sat, lut, cx0, cy0, cy1, cx1, px, py, rad, x0, y0),
                              cen, area, rad, window, merged=True)
                continue
            uv, fitted = np.array(cen), False
            if self.cfg.limb_centre and vm.limb_offset is not None and vm.limb_frame == frame - 1:
                # The limb fit needs a start near the ball's centre; last frame's centre
                # moved with the blob is one (the offset from the centroid changes slowly).
                uv = np.array((cen[0] + vm.limb_offset[0], cen[1] + vm.limb_offset[1]))
            else:
                c = self._circle_centre(vm, sel8, area, frame)
                if c is not None:
                    uv, fitted = np.array((ox + c[0], oy + c[1])), True
            w.blob = Blob(uv, cen, area, math.sqrt(area / math.pi), window, fitted=fitted)
            if self.cfg.limb_centre:
                w._job = _Job(g, sel8, ox, oy, x0, y0)

    def _weight_lut(self, view: int, name: str, ref: float) -> np.ndarray:
        """(256,) uint8 saturation -> weight: 13 at the model's lower bound, 255 from ``ref``
        (the blob's mean saturation) up, and 0 at 0 (off the blob); cached while ``ref``
        moves less than 4 levels."""
        key = self._wlut.get((view, name))
        if key is not None and abs(key[0] - ref) < 4:
            return key[1]
        lo = float(self._sat_lo[name])
        v = np.arange(256, dtype=np.float32)
        lut = (np.clip((v - lo) / max(ref - lo, 8.0), 0.05, 1.0) * 255).astype(np.uint8)
        lut[0] = 0
        self._wlut[(view, name)] = (ref, lut)
        return lut

    def _refine_on_limbs(self, windows: list[Window], frame: int) -> None:
        """Move each window blob's centre onto its ball's limb (:func:`limb.limb_centres`),
        all windows of a tile in one batch; the limb radius becomes the blob's radius."""
        groups: dict[int, tuple[np.ndarray, list[Window]]] = {}
        for w in windows:
            if w.blob is not None and w._job is not None:
                tile = w._job.g.tile
                groups.setdefault(id(tile), (tile, []))[1].append(w)
        for tile, group in groups.values():
            items = []
            for w in group:
                j = w._job
                col = j.g.col  # the window's corner (x0, y0) in the image is (col, 0) in the tile
                h, wd = j.g.mask.shape
                u, v = w.blob.uv.tolist()
                items.append(((col, 0, col + wd, h), j.blob, (j.bx - j.x0 + col, j.by - j.y0),
                              (u - j.x0 + col, v - j.y0)))
            for w, c in zip(group, limb_centres(tile, items)):
                j, b, vm = w._job, w.blob, w.vm
                whole = vm.whole_area
                if c is not None and c[2] * c[2] < 0.55 * whole / math.pi:
                    c = None  # a circle through a sliver's own edges (r < 0.75 of the ball's)
                if c is None:
                    vm.limb_offset = None
                    # Without a limb, a blob under 55 % of the ball has no centre to trust
                    # (a crescent beside whatever hides the rest).
                    b.doubtful = b.area < 0.55 * whole
                    continue
                x, y = c[0] - j.g.col + j.x0, c[1] + j.y0
                b.uv = np.array((x, y))
                b.radius, b.limb = float(c[2]), True
                vm.limb_offset, vm.limb_frame = (x - b.centroid[0], y - b.centroid[1]), frame

"""The round saturated blobs ``tune-colors --auto`` tries as markers, and what is around
each: skin in a ring (a marker sits on a fingertip) and in which directions a finger is
attached to it (:func:`run_profile`)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from handrecon.markers.colors import HUE_RANGE, N_BINS, hue_bin
from handrecon.markers.segment import forward_neighbour_filter, ring_fraction, skin_mask

N_RUNS = 48  # directions of a blob's run profile (7.5 deg apart)
# The strip a finger is looked for in, in ball radii: from 1.3 r to 3 r out, 0.8 r wide.
STRIP_ALONG = np.linspace(1.3, 3.0, 7)
STRIP_ACROSS = np.linspace(-0.4, 0.4, 3)


@dataclass
class Blob:
    """A round saturated blob: centroid ``uv`` (x, y) px, ``area`` px, mean hue /
    saturation, mask box (x, y, w, h), ``skin`` share of its surrounding ring, and
    ``runs`` (:func:`run_profile`; None for a blob made without an image)."""

    uv: np.ndarray
    area: float
    hue: float
    sat: float
    bbox: tuple[int, int, int, int]
    skin: float = 0.0
    runs: np.ndarray | None = None

    @property
    def radius(self) -> float:
        return math.sqrt(self.area / math.pi)


def hue_dist(a: float, b: float) -> float:
    """Circular distance of two OpenCV hues (0-180)."""
    d = abs(a - b) % HUE_RANGE
    return min(d, HUE_RANGE - d)


def hue_dist_arr(h: np.ndarray, hue: float) -> np.ndarray:
    """:func:`hue_dist` of every element of ``h`` to ``hue``."""
    d = np.abs(h.astype(float) - hue) % HUE_RANGE
    return np.minimum(d, HUE_RANGE - d)


def mean_hue(h: np.ndarray) -> float:
    """Circular mean of OpenCV hues."""
    ang = h.astype(float) * (2 * math.pi / HUE_RANGE)
    return (math.atan2(np.sin(ang).mean(), np.cos(ang).mean()) % (2 * math.pi)) * HUE_RANGE / (2 * math.pi)


def run_profile(skin: np.ndarray, uv: np.ndarray, r: float) -> np.ndarray:
    """(N_RUNS,) share of skin pixels (``skin``: (H, W) 0/1) in a strip 0.8 r wide from
    1.3 r to 3 r out of the ball at ``uv`` (px, radius ``r`` px) towards each image
    direction k * 360 / N_RUNS deg (atan2 of image y, x): where a finger is attached.
    A marker on a finger: ~1 along its finger; a ball floating beside the hand: ~0."""
    H, W = skin.shape
    ang = np.arange(N_RUNS) * (2 * math.pi / N_RUNS)
    c, s = np.cos(ang)[:, None, None], np.sin(ang)[:, None, None]
    t = (STRIP_ALONG * r)[None, :, None]
    w = (STRIP_ACROSS * r)[None, None, :]
    xi = np.round(uv[0] + t * c - w * s).astype(int)
    yi = np.round(uv[1] + t * s + w * c).astype(int)
    ok = (xi >= 0) & (xi < W) & (yi >= 0) & (yi < H)
    on = np.zeros(xi.shape, bool)
    on[ok] = skin[yi[ok], xi[ok]] > 0
    return on.reshape(N_RUNS, -1).mean(axis=1)


def find_blobs(bgr: np.ndarray, sat_min: int = 120, val_min: int = 45, min_extent: int = 2) -> list[Blob]:
    """Round, saturated blobs of one hue each.

    Saturated, not-too-dark pixels split into 16 overlapping hue windows (two bins wide,
    so a marker whose hue straddles a bin edge is still whole in one of them) at three
    saturation floors, cleaned by the forward neighbour search; compact components
    (fill of the box, aspect, size) kept, duplicates across windows merged."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    H, W = bgr.shape[:2]
    hb = hue_bin(hsv[:, :, 0])
    area_min = max(12.0, (0.006 * W) ** 2 * math.pi)
    area_max = (0.06 * W) ** 2 * math.pi
    found: list[Blob] = []
    # Several saturation floors: a marker in front of a paler object of its own hue only
    # separates from it at a high floor; a dimmer marker needs a low one.
    for smin, b in itertools.product((sat_min, sat_min + 40, sat_min + 80), range(N_BINS)):
        sat = (hsv[:, :, 1] >= smin) & (hsv[:, :, 2] >= val_min)
        win = sat & ((hb == b) | (hb == (b + 1) % N_BINS))
        m = forward_neighbour_filter(win.astype(np.uint8) * 255, min_extent)
        n, lab, stats, cents = cv2.connectedComponentsWithStats(m, connectivity=8)
        for i in range(1, n):
            x, y, w, h, a = stats[i]
            if not (area_min <= a <= area_max) or a < 0.55 * w * h or max(w, h) > 1.6 * min(w, h):
                continue
            sel = lab[y:y + h, x:x + w] == i
            px = hsv[y:y + h, x:x + w][sel]
            found.append(Blob(np.array(cents[i], float), float(a), mean_hue(px[:, 0]), float(px[:, 1].mean()),
                              (int(x), int(y), int(w), int(h))))
    # The same marker appears in two overlapping windows: keep its largest version.
    found.sort(key=lambda bl: -bl.area)
    out: list[Blob] = []
    for bl in found:
        if all(np.linalg.norm(bl.uv - o.uv) > 0.7 * o.radius for o in out):
            out.append(bl)
    skin = skin_mask(hsv)
    for bl in out:
        bl.skin = ring_fraction(skin, bl.uv, bl.radius)
        bl.runs = run_profile(skin, bl.uv, bl.radius)
    return out


def marker_pixels(hsv: np.ndarray, b: Blob) -> np.ndarray:
    """(N, 3) HSV pixels inside 0.85 r of the blob centre and within 14 hue units of it."""
    r = b.radius
    x, y = b.uv
    H, W = hsv.shape[:2]
    x0, y0 = int(max(0, x - r)), int(max(0, y - r))
    x1, y1 = int(min(W, x + r + 1)), int(min(H, y + r + 1))
    yy, xx = np.mgrid[y0:y1, x0:x1]
    inside = np.hypot(xx - x, yy - y) <= 0.85 * r
    px = hsv[y0:y1, x0:x1][inside]
    return px[hue_dist_arr(px[:, 0], b.hue) <= 14]

"""A marker looked for where the hand's layout puts it (``tune-colors --auto``).

A marker in front of an object of its own colour merges with it: no round blob, or a
fragment of the object taken for it. Its colour no longer sets it apart, but three
things still do: it is a ball lit like the other four (the same light, the same size:
its shading matches theirs, :func:`ball_template`), a finger is attached to it (skin
runs from it down its finger), and it is not skin. :func:`find_ball` scores every
place near the predicted one by these, and by how much of a marker-like colour (one
none of the other markers has) fills its disc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from handrecon.markers.autotune_blobs import (STRIP_ACROSS, STRIP_ALONG, Blob, hue_dist, hue_dist_arr,
                                              marker_pixels, mean_hue, run_profile)
from handrecon.markers.autotune_layout import FINGER_MIN
from handrecon.markers.segment import ring_fraction

SHADED_CV = 0.15  # V std / mean of a lit ball's pixels (rendered balls 0.14-0.25, a flat poster ~0.05)
CONTEXT_DOUBT = 0.2  # of a blob's surrounding ring in its own colour: maybe part of an object
# The least shading likeness (normalised cross-correlation of V with the other markers'
# mean ball, :func:`ball_template`) of a ball: rendered, photo and foreign takes' markers
# 0.87-0.97.
BALL_NCC = 0.7
BALL_SAT = 90  # a marker's colour: at least this saturated (and V >= 45)
HUE_APART = 11  # two markers' hues differ by at least this much (OpenCV units)


@dataclass
class Ball:
    """A ball found near a predicted place: the blob, and its evidence: ``ncc`` shading
    likeness to the other markers (-1..1; 0 without a template), ``finger`` attached
    (0-1; 1 when not asked for), ``fill`` of its disc in a marker colour (0-1), ``free``
    share of its surrounding ring not in its colour (1 alone, low in front of an object
    of its colour), ``score`` (higher is better)."""

    blob: Blob
    ncc: float
    finger: float
    fill: float
    free: float
    score: float


def _disc(r: float) -> np.ndarray:
    k = int(math.ceil(r))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    return (np.hypot(xx, yy) <= r).astype(np.float32)


def _patch(img: np.ndarray, uv: np.ndarray, k: int) -> np.ndarray:
    """(2k+1, 2k+1) float32 patch of the (H, W) image ``img`` centred at sub-pixel ``uv``
    (bilinear; edges replicated)."""
    H, W = img.shape[:2]
    x0, y0 = int(max(0, math.floor(uv[0]) - k - 1)), int(max(0, math.floor(uv[1]) - k - 1))
    x1, y1 = int(min(W, math.floor(uv[0]) + k + 3)), int(min(H, math.floor(uv[1]) + k + 3))
    crop = img[y0:y1, x0:x1].astype(np.float32)
    M = np.array([[1, 0, k - uv[0] + x0], [0, 1, k - uv[1] + y0]], np.float32)
    return cv2.warpAffine(crop, M, (2 * k + 1, 2 * k + 1), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def ball_template(vv: np.ndarray, centres: list[np.ndarray], r: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(template, mask): the mean of the V patches of the balls at ``centres`` ((2,) px
    each) in the (H, W) V image ``vv``, each patch normalised to zero mean and unit spread
    on the disc of 0.9 r around its centre, and that disc; None when the balls are flat (V std / mean under half
    SHADED_CV: no shading to match)."""
    k = int(math.ceil(r))
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    mask = (np.hypot(xx, yy) <= 0.9 * r).astype(np.float32)
    if k < 2 or not centres:
        return None
    acc, cvs = np.zeros_like(mask), []
    for uv in centres:
        p = _patch(vv, uv, k)
        px = p[mask > 0]
        cvs.append(float(px.std() / max(px.mean(), 1.0)))
        acc += (p - px.mean()) / max(float(px.std()), 1e-3) * mask
    if np.median(cvs) < 0.5 * SHADED_CV:
        return None
    return acc / len(centres), mask


def ball_likeness(vv: np.ndarray, uv: np.ndarray, template: tuple[np.ndarray, np.ndarray]) -> float:
    """Normalised cross-correlation (-1..1) of the (H, W) V image ``vv`` around ``uv``
    with a :func:`ball_template`: ~0.9 for a ball lit like the template's, low for a
    flat patch or another shape."""
    T, mask = template
    on = mask > 0
    p = _patch(vv, uv, T.shape[0] // 2)[on]
    t = T[on]
    p, t = p - p.mean(), t - t.mean()
    return float(p @ t / max(float(np.linalg.norm(p) * np.linalg.norm(t)), 1e-9))


def _strip_support(skin: np.ndarray, r: float, run: np.ndarray, spread: float) -> np.ndarray:
    """Per pixel of ``skin`` ((h, w) float 0/1): the best share of skin in the strip of
    :func:`run_profile` over directions within ``spread`` deg of ``run``."""
    h, w = skin.shape
    pad = int(math.ceil(3.2 * r)) + 1
    sp = np.pad(skin, pad)
    base = math.atan2(run[1], run[0])
    best = np.zeros_like(skin)
    t = STRIP_ALONG * r
    wd = STRIP_ACROSS * r
    for da in np.radians(np.arange(-spread, spread + 0.1, 7.5)):
        c, s = math.cos(base + da), math.sin(base + da)
        acc = np.zeros_like(skin)
        for ti in t:
            for wi in wd:
                dx, dy = int(round(ti * c - wi * s)), int(round(ti * s + wi * c))
                acc += sp[pad + dy:pad + dy + h, pad + dx:pad + dx + w]
        np.maximum(best, acc / (len(t) * len(wd)), out=best)
    return best


def _peak(m: np.ndarray, iy: int, ix: int) -> tuple[float, float]:
    """Sub-pixel (dy, dx) of a map's peak at (iy, ix): a parabola through it and its two
    neighbours along each axis (0 at the map's edge or where they are not finite)."""
    h, w = m.shape

    def vertex(a: float, b: float, c: float) -> float:
        den = a - 2.0 * b + c
        return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) if np.isfinite(den) and den < 0 else 0.0

    dy = vertex(m[iy - 1, ix], m[iy, ix], m[iy + 1, ix]) if 0 < iy < h - 1 else 0.0
    dx = vertex(m[iy, ix - 1], m[iy, ix], m[iy, ix + 1]) if 0 < ix < w - 1 else 0.0
    return dy, dx


def find_ball(hsv: np.ndarray, skin: np.ndarray, p: np.ndarray, r: float, search: float,
              other_hues: list[float], template: tuple[np.ndarray, np.ndarray] | None = None,
              run: tuple[np.ndarray, float] | None = None) -> Ball | None:
    """The most marker-like ball of radius ~``r`` px within ``search`` px of ``p`` (x, y);
    None if none.

    hsv: (H, W, 3) HSV frame; skin: (H, W) 0/1 skin mask. A place qualifies when the disc
    of 0.8 r around it is >= 80 % a marker colour (saturated, a hue at least HUE_APART
    from each of ``other_hues``) and <= 30 % skin, when its V matches ``template`` (the
    other markers' shading, :func:`ball_template`) by >= BALL_NCC, and, when ``run``
    ((image direction, spread deg) of the marker's finger) is given, when a finger is
    attached (>= FINGER_MIN). The best scores highest in shading likeness and finger,
    nearer ``p`` among equals (the colour is a gate only: a marker's disc is full of it,
    but so is any point inside an object of its colour). Its centre: the sub-pixel peak
    of the shading likeness (the templates are centred on their blobs' centroids), or
    without a template a mean shift over its colour's pixels. Its colour is sampled from
    the disc."""
    H, W = hsv.shape[:2]
    pad = int(math.ceil(search + 3.2 * r + 2))
    x0, y0 = int(max(0, p[0] - pad)), int(max(0, p[1] - pad))
    x1, y1 = int(min(W, p[0] + pad + 1)), int(min(H, p[1] + pad + 1))
    if x1 - x0 < 3 or y1 - y0 < 3 or r < 1.5:
        return None
    win = hsv[y0:y1, x0:x1]
    hh, ss, vv = win[:, :, 0], win[:, :, 1], win[:, :, 2]
    yy, xx = np.mgrid[y0:y1, x0:x1]
    dist = np.hypot(xx - p[0], yy - p[1])
    saturated = (ss >= BALL_SAT) & (vv >= 45)
    colour = saturated.copy()
    for oh in other_hues:
        colour &= hue_dist_arr(hh, oh) >= HUE_APART
    disc = _disc(0.8 * r)
    disc /= disc.sum()
    fill = cv2.filter2D(colour.astype(np.float32), -1, disc, borderType=cv2.BORDER_CONSTANT)
    sk = skin[y0:y1, x0:x1].astype(np.float32)
    on_skin = cv2.filter2D(sk, -1, disc, borderType=cv2.BORDER_CONSTANT)
    valid = (fill >= 0.8) & (on_skin <= 0.3) & (dist <= search)
    if run is not None:
        finger = _strip_support(sk, r, *run)
        valid &= finger >= FINGER_MIN
    else:
        finger = np.ones_like(fill)
    ncc = np.zeros_like(fill)
    if template is not None:
        T, mask = template
        k = T.shape[0] // 2
        if vv.shape[0] > 2 * k and vv.shape[1] > 2 * k:
            res = cv2.matchTemplate(vv.astype(np.float32), T, cv2.TM_CCOEFF_NORMED, mask=mask)
            ncc[k:k + res.shape[0], k:k + res.shape[1]] = np.nan_to_num(res, nan=-1.0, posinf=-1.0, neginf=-1.0)
        valid &= ncc >= BALL_NCC
    if not valid.any():
        return None
    score = np.where(valid, ncc + 0.5 * finger - 0.2 * (dist / max(search, 1.0)) ** 2, -np.inf)
    iy, ix = np.unravel_index(int(np.argmax(score)), score.shape)
    if template is not None:
        dy, dx = _peak(np.where(valid, ncc, -np.inf), iy, ix)
        cx, cy = float(ix + x0 + dx), float(iy + y0 + dy)
    else:
        cx, cy = float(ix + x0), float(iy + y0)
        for _ in range(3):  # the centroid of its colour's pixels near the peak
            sel = (np.hypot(xx - cx, yy - cy) <= 1.2 * r) & colour
            if sel.sum() < 0.5 * math.pi * r * r:
                break
            cx, cy = float(xx[sel].mean()), float(yy[sel].mean())
    inside = (np.hypot(xx - cx, yy - cy) <= 0.8 * r) & colour
    px = win[inside]
    if len(px) < 3:
        return None
    # Its hue: the main mode of the disc (a sliver of another colour at its rim left out).
    hist = np.bincount(px[:, 0] // 2, minlength=90).astype(float)
    hist = hist + np.roll(hist, 1) + np.roll(hist, -1)
    mode = 2.0 * float(np.argmax(hist)) + 1.0
    main = px[hue_dist_arr(px[:, 0], mode) <= 12]
    hue = mean_hue(main[:, 0])
    ring = (np.hypot(xx - cx, yy - cy) >= 1.3 * r) & (np.hypot(xx - cx, yy - cy) <= 1.8 * r)
    same = saturated & (hue_dist_arr(hh, hue) <= 9)
    free = 1.0 - float(same[ring].mean()) if ring.any() else 1.0
    bl = Blob(np.array([cx, cy]), math.pi * r * r, hue, float(main[:, 1].mean()),
              (int(cx - r), int(cy - r), int(2 * r + 1), int(2 * r + 1)))
    bl.skin = ring_fraction(skin, bl.uv, r)
    bl.runs = run_profile(skin, bl.uv, r)
    return Ball(bl, float(ncc[iy, ix]), float(finger[iy, ix]), float(fill[iy, ix]), free, float(score[iy, ix]))


def context_fraction(hsv: np.ndarray, b: Blob) -> float:
    """Fraction of the ring 1.5-2.5 r around blob ``b`` in the blob's own colour (hue
    within 8 units, saturation >= max(90, 0.7 of the blob's)). A marker on a fingertip is
    ringed by skin and background (~0); a fragment of a larger object of that colour, or
    a marker in front of one, is not."""
    r, (x, y) = b.radius, b.uv
    H, W = hsv.shape[:2]
    x0, y0 = int(max(0, x - 2.5 * r - 1)), int(max(0, y - 2.5 * r - 1))
    x1, y1 = int(min(W, x + 2.5 * r + 2)), int(min(H, y + 2.5 * r + 2))
    yy, xx = np.mgrid[y0:y1, x0:x1]
    d = np.hypot(xx - x, yy - y)
    ring = (d >= 1.5 * r) & (d <= 2.5 * r)
    if not ring.any():
        return 0.0
    win = hsv[y0:y1, x0:x1]
    same = (hue_dist_arr(win[:, :, 0], b.hue) <= 8) & (win[:, :, 1] >= max(90.0, 0.7 * b.sat)) & (win[:, :, 2] >= 45)
    return float(same[ring].mean())


def blob_shading(hsv: np.ndarray, b: Blob) -> float:
    """V std / mean over the blob's marker pixels: a lit ball is shaded (~0.15-0.25),
    a flat poster fragment is not (~0.05)."""
    v = marker_pixels(hsv, b)[:, 2].astype(float)
    return float(v.std() / max(v.mean(), 1.0)) if len(v) else 0.0


def same_place(a: Blob, b: Blob) -> bool:
    """Two blobs of one marker: within max(3 px, half a radius) and of one hue."""
    return bool(np.linalg.norm(a.uv - b.uv) <= max(3.0, 0.5 * a.radius) and hue_dist(a.hue, b.hue) < HUE_APART)

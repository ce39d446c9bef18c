"""Building the colour model from a start-pose frame: by picked pixels or automatically.

``model_from_picks``: each marker is sampled around a given pixel (the pixels of the
clicked colour within a small disc).

``auto_markers`` finds the five markers itself:

1. saturated, not-too-dark pixels, split into 16 overlapping hue windows (two bins wide,
   so a marker whose hue straddles a bin edge is still whole in one of them), cleaned by
   the forward neighbour search;
2. compact round blobs of each window (fill, aspect, size), duplicates across windows
   merged; blobs of low saturation (skin, washed-out clutter) dropped;
3. each blob is scored by how much skin surrounds it (a marker sits on a finger), and the
   best set of five blobs of *distinct* hue, similar size, hand-like layout is chosen;
4. the set is named from the hand geometry (:func:`name_by_geometry`): the thumb is the
   one apart from the other four; those are ordered across the hand starting from the
   thumb's side (index, middle, ring, little), SPEC's right hand palm-on.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .colors import HUE_RANGE, MARKER_NAMES, N_BINS, ColorModel, MarkerColor, hue_bin, marker_from_hsv, resolve_overlaps
from .errors import HandreconError
from .segment import forward_neighbour_filter, ring_fraction, skin_mask


class TuneError(HandreconError):
    """Colour tuning could not produce a model from the given frame / picks."""


def _hue_dist(a: float, b: float) -> float:
    d = abs(a - b) % HUE_RANGE
    return min(d, HUE_RANGE - d)


def sample_marker(bgr: np.ndarray, name: str, x: float, y: float, radius: int = 6,
                  sat_floor: int = 70, val_min: int = 40) -> MarkerColor:
    """Colour model of marker ``name`` sampled around raw pixel (x, y).

    Takes the pixels within ``radius`` whose hue is within 12 units of the clicked pixel's
    (median of its 3 x 3 neighbourhood) and that are saturated; raises TuneError when the
    pixel lies outside the image or has no saturated colour.
    """
    h, w = bgr.shape[:2]
    if not (0 <= x < w and 0 <= y < h):
        raise TuneError(f"--pick {name}={x:g},{y:g} lies outside the {w}x{h} image")
    xi, yi = int(round(x)), int(round(y))
    x0, y0, x1, y1 = max(0, xi - radius), max(0, yi - radius), min(w, xi + radius + 1), min(h, yi + radius + 1)
    hsv = cv2.cvtColor(bgr[y0:y1, x0:x1], cv2.COLOR_BGR2HSV).reshape(-1, 3)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    inside = ((xx - x) ** 2 + (yy - y) ** 2).ravel() <= radius * radius
    c = cv2.cvtColor(bgr[max(0, yi - 1):yi + 2, max(0, xi - 1):xi + 2], cv2.COLOR_BGR2HSV).reshape(-1, 3)
    if np.median(c[:, 1]) < sat_floor or np.median(c[:, 2]) < val_min:
        raise TuneError(f"--pick {name}={x:g},{y:g}: no saturated colour there "
                        f"(S={int(np.median(c[:, 1]))}, V={int(np.median(c[:, 2]))}); pick the marker itself")
    hc = float(np.median(c[:, 0]))
    near = np.array([_hue_dist(v, hc) <= 12 for v in hsv[:, 0]])
    px = hsv[inside & near]
    try:
        m = marker_from_hsv(name, px, val_min=val_min, sat_floor=sat_floor, seed_uv=(float(x), float(y)))
    except Exception as exc:  # ConfigError from too few samples
        raise TuneError(f"--pick {name}={x:g},{y:g}: {exc}") from None
    return refine_second_bin(m, cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV))


def refine_second_bin(m: MarkerColor, hsv: np.ndarray) -> MarkerColor:
    """When (nearly, > 90 %) all the marker's samples fall in its top bin, the "second bin"
    is a free choice: take the neighbour that admits fewer clutter pixels of the frame
    (saturated and bright enough for this marker). ``hsv``: (H, W, 3) HSV of the frame."""
    top = m.selected_bins[0]
    if len(m.selected_bins) < 2 or m.hue_bins[m.selected_bins[1]] > 0.1 * m.hue_bins[top]:
        return m
    ok = (hsv[:, :, 1] >= m.sat_range[0]) & (hsv[:, :, 1] <= m.sat_range[1]) & (hsv[:, :, 2] >= m.val_min)
    bins = hue_bin(hsv[:, :, 0][ok])
    counts = np.bincount(bins, minlength=N_BINS)
    lo, hi = (top - 1) % N_BINS, (top + 1) % N_BINS
    m.selected_bins = [top, lo if counts[lo] < counts[hi] else hi]
    m._lut = None
    return m


def parse_picks(picks: list[str]) -> dict[str, tuple[float, float]]:
    """['thumb=412,233', ...] -> {name: (x, y)}; TuneError for bad syntax or names."""
    out = {}
    for p in picks:
        if "=" not in p:
            raise TuneError(f"--pick {p!r}: expected NAME=X,Y (e.g. thumb=412,233)")
        name, _, xy = p.partition("=")
        name = name.strip().lower()
        if name not in MARKER_NAMES:
            raise TuneError(f"--pick {p!r}: unknown marker {name!r}; expected one of {', '.join(MARKER_NAMES)}")
        try:
            xs, ys = xy.split(",")
            x, y = float(xs), float(ys)
        except ValueError:
            raise TuneError(f"--pick {p!r}: expected NAME=X,Y with numbers X and Y") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise TuneError(f"--pick {p!r}: X and Y must be finite numbers")
        if name in out:
            raise TuneError(f"--pick: marker {name} given twice")
        out[name] = (x, y)
    return out


def model_from_picks(bgr: np.ndarray, picks: dict[str, tuple[float, float]]) -> ColorModel:
    """All five markers sampled at the given pixels (TuneError if one is missing)."""
    missing = [n for n in MARKER_NAMES if n not in picks]
    if missing:
        raise TuneError(f"--pick needs all five markers; missing {', '.join(missing)}")
    model = ColorModel({n: sample_marker(bgr, n, *picks[n]) for n in MARKER_NAMES})
    resolve_overlaps(model)
    return model


# --------------------------------------------------------------------------- auto


@dataclass
class Blob:
    """A round saturated blob: centroid (x, y) px, area px, mean hue / saturation, mask box."""

    uv: np.ndarray
    area: float
    hue: float
    sat: float
    bbox: tuple[int, int, int, int]
    skin: float = 0.0

    @property
    def radius(self) -> float:
        return math.sqrt(self.area / math.pi)


def find_blobs(bgr: np.ndarray, sat_min: int = 120, val_min: int = 45, min_extent: int = 2) -> list[Blob]:
    """Round, saturated blobs of one hue each (steps 1-2 of the module docstring)."""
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
            ang = px[:, 0].astype(float) * (2 * math.pi / HUE_RANGE)
            hue = (math.atan2(np.sin(ang).mean(), np.cos(ang).mean()) % (2 * math.pi)) * HUE_RANGE / (2 * math.pi)
            found.append(Blob(np.array(cents[i], float), float(a), hue, float(px[:, 1].mean()),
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
    return out


def name_by_geometry(points: np.ndarray) -> list[str]:
    """(5, 2) image points of the five markers (start pose) -> their finger names.

    The thumb is the point farthest on average from the others; the other four are
    ordered along their principal direction starting from the end nearer the thumb:
    index, middle, ring, little. (SPEC's right hand, palm-on: the index lies on the
    thumb's side. Mirrored layouts are named consistently by the same rule.)
    """
    P = np.asarray(points, float)
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    thumb = int(np.argmax(D.sum(axis=1)))
    rest = [i for i in range(len(P)) if i != thumb]
    Q = P[rest]
    c = Q.mean(axis=0)
    _, _, vt = np.linalg.svd(Q - c)
    axis = vt[0]
    if (P[thumb] - c) @ axis < 0:
        axis = -axis
    order = [rest[i] for i in np.argsort(-(Q - c) @ axis)]
    names = [""] * len(P)
    names[thumb] = "thumb"
    for n, i in zip(("index", "middle", "ring", "little"), order):
        names[i] = n
    return names


def _set_cost(bl: list[Blob]) -> float:
    P = np.array([b.uv for b in bl])
    r = float(np.median([b.radius for b in bl]))
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    compact = float(np.median(D[np.triu_indices(5, 1)])) / (8.0 * r)
    areas = np.array([b.area for b in bl])
    size = float(np.mean(np.abs(np.log(areas / np.median(areas)))))
    skin = float(np.mean([1.0 - min(1.0, b.skin / 0.25) for b in bl]))
    # The four fingers lie roughly on a line across the hand (start pose): residual
    # of the line fit through the four non-thumb points, in marker radii.
    names = name_by_geometry(P)
    Q = P[[i for i, n in enumerate(names) if n != "thumb"]]
    s = np.linalg.svd(Q - Q.mean(0), compute_uv=False)
    line = float(s[1] / 2.0) / (2.0 * r)
    return compact + 1.5 * size + 2.0 * skin + 0.7 * line


def auto_markers(bgr: np.ndarray, max_blobs: int = 14) -> tuple[ColorModel, list[Blob]]:
    """Find and name the five markers on a start-pose frame (see module docstring).

    Returns the model (with seed_uv = each blob's centroid) and the blobs in MARKER_NAMES
    order. Raises TuneError when fewer than five distinct-hue marker blobs are found.
    """
    blobs = [b for b in find_blobs(bgr) if b.sat >= 130]
    blobs.sort(key=lambda b: -(b.skin + 0.02 * math.sqrt(b.area)))
    blobs = blobs[:max_blobs]
    if len(blobs) < 5:
        raise TuneError(f"--auto found only {len(blobs)} saturated round blob(s); need the five markers "
                        "in view (start pose, good light)")
    best, bc = None, np.inf
    for combo in itertools.combinations(range(len(blobs)), 5):
        bl = [blobs[i] for i in combo]
        if any(_hue_dist(a.hue, b.hue) < 11 for a, b in itertools.combinations(bl, 2)):
            continue
        c = _set_cost(bl)
        if c < bc:
            best, bc = bl, c
    if best is None:
        raise TuneError("--auto found no five blobs of distinct hue; are all five markers visible?")
    names = name_by_geometry(np.array([b.uv for b in best]))
    by_name = dict(zip(names, best))
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    markers = {}
    for n in MARKER_NAMES:
        b = by_name[n]
        r = b.radius
        x, y = b.uv
        x0, y0 = int(max(0, x - r)), int(max(0, y - r))
        x1, y1 = int(min(bgr.shape[1], x + r + 1)), int(min(bgr.shape[0], y + r + 1))
        yy, xx = np.mgrid[y0:y1, x0:x1]
        inside = np.hypot(xx - x, yy - y) <= 0.85 * r
        px = hsv[y0:y1, x0:x1][inside]
        near = np.array([_hue_dist(v, b.hue) <= 14 for v in px[:, 0]])
        markers[n] = refine_second_bin(marker_from_hsv(n, px[near], seed_uv=(float(x), float(y)), sat_floor=70), hsv)
    model = ColorModel(markers)
    resolve_overlaps(model)
    return model, [by_name[n] for n in MARKER_NAMES]

"""Building the colour model from a start-pose frame: by picked pixels or automatically.

``model_from_picks``: each marker is sampled around a given pixel (the pixels of the
clicked colour within a small disc).

``auto_markers`` finds the five markers itself:

1. saturated, not-too-dark pixels, split into 16 overlapping hue windows (two bins wide,
   so a marker whose hue straddles a bin edge is still whole in one of them), cleaned by
   the forward neighbour search;
2. compact round blobs of each window (fill, aspect, size), duplicates across windows
   merged; blobs of low saturation (skin, washed-out clutter) dropped;
3. each blob is scored by how much skin surrounds it (a marker sits on a finger; a
   fingertip has skin on one side only, so more than ~0.25 of its ring earns nothing:
   specks of background between the fingers are ringed by skin), and the best set of five
   blobs of *distinct* hue is chosen: every area within 2x of the set's median, compact,
   the four fingertips on a line, the thumb where a start-pose thumb is
   (:func:`thumb_placement`: index side, below the fingertip line);
4. the set is named from the hand geometry (:func:`name_by_geometry`): the thumb is the
   one apart from the other four; those are ordered across the hand starting from the
   thumb's side (index, middle, ring, little), SPEC's right hand palm-on;
5. each marker's saturation floor is raised above the hand's skin in its hue bins
   (:func:`skin_safe_floor`; skin and a red or orange marker share hue bins), never above
   the marker's own 10th percentile; a marker too skin-like to separate is warned about.

``auto_markers_multi`` does this on several start-pose frames (``tune-colors --auto``
reads frames N, N+3, ..., N+15): blobs that do not stay put are dropped (moving balls),
and the named set most frames agree on wins, so one frame where a ball merges with a
marker or a background blob wins by chance is outvoted.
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


# Thumb position relative to the four fingertips in the start pose, in units of the
# index-little distance L: (along the line towards the index, below the line). Rendered
# hands of both synthetic generators give (0.91, -1.45) and (1.07, -1.72).
THUMB_PLACE = (1.0, -1.6)
THUMB_TOL = 0.6


def thumb_placement(points: np.ndarray, names: list[str]) -> tuple[float, float]:
    """(a, h) of the thumb in units of L = |index - little| (see THUMB_PLACE).

    points: (5, 2) image px. ``a``: along the fingertip line from its centre towards the
    index; ``h``: across it, positive towards the image top (the fingers point up in the
    start pose), so a thumb below the fingertip line has h < 0.
    """
    P = {n: np.asarray(p, float) for n, p in zip(names, points)}
    c = np.mean([P[n] for n in ("index", "middle", "ring", "little")], axis=0)
    ax = P["index"] - P["little"]
    L = float(np.linalg.norm(ax)) or 1.0
    ax = ax / L
    n = np.array([ax[1], -ax[0]])
    if n[1] > 0:  # image y points down: "up" has negative y
        n = -n
    d = P["thumb"] - c
    return float(d @ ax / L), float(d @ n / L)


def _set_cost(bl: list[Blob]) -> float:
    """Lower is more hand-like; inf for sets that cannot be the five markers."""
    areas = np.array([b.area for b in bl])
    med = float(np.median(areas))
    # Five balls of one size at about one depth: a blob more than 2x off the median is
    # a bit of background (gaps between fingers, half-hidden clutter), not a marker.
    if areas.max() > 2.0 * med or areas.min() < 0.5 * med:
        return np.inf
    P = np.array([b.uv for b in bl])
    r = float(np.median([b.radius for b in bl]))
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    compact = float(np.median(D[np.triu_indices(5, 1)])) / (8.0 * r)
    size = float(np.mean(np.abs(np.log(areas / med))))
    # A fingertip marker has skin on one side only (~0.25 of its ring): more skin is no
    # better (blobs in the gaps between fingers are ringed by skin).
    skin = float(np.mean([1.0 - min(1.0, b.skin / 0.25) for b in bl]))
    # The four fingers lie roughly on a line across the hand (start pose): residual
    # of the line fit through the four non-thumb points, in marker radii.
    names = name_by_geometry(P)
    Q = P[[i for i, n in enumerate(names) if n != "thumb"]]
    s = np.linalg.svd(Q - Q.mean(0), compute_uv=False)
    line = float(s[1] / 2.0) / (2.0 * r)
    a, h = thumb_placement(P, names)
    thumb = max(0.0, math.hypot(a - THUMB_PLACE[0], h - THUMB_PLACE[1]) - THUMB_TOL)
    return compact + 1.5 * size + 2.0 * skin + 0.7 * line + 1.5 * thumb


def candidate_blobs(bgr: np.ndarray, max_blobs: int = 18) -> list[Blob]:
    """The saturated round blobs worth trying as markers, best first (skin capped: see
    :func:`_set_cost`; larger blobs first among equals, background specks last)."""
    return rank_blobs([b for b in find_blobs(bgr) if b.sat >= 130], max_blobs)


def rank_blobs(blobs: list[Blob], max_blobs: int = 18) -> list[Blob]:
    """The ``max_blobs`` most marker-like blobs: some skin around (capped at a fingertip's
    one-sided 0.25, so background specks ringed by skin in the gaps between the fingers
    do not outrank the markers), then the larger."""
    return sorted(blobs, key=lambda b: -(min(b.skin, 0.25) + 0.02 * math.sqrt(b.area)))[:max_blobs]


def choose_set(blobs: list[Blob]) -> tuple[list[Blob] | None, float]:
    """The cheapest five blobs of distinct hue (:func:`_set_cost`), or (None, inf)."""
    n = len(blobs)
    hue = np.array([b.hue for b in blobs])
    dh = np.abs(hue[:, None] - hue[None]) % HUE_RANGE
    clash = np.minimum(dh, HUE_RANGE - dh) < 11
    np.fill_diagonal(clash, False)
    area = np.array([b.area for b in blobs])
    ratio_ok = np.maximum(area[:, None], area[None]) <= 4.0 * np.minimum(area[:, None], area[None])
    best, bc = None, np.inf
    for combo in itertools.combinations(range(n), 5):
        idx = np.array(combo)
        sub = np.ix_(idx, idx)
        if clash[sub].any() or not ratio_ok[sub].all():
            continue
        bl = [blobs[i] for i in combo]
        c = _set_cost(bl)
        if c < bc:
            best, bc = bl, c
    return best, bc


def _marker_pixels(hsv: np.ndarray, b: Blob) -> np.ndarray:
    """(N, 3) HSV pixels inside 0.85 r of the blob centre and within 14 hue units of it."""
    r = b.radius
    x, y = b.uv
    H, W = hsv.shape[:2]
    x0, y0 = int(max(0, x - r)), int(max(0, y - r))
    x1, y1 = int(min(W, x + r + 1)), int(min(H, y + r + 1))
    yy, xx = np.mgrid[y0:y1, x0:x1]
    inside = np.hypot(xx - x, yy - y) <= 0.85 * r
    px = hsv[y0:y1, x0:x1][inside]
    dh = np.abs(px[:, 0].astype(float) - b.hue) % HUE_RANGE
    return px[np.minimum(dh, HUE_RANGE - dh) <= 14]


def hand_skin_pixels(hsv: np.ndarray, by_name: dict[str, Blob]) -> np.ndarray:
    """(N, 3) HSV pixels of skin on the hand around the found markers.

    The zone: the convex hull of the five markers and of the four fingertips moved 1.5 L
    down their fingers (fingers and palm), minus a 2 r disc around each marker (its
    blended edge). Skin: skin-like hue, S 30-200 (wider than :func:`segment.skin_mask`:
    the floor must clear skin's *upper* tail), lit; saturation beyond the main (skin) mode
    (background seen between the fingers) dropped.
    """
    names = list(by_name)
    P = np.array([by_name[n].uv for n in names], float)
    c = np.mean([by_name[n].uv for n in ("index", "middle", "ring", "little")], axis=0)
    ax = by_name["index"].uv - by_name["little"].uv
    L = float(np.linalg.norm(ax)) or 1.0
    down = np.array([-ax[1], ax[0]]) / L
    if down[1] < 0:
        down = -down
    pts = np.vstack([P, P + 1.5 * L * down, c + 2.0 * L * down])
    zone = np.zeros(hsv.shape[:2], np.uint8)
    cv2.fillConvexPoly(zone, cv2.convexHull(np.round(pts).astype(np.int32)), 1)
    for b in by_name.values():
        cv2.circle(zone, (int(round(b.uv[0])), int(round(b.uv[1]))), int(math.ceil(2.0 * b.radius)), 0, -1)
    h, s, v = hsv[:, :, 0], hsv[:, :, 1], hsv[:, :, 2]
    skin = ((h <= 25) | (h >= 165)) & (s >= 30) & (s <= 200) & (v >= 50)
    px = hsv[(zone > 0) & skin]
    if len(px) < MIN_SKIN_PX:
        return px
    # The zone also shows background between and beside the fingers (a red poster, orange
    # or pale skin-coloured clutter), other modes of saturation. Skin is the main mode:
    # keep up to mode + 5 sigma, sigma from the mode's upper side (half-normal MAD).
    sat = px[:, 1].astype(float)
    hist = np.convolve(np.bincount(px[:, 1] // 2, minlength=128), np.ones(5), "same")
    mode = 2.0 * float(np.argmax(hist)) + 1.0
    up = sat[(sat >= mode) & (sat <= mode + 40)] - mode
    sigma = max(4.0, 1.4826 * float(np.median(up))) if len(up) else 4.0
    return px[sat <= mode + 5.0 * sigma]


SKIN_MARGIN = 20  # wanted saturation gap between a marker's floor and the skin's p99
MIN_SKIN_PX = 40  # fewer skin pixels in a marker's bins: no conflict worth measuring


def skin_safe_floor(m: MarkerColor, marker_px: np.ndarray, skin_px: np.ndarray) -> list[str]:
    """Raise ``m``'s saturation floor above the hand's skin in ``m``'s hue bins.

    marker_px / skin_px: (N, 3) HSV. The floor goes to skin p99 + SKIN_MARGIN but never
    above the marker's own 10th percentile (it must keep most of the marker). Returns
    warning lines (small margin, or a marker too skin-like to separate by saturation).
    """
    bins = np.isin(hue_bin(skin_px[:, 0]), m.selected_bins) if len(skin_px) else np.zeros(0, bool)
    sk = skin_px[bins, 1].astype(float)
    if len(sk) < MIN_SKIN_PX:
        return []
    own = marker_px[np.isin(hue_bin(marker_px[:, 0]), m.selected_bins), 1].astype(float)
    if len(own) < 3:
        return []
    skin99 = float(np.percentile(sk, 99))
    own10 = float(np.percentile(own, 10))
    lo = int(max(m.sat_range[0], min(math.ceil(skin99) + SKIN_MARGIN, math.floor(own10))))
    m.sat_range = (lo, m.sat_range[1])
    margin = lo - skin99
    if own10 <= skin99:
        return [f"marker {m.name} is too skin-like: its saturation (10th percentile {own10:.0f}) does "
                f"not clear the skin's (99th percentile {skin99:.0f}) in its hue bins; its mask will "
                f"include skin: use a more saturated marker colour or retune with --pick"]
    if margin < SKIN_MARGIN:
        return [f"marker {m.name}: saturation floor {lo} is only {margin:.0f} above the hand's skin "
                f"(99th percentile {skin99:.0f}) in its hue bins"]
    return []


def build_model(bgr: np.ndarray, by_name: dict[str, Blob]) -> tuple[ColorModel, list[str]]:
    """The colour model from the five named blobs of ``bgr``; (model, warning lines)."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    skin = hand_skin_pixels(hsv, by_name)
    markers, notes = {}, []
    for n in MARKER_NAMES:
        b = by_name[n]
        px = _marker_pixels(hsv, b)
        m = marker_from_hsv(n, px, seed_uv=(float(b.uv[0]), float(b.uv[1])), sat_floor=70)
        m = refine_second_bin(m, hsv)
        markers[n] = m
    model = ColorModel(markers)
    resolve_overlaps(model)
    for n in MARKER_NAMES:  # after overlaps: the floor is measured on the final bins
        notes += skin_safe_floor(model[n], _marker_pixels(hsv, by_name[n]), skin)
    return model, notes


def auto_markers(bgr: np.ndarray, max_blobs: int = 18) -> tuple[ColorModel, list[Blob]]:
    """Find and name the five markers on a start-pose frame (see module docstring).

    Returns the model (with seed_uv = each blob's centroid) and the blobs in MARKER_NAMES
    order; the model's ``notes`` hold warnings. Raises TuneError when fewer than five
    distinct-hue marker blobs are found.
    """
    model, blobs, _ = auto_markers_multi([bgr], max_blobs=max_blobs)
    return model, blobs


def _still(blobs: list[Blob], others: list[list[Blob]]) -> list[Blob]:
    """The blobs that a majority of the other frames also show at the same place and hue
    (the hand is held still in the start pose; moving balls move)."""
    if not others:
        return blobs
    keep = []
    for b in blobs:
        tol = max(3.0, 0.5 * b.radius)
        seen = sum(any(np.linalg.norm(b.uv - o.uv) <= tol and _hue_dist(b.hue, o.hue) < 11 for o in fr)
                   for fr in others)
        if 2 * seen >= len(others):
            keep.append(b)
    return keep


def _agree(a: list[Blob], b: list[Blob]) -> bool:
    """Two named sets (MARKER_NAMES order) put every marker at the same place."""
    return all(np.linalg.norm(x.uv - y.uv) <= max(4.0, 0.6 * x.radius) for x, y in zip(a, b))


def auto_markers_multi(frames: list[np.ndarray], max_blobs: int = 18) -> tuple[ColorModel, list[Blob], int]:
    """``auto_markers`` over several start-pose frames of one camera (the first is the
    frame the user named): (model, blobs in MARKER_NAMES order, index of the frame used).

    Per frame, blobs that do not stay put across the frames are dropped, the best set is
    chosen and named; the set most frames agree on wins (ties: the earlier frame), and
    the model is built from that frame. A frame where a
    passing object merges with a marker, or a background blob wins by chance, is outvoted.
    """
    cands = [candidate_blobs(f, max_blobs) for f in frames]
    sets: list[tuple[int, list[Blob], float]] = []
    for i, bl in enumerate(cands):
        still = _still(bl, cands[:i] + cands[i + 1:])
        if len(still) < 5:
            continue
        best, cost = choose_set(still)
        if best is None:
            continue
        names = name_by_geometry(np.array([b.uv for b in best]))
        by_name = dict(zip(names, best))
        sets.append((i, [by_name[n] for n in MARKER_NAMES], cost))
    if not sets:
        nmax = max(len(c) for c in cands)
        if nmax < 5:
            raise TuneError(f"--auto found only {nmax} saturated round blob(s); need the five markers "
                            "in view (start pose, good light)")
        raise TuneError("--auto found no five blobs of distinct hue; are all five markers visible?")
    votes = [sum(_agree(s, t) for _, t, _ in sets) for _, s, _ in sets]
    # Among the sets most frames agree on, the earliest frame's: nearest the frame the
    # user named as the start pose (and the first frame ``run`` will search).
    k = min(range(len(sets)), key=lambda j: (-votes[j], sets[j][0]))
    i, chosen, _ = sets[k]
    model, notes = build_model(frames[i], dict(zip(MARKER_NAMES, chosen)))
    if len(frames) > 1 and votes[k] * 2 <= len(frames):
        notes.insert(0, f"--auto: only {votes[k]} of {len(frames)} frames agree on the markers; "
                        "check the preview (is the hand still, in the start pose?)")
    model.notes = notes
    return model, chosen, i

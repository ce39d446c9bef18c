"""Building the colour model from a start-pose frame: by picked pixels or automatically.

``model_from_picks``: each marker is sampled around a given pixel (the pixels of the
clicked colour within a small disc).

``auto_markers`` finds the five markers of a right hand in the start pose itself:

1. the round saturated blobs of the frame (:mod:`.autotune_blobs`), ranked by the skin
   around them;
2. the cheapest set of five of distinct hue that can be SPEC's right hand palm-on in the
   start pose (:mod:`.autotune_sets`): balls of one size, fingers up, the thumb on the
   index's side and below, a finger attached to every ball (:mod:`.autotune_layout`). A
   mirrored layout is refused, never named mirrored;
3. each marker checked against the layout of the other four (:func:`verify_set`): one
   that is part of a larger region of its colour, off the layout, or not lit like the
   others, is looked for where the layout puts it as a ball shaded like the others with
   its finger attached (:mod:`.autotune_ball`); when no five round blobs make a hand,
   three or four that do are completed that way (:func:`rescue`), and a note says so;
4. the set is named from the hand geometry (:func:`name_by_geometry`);
5. each marker's saturation floor is raised above the hand's skin in its hue bins
   (:func:`skin_safe_floor`; skin and a red or orange marker share hue bins), never above
   the marker's own 10th percentile; a marker too skin-like to separate is warned about.

A marker that cannot be placed with confidence, five blobs that lie like no right hand,
or a hand that lies like a left one stop with a TuneError naming the problem: an error
is far better than a model tracking a poster or markers named mirrored.

Palm markers (up to three beside the fingertips, :func:`add_palm_markers`): where the hand
model says each sits relative to the fingertips, the five markers' layout fit predicts
its place; the round blob of a hue distinct from the others nearest to it (or a ball
found there) is sampled like a fingertip marker.

``auto_markers_multi`` does this on several start-pose frames (``tune-colors --auto``
reads frames N, N+3, ..., N+15): blobs that do not stay put are dropped (moving balls),
and the named set most frames agree on wins, so one frame where a ball merges with a
marker or a background blob wins by chance is outvoted.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from handrecon.core.errors import HandreconError
from handrecon.markers.autotune_ball import HUE_APART, Ball, ball_template, find_ball, same_place
from handrecon.markers.autotune_blobs import Blob, hue_dist, marker_pixels
from handrecon.markers.autotune_layout import (LAYOUT_GATE, START_POSE, fit_layout, is_right_hand_start_pose,
                                               name_by_geometry, thumb_placement)
from handrecon.markers.autotune_sets import (MAX_BLOBS, candidate_blobs, choose_set, choose_sets, frame_blobs,
                                             mirrored_set_exists, rank_blobs, rescue, set_cost, verify_set)
from handrecon.markers.colors import (MARKER_NAMES, MAX_PALM_MARKERS, N_BINS, ColorModel, MarkerColor, hue_bin,
                                      is_palm_marker_name, marker_from_hsv, resolve_overlaps)
from handrecon.markers.segment import skin_mask

# Re-exported: what callers and tests use from here.
__all__ = ["Ball", "Blob", "LAYOUT_GATE", "START_POSE", "TuneError", "add_palm_markers", "auto_markers",
           "auto_markers_multi", "build_model", "choose_set", "choose_sets", "find_ball", "fit_layout",
           "is_right_hand_start_pose", "model_from_picks", "name_by_geometry", "parse_picks", "rank_blobs",
           "refine_second_bin", "sample_marker", "skin_safe_floor", "thumb_placement"]


class TuneError(HandreconError):
    """Colour tuning could not produce a model from the given frame / picks."""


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
    near = np.array([hue_dist(v, hc) <= 12 for v in hsv[:, 0]])
    px = hsv[inside & near]
    try:
        m = marker_from_hsv(name, px, val_min=val_min, sat_floor=sat_floor, seed_uv=(float(x), float(y)))
    except Exception as exc:  # ConfigError from too few samples
        raise TuneError(f"--pick {name}={x:g},{y:g}: {exc}") from None
    return refine_second_bin(m, cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV))


# The spill side's bin is refused when it admits more clutter than the marker's own bin
# does (it would more than double what the gate lets through besides the marker).
_SPILL_CLUTTER = 1.0


def refine_second_bin(m: MarkerColor, hsv: np.ndarray) -> MarkerColor:
    """When (nearly, > 90 %) all the marker's samples fall in its top bin, the "second bin"
    is a free choice: the neighbour its own samples spill into (its shading and highlight
    move its hue that way) when they spill into one only and that bin admits no more
    clutter pixels of the frame (saturated and bright enough for this marker) than its top
    bin does; else the neighbour that admits fewer. ``hsv``: (H, W, 3) HSV of the frame.

    The marker's own side first: on the other, its edge pixels mixed with the skin or
    background beside it pass the gate on one side of the ball only, which moves its
    centre (a yellow ring marker took the bin towards skin: ring 3.3 mm, 0.8 mm with
    the bin of its own spill)."""
    top = m.selected_bins[0]
    if len(m.selected_bins) < 2 or m.hue_bins[m.selected_bins[1]] > 0.1 * m.hue_bins[top]:
        return m
    lo, hi = (top - 1) % N_BINS, (top + 1) % N_BINS
    ok = (hsv[:, :, 1] >= m.sat_range[0]) & (hsv[:, :, 1] <= m.sat_range[1]) & (hsv[:, :, 2] >= m.val_min)
    counts = np.bincount(hue_bin(hsv[:, :, 0][ok]), minlength=N_BINS)
    own_lo, own_hi = m.hue_bins[lo], m.hue_bins[hi]
    if (own_lo > 0) != (own_hi > 0):
        spill, other = (lo, hi) if own_lo > 0 else (hi, lo)
        if counts[spill] <= _SPILL_CLUTTER * counts[top]:
            m.selected_bins = [top, spill]
            m._lut = None
            return m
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
        if name not in MARKER_NAMES and not is_palm_marker_name(name):
            raise TuneError(f"--pick {p!r}: bad marker name {name!r}; the fingertips are {', '.join(MARKER_NAMES)}, "
                            "a palm marker is named with lower-case letters, digits and _ (e.g. wrist)")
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
    palm = [n for n in out if n not in MARKER_NAMES]
    if len(palm) > MAX_PALM_MARKERS:
        raise TuneError(f"--pick: {len(palm)} palm markers ({', '.join(palm)}); at most {MAX_PALM_MARKERS}")
    return out


def model_from_picks(bgr: np.ndarray, picks: dict[str, tuple[float, float]]) -> ColorModel:
    """All five fingertip markers, and any palm markers, sampled at the given pixels
    (TuneError if a fingertip is missing)."""
    missing = [n for n in MARKER_NAMES if n not in picks]
    if missing:
        palm = [n for n in picks if n not in MARKER_NAMES]
        hint = f" ({', '.join(palm)} taken as palm markers)" if palm else ""
        raise TuneError(f"--pick needs all five fingertip markers; missing {', '.join(missing)}{hint}")
    names = list(MARKER_NAMES) + [n for n in picks if n not in MARKER_NAMES]
    model = ColorModel({n: sample_marker(bgr, n, *picks[n]) for n in names})
    resolve_overlaps(model)
    return model


# --------------------------------------------------------------------------- auto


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
        px = marker_pixels(hsv, b)
        m = marker_from_hsv(n, px, seed_uv=(float(b.uv[0]), float(b.uv[1])), sat_floor=70)
        m = refine_second_bin(m, hsv)
        markers[n] = m
    model = ColorModel(markers)
    resolve_overlaps(model)
    for n in MARKER_NAMES:  # after overlaps: the floor is measured on the final bins
        notes += skin_safe_floor(model[n], marker_pixels(hsv, by_name[n]), skin)
    return model, notes


def auto_markers(bgr: np.ndarray, max_blobs: int = MAX_BLOBS) -> tuple[ColorModel, list[Blob]]:
    """Find and name the five markers on a start-pose frame (see module docstring).

    Returns the model (with seed_uv = each blob's centroid) and the blobs in MARKER_NAMES
    order; the model's ``notes`` hold warnings. Raises TuneError when the five markers
    cannot be found for certain (see :func:`auto_markers_multi`).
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
        seen = sum(any(same_place(b, o) for o in fr) for fr in others)
        if 2 * seen >= len(others):
            keep.append(b)
    return keep


def _agree(a: list[Blob], b: list[Blob]) -> bool:
    """Two named sets (MARKER_NAMES order) put every marker at the same place."""
    return all(np.linalg.norm(x.uv - y.uv) <= max(4.0, 0.6 * x.radius) for x, y in zip(a, b))


def auto_markers_multi(frames: list[np.ndarray], max_blobs: int = MAX_BLOBS) -> tuple[ColorModel, list[Blob], int]:
    """``auto_markers`` over several start-pose frames of one camera (the first is the
    frame the user named): (model, blobs in MARKER_NAMES order, index of the frame used).

    Per frame, blobs that do not stay put across the frames are dropped, the best set is
    chosen and named; the set most frames agree on wins (ties: the earlier frame), and
    the model is built from that frame. A frame where a
    passing object merges with a marker, or a background blob wins by chance, is outvoted.
    Each frame's set must pass :func:`verify_set` (else the next cheapest, else the
    layout rescue, :func:`rescue`); frames showing all five as round blobs are preferred
    to rescued ones. TuneError (naming the marker where one is to blame) when no frame
    gives a set, or when at least half the frames doubt theirs.
    """
    found = [frame_blobs(f) for f in frames]
    cands = [candidate_blobs(bl, max_blobs) for bl in found]
    sets: list[tuple[int, list[Blob], float]] = []
    doubts: list[str] = []
    laid: dict[int, list[str]] = {}  # frame -> markers placed by the layout rescue
    frame_notes: dict[int, list[str]] = {}  # frame -> notes of its check (two balls could be a marker)
    stills: list[list[Blob]] = []
    for i, bl in enumerate(cands):
        still = _still(bl, found[:i] + found[i + 1:])
        stills.append(still)
        if len(still) < 3:
            continue
        hsv = cv2.cvtColor(frames[i], cv2.COLOR_BGR2HSV)
        skin = skin_mask(hsv)
        # The cheapest set of five round blobs that survives the layout check (a cheaper
        # one may hold a fragment of a background object of a marker's colour).
        by_name, why, found_notes = None, "", []
        for best, _ in choose_sets(still) if len(still) >= 5 else []:
            names = name_by_geometry(np.array([b.uv for b in best]))
            by_name, reason, found_notes = verify_set(hsv, skin, dict(zip(names, best)))
            why = why or reason
            if by_name is not None:
                break
        if by_name is None:
            # No such five: a marker in front of an object of its own colour merged with
            # it. Find it where the other markers' layout puts it.
            for k in (4, 3):
                by_name, reason = rescue(hsv, skin, still, k)
                if by_name is not None:
                    by_name, reason, found_notes = verify_set(hsv, skin, by_name)
                why = why or reason
                if by_name is not None:
                    break
        if by_name is None:
            if why:
                doubts.append(why)
            continue
        moved = [n for n in MARKER_NAMES if all(by_name[n] is not b for b in still)]
        if moved:
            laid[i] = moved
        chosen_i = [by_name[n] for n in MARKER_NAMES]
        sets.append((i, chosen_i, set_cost(chosen_i)))
        frame_notes[i] = found_notes
    if not sets and any(mirrored_set_exists(st) for st in stills):
        raise TuneError("--auto: the markers lie like a left hand (the thumb on the little finger's side), "
                        "not SPEC's right hand palm-on; hold the right hand palm to the cameras, fingers up, "
                        "or give all five markers with --pick")
    if not sets or (doubts and len(doubts) * 2 >= len(frames)):
        if doubts:
            name = doubts[0].split(":")[0]
            if name in MARKER_NAMES:
                raise TuneError(f"--auto: {doubts[0]}: is the {name} in front of an object of its own "
                                "colour? move the hand, or give all five markers with --pick")
            raise TuneError(f"--auto: {doubts[0]}; hold the hand still in the start pose (fingers straight "
                            "and up, thumb out), or give all five markers with --pick")
        nmax = max(len(c) for c in found)
        if nmax < 5:
            raise TuneError(f"--auto found only {nmax} saturated round blob(s); need the five markers "
                            "in view (start pose, good light)")
        nmax = max(len(c) for c in cands)
        if nmax < 5:
            raise TuneError(f"--auto found only {nmax} round blob(s) with a finger (skin) attached; need the "
                            "five markers on the fingertips of a hand in the start pose, in good light, or give "
                            "them with --pick")
        raise TuneError("--auto found no five blobs of distinct hue; are all five markers visible?")
    if len(laid) < len(sets):  # frames that show all five as round blobs come first
        sets = [t for t in sets if t[0] not in laid]
    votes = [sum(_agree(s, t) for _, t, _ in sets) for _, s, _ in sets]
    # Among the sets most frames agree on, the earliest frame's: nearest the frame the
    # user named as the start pose (and the first frame ``run`` will search).
    k = min(range(len(sets)), key=lambda j: (-votes[j], sets[j][0]))
    i, chosen, _ = sets[k]
    model, notes = build_model(frames[i], dict(zip(MARKER_NAMES, chosen)))
    notes = frame_notes[i] + notes
    if len(frames) > 1 and votes[k] * 2 <= len(frames):
        notes.insert(0, f"--auto: only {votes[k]} of {len(frames)} frames agree on the markers; "
                        "check the preview (is the hand still, in the start pose?)")
    if i in laid:
        them = "them" if len(laid[i]) > 1 else "it"
        notes.insert(0, f"--auto: {', '.join(laid[i])} found where the hand's layout puts {them}, not as a "
                        f"round blob (in front of an object of the same colour?); check the preview, or give "
                        f"{them} with " + " ".join(f"--pick {n}=X,Y" for n in laid[i]))
    model.notes = notes
    return model, chosen, i


# --------------------------------------------------------------------------- palm markers

PALM_SEARCH = 0.45  # L: how far from its predicted place a palm marker may be (hands differ)
PALM_BALL_FREE = 0.5  # a palm marker found as a ball must stand mostly clear of its colour's region


def add_palm_markers(bgr: np.ndarray, model: ColorModel, by_name: dict[str, Blob],
                     layout: dict[str, tuple[float, float]]) -> list[str]:
    """Find the palm markers ``layout`` names (name -> place in START_POSE's frame, units
    of L, see :func:`handrecon.hand.model.palm_marker_image_layout`) on the start-pose frame
    ``bgr`` whose five fingertip markers are ``by_name``; add each found to ``model``.

    A palm marker is the round blob nearest its predicted place (within PALM_SEARCH L) of
    a hue at least HUE_APART from every marker already taken, else a ball found there
    (:func:`find_ball`, shaded like the fingertip markers, standing mostly clear of its
    colour: a palm marker has no finger to confirm it). Returns one note per marker not found (the run then does without
    it; ``--pick NAME=X,Y`` adds it by hand)."""
    if not layout:
        return []
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    skin = skin_mask(hsv)
    fit, _ = fit_layout({n: b.uv for n, b in by_name.items()}, layout)
    L = float(np.linalg.norm(fit["index"] - fit["little"]))
    r = float(np.median([b.radius for b in by_name.values()]))
    taken = dict(by_name)
    template = ball_template(hsv[:, :, 2], [b.uv for b in by_name.values()], r)
    blobs = frame_blobs(bgr)
    notes = []
    for name in layout:
        p = fit[name]
        search = PALM_SEARCH * L
        hues = [b.hue for b in taken.values()]
        near = [b for b in blobs if np.linalg.norm(b.uv - p) <= search
                and all(hue_dist(b.hue, h) >= HUE_APART for h in hues)
                and 0.4 * r <= b.radius <= 2.5 * r]
        found = min(near, key=lambda b: float(np.linalg.norm(b.uv - p))) if near else None
        if found is None:
            ball = find_ball(hsv, skin, p, r, search, hues, template)
            found = ball.blob if ball is not None and ball.free >= PALM_BALL_FREE else None
        if found is None:
            notes.append(f"--auto: palm marker {name} not found near {p[0]:.0f},{p[1]:.0f} (where the hand "
                         f"model puts it); give it with --pick {name}=X,Y")
            continue
        px = marker_pixels(hsv, found)
        try:
            m = marker_from_hsv(name, px, seed_uv=(float(found.uv[0]), float(found.uv[1])), sat_floor=70)
        except HandreconError:
            notes.append(f"--auto: palm marker {name}: the blob at {found.uv[0]:.0f},{found.uv[1]:.0f} has too "
                         "few saturated pixels to sample; give it with --pick")
            continue
        model.markers[name] = refine_second_bin(m, hsv)
        taken[name] = found
    resolve_overlaps(model)
    skin_px = hand_skin_pixels(hsv, by_name)
    for name in model.palm_names():
        if name in taken:
            notes += skin_safe_floor(model[name], marker_pixels(hsv, taken[name]), skin_px)
    return notes

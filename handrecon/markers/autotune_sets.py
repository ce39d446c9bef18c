"""Which five blobs are the markers of a right hand in the start pose (``--auto``).

:func:`choose_sets`: the cheapest sets of five round blobs of distinct hue
(:func:`set_cost`): balls of one size, compact, the four fingertips on a line, the thumb
where a start-pose thumb is; never a set that is no right hand palm-on (mirrored,
fingers not up) or one where a marker has no finger attached (:mod:`.autotune_layout`).

:func:`verify_set`: each chosen marker against the layout of the other four: one that is
part of a larger region of its colour (a marker in front of an object of its own
colour, or a fragment of the object taken for it), off the layout, or flat where the
others are lit balls, is looked for as a ball where the layout puts it
(:func:`.autotune_ball.find_ball`).

:func:`rescue`: when no five round blobs make a hand (a marker merged with an object of
its colour), three or four that fit the layout are completed by balls found where it
puts the rest (:func:`complete_set`).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from handrecon.markers.autotune_ball import (CONTEXT_DOUBT, HUE_APART, SHADED_CV, BALL_NCC, ball_likeness,
                                             ball_template, blob_shading, context_fraction, find_ball, same_place)
from handrecon.markers.autotune_blobs import Blob, find_blobs
from handrecon.markers.autotune_layout import (FOUR, LAYOUT_GATE, LAYOUT_RESID, THUMB_PLACE, THUMB_TOL,
                                               finger_run, fit_layout, is_right_hand_start_pose, layout_axes,
                                               may_be_marker, name_by_geometry, search_radius, thumb_placement,
                                               unsupported)
from handrecon.markers.colors import HUE_RANGE, MARKER_NAMES

MAX_BLOBS = 40  # candidate blobs per frame (a cluttered room; sets are enumerated by compatibility)
MAX_SPAN_R = 40.0  # no two markers of one hand farther apart than this many marker radii
MAX_SETS = 20000  # compatible sets enumerated at most (the most marker-like blobs' first)
MAX_RESCUE_SETS = 150
RESCUE_TRIES = 8
VERIFY_PASSES = 3


def _compatible(blobs: list[Blob]) -> np.ndarray:
    """(n, n) bool: blob pairs that can be two markers of one hand: hues at least
    HUE_APART apart, areas within 4x, no farther apart than MAX_SPAN_R radii."""
    hue = np.array([b.hue for b in blobs])
    dh = np.abs(hue[:, None] - hue[None]) % HUE_RANGE
    area = np.array([b.area for b in blobs])
    r = np.sqrt(area / math.pi)
    P = np.array([b.uv for b in blobs]).reshape(-1, 2)
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    ok = ((np.minimum(dh, HUE_RANGE - dh) >= HUE_APART)
          & (np.maximum(area[:, None], area[None]) <= 4.0 * np.minimum(area[:, None], area[None]))
          & (D <= MAX_SPAN_R * np.maximum(r[:, None], r[None])))
    np.fill_diagonal(ok, False)
    return ok


def _cliques(ok: np.ndarray, k: int, limit: int = MAX_SETS) -> list[tuple[int, ...]]:
    """Every k-set of indices that are pairwise ``ok`` ((n, n) bool), in lexicographic
    order, the first ``limit`` of them (blobs come best first: those sets hold them)."""
    out: list[tuple[int, ...]] = []

    def grow(cur: list[int], cand: list[int]) -> None:
        if len(cur) == k:
            out.append(tuple(cur))
            return
        for i, j in enumerate(cand):
            if len(cur) + len(cand) - i < k or len(out) >= limit:
                return  # too few left to complete a set, or enough sets
            grow(cur + [j], [x for x in cand[i + 1:] if ok[j, x]])

    grow([], list(range(len(ok))))
    return out


def _sizes_agree(bl: list[Blob]) -> bool:
    """Balls of one size at about one depth: every area within 2x of the median (a blob
    more than 2x off is a bit of background: gaps between fingers, half-hidden clutter)."""
    areas = np.array([b.area for b in bl])
    med = float(np.median(areas))
    return bool(areas.max() <= 2.0 * med and areas.min() >= 0.5 * med)


def _skin_cost(bl: list[Blob]) -> float:
    """0 (every blob has a fingertip's share of skin around it) .. 1 (none). A fingertip
    has skin on one side only (~0.25 of its ring): more is no better (blobs in the gaps
    between fingers are ringed by skin)."""
    return float(np.mean([1.0 - min(1.0, b.skin / 0.25) for b in bl]))


def set_cost(bl: list[Blob]) -> float:
    """Lower is more hand-like; inf for five blobs that cannot be the five markers (sizes
    apart, no right hand in the start pose, a marker with no finger attached)."""
    if not _sizes_agree(bl):
        return np.inf
    P = np.array([b.uv for b in bl])
    names = name_by_geometry(P)
    if not is_right_hand_start_pose(P, names) or unsupported(dict(zip(names, bl))):
        return np.inf
    areas = np.array([b.area for b in bl])
    med = float(np.median(areas))
    r = float(np.median([b.radius for b in bl]))
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    compact = float(np.median(D[np.triu_indices(5, 1)])) / (8.0 * r)
    size = float(np.mean(np.abs(np.log(areas / med))))
    # The four fingers lie roughly on a line across the hand (start pose): residual
    # of the line fit through the four non-thumb points, in marker radii.
    Q = P[[i for i, n in enumerate(names) if n != "thumb"]]
    s = np.linalg.svd(Q - Q.mean(0), compute_uv=False)
    line = float(s[1] / 2.0) / (2.0 * r)
    a, h = thumb_placement(P, names)
    thumb = max(0.0, math.hypot(a - THUMB_PLACE[0], h - THUMB_PLACE[1]) - THUMB_TOL)
    return compact + 1.5 * size + 2.0 * _skin_cost(bl) + 0.7 * line + 1.5 * thumb


def frame_blobs(bgr: np.ndarray) -> list[Blob]:
    """The round blobs of a frame saturated enough to be markers (mean S >= 130)."""
    return [b for b in find_blobs(bgr) if b.sat >= 130]


def candidate_blobs(blobs: list[Blob], max_blobs: int = MAX_BLOBS) -> list[Blob]:
    """The saturated round blobs worth trying as markers (``blobs``: a frame's
    :func:`frame_blobs`): those a finger could be attached to
    (:func:`may_be_marker`: no set holding another could pass), best first (skin capped:
    see :func:`set_cost`; larger blobs first among equals, background specks last)."""
    return rank_blobs([b for b in blobs if may_be_marker(b)], max_blobs)


def rank_blobs(blobs: list[Blob], max_blobs: int = MAX_BLOBS) -> list[Blob]:
    """The ``max_blobs`` most marker-like blobs: some skin around (capped at a fingertip's
    one-sided 0.25, so background specks ringed by skin in the gaps between the fingers
    do not outrank the markers), then the larger."""
    return sorted(blobs, key=lambda b: -(min(b.skin, 0.25) + 0.02 * math.sqrt(b.area)))[:max_blobs]


def choose_set(blobs: list[Blob]) -> tuple[list[Blob] | None, float]:
    """The cheapest five blobs of distinct hue (:func:`set_cost`), or (None, inf)."""
    sets = choose_sets(blobs, 1)
    return sets[0] if sets else (None, np.inf)


def choose_sets(blobs: list[Blob], k: int = 6) -> list[tuple[list[Blob], float]]:
    """The ``k`` cheapest sets of five pairwise compatible blobs (distinct hues, one size,
    one hand's span: :func:`_compatible`) by :func:`set_cost`, cheapest first (fewer
    when fewer sets are possible)."""
    if len(blobs) < 5:
        return []
    found = []
    for combo in _cliques(_compatible(blobs), 5):
        c = set_cost([blobs[i] for i in combo])
        if np.isfinite(c):
            found.append((c, combo))
    found.sort(key=lambda t: t[0])
    return [([blobs[i] for i in combo], c) for c, combo in found[:k]]


def _radius(blobs) -> float:
    return float(np.median([b.radius for b in blobs]))


def _layout_of(hsv: np.ndarray, known: dict[str, Blob]) -> tuple[dict, float, np.ndarray | None]:
    """What the ``known`` markers say of the others: the fitted start-pose layout (name ->
    (2,) px), their median radius px and their shading template (None: no template)."""
    fit, _ = fit_layout({n: b.uv for n, b in known.items()})
    r = _radius(known.values())
    return fit, r, ball_template(hsv[:, :, 2], [b.uv for b in known.values()], r)


def _look_for(hsv: np.ndarray, skin: np.ndarray, name: str, known: dict[str, Blob], layout=None):
    """(ball or None, fitted place, search radius): marker ``name`` looked for as a ball
    (:func:`find_ball`) where the layout of the ``known`` markers puts it: shaded like
    them, its finger attached, of a hue none of them has. ``layout``: their
    :func:`_layout_of`, where the caller has it."""
    fit, r, template = layout or _layout_of(hsv, known)
    right, up = layout_axes(fit)
    search = search_radius(fit, name, r, wide=True)
    ball = find_ball(hsv, skin, fit[name], r, search, [b.hue for b in known.values()], template,
                     finger_run(name, right, up))
    return ball, fit[name], search


def layout_hypotheses(blobs: list[Blob]) -> list[tuple[float, dict[str, Blob]]]:
    """(residual, named blobs) for every naming of ``blobs`` (3 or 4) as a subset of the
    five markers whose layout fits START_POSE within LAYOUT_RESID as a right hand in the
    start pose (:func:`is_right_hand_start_pose` of the fitted layout)."""
    out = []
    P = [b.uv for b in blobs]
    for names in itertools.permutations(MARKER_NAMES, len(blobs)):
        fit, res = fit_layout(dict(zip(names, P)))
        if res > LAYOUT_RESID:
            continue
        if not is_right_hand_start_pose(np.array([fit[n] for n in MARKER_NAMES]), list(MARKER_NAMES)):
            continue
        out.append((res, dict(zip(names, blobs))))
    return out


def complete_set(hsv: np.ndarray, skin: np.ndarray, named: dict[str, Blob],
                 pool: list[Blob] = ()) -> tuple[dict[str, Blob] | None, str]:
    """The missing markers of ``named`` (3 or 4 of the five) found as balls where the
    start-pose layout puts them (:func:`_look_for`; a ball that is a blob of ``pool`` is
    taken as that blob): (all five, "") or (None, reason)."""
    out = dict(named)
    for n in MARKER_NAMES:
        if n in out:
            continue
        ball, p, _ = _look_for(hsv, skin, n, {m: out[m] for m in out})
        if ball is None:
            return None, (f"{n}: no round blob, and no ball with a finger attached where the hand's layout "
                          f"puts it (near {p[0]:.0f},{p[1]:.0f})")
        r = ball.blob.radius
        same = [b for b in pool if same_place(b, ball.blob) and 0.7 * r <= b.radius <= 1.4 * r]
        out[n] = same[0] if same else ball.blob
    return out, ""


def rescue(hsv: np.ndarray, skin: np.ndarray, blobs: list[Blob], k: int,
           tries: int = RESCUE_TRIES) -> tuple[dict[str, Blob] | None, str]:
    """Five markers from ``k`` (3 or 4) of ``blobs`` and balls found where the layout puts
    the rest: the cheapest (:func:`set_cost`) among the ``tries`` best-fitting namings of
    the most marker-like k-sets; (None, why the best-fitting naming failed) if none
    completes.

    ``blobs`` are candidates already (:func:`candidate_blobs`: a finger could be attached
    to each), and only the
    ``MAX_RESCUE_SETS`` k-sets with the most skin around them are fitted (each takes 60
    to 120 namings), so that cluttered frames stay fast."""
    sets = []
    for combo in _cliques(_compatible(blobs), k) if len(blobs) >= k else []:
        bl = [blobs[i] for i in combo]
        if _sizes_agree(bl):
            sets.append((_skin_cost(bl), bl))
    sets.sort(key=lambda t: t[0])
    hyps = []
    for skin_c, bl in sets[:MAX_RESCUE_SETS]:
        for res, named in layout_hypotheses(bl):
            hyps.append((res / LAYOUT_RESID + 2.0 * skin_c, named))
    hyps.sort(key=lambda t: t[0])
    best, bc, why = None, np.inf, ""
    for _, named in hyps[:tries]:
        full, reason = complete_set(hsv, skin, named, blobs)
        if full is None:
            why = why or reason
            continue
        P = np.array([full[m].uv for m in MARKER_NAMES])
        if name_by_geometry(P) != list(MARKER_NAMES):
            continue
        c = set_cost([full[m] for m in MARKER_NAMES])
        if c < bc:
            best, bc = full, c
    return best, ("" if best is not None else why)


def verify_set(hsv: np.ndarray, skin: np.ndarray,
               by_name: dict[str, Blob]) -> tuple[dict[str, Blob] | None, str, list[str]]:
    """Check the chosen markers against the start-pose layout of the other four:
    (set or None, why not, notes).

    A marker's blob is kept when it is a ball like the others (its shading matches
    theirs, :func:`ball_likeness`, or shaded when they give no template), is ringed by
    other colours (:func:`context_fraction` <= CONTEXT_DOUBT) and lies where the others
    put it (:func:`search_radius`). Otherwise it is looked for as a ball there
    (:func:`_look_for`, as far as any hand may put it): one at the blob confirms it; one
    elsewhere replaces a blob that is part of a larger region of its colour or is not a
    ball like the others. Where both are balls like the others, the one nearer the
    layout's place is taken and a note names the marker (two balls could be it). A
    doubtful blob with no ball to replace it: (None, reason naming the marker).
    """
    _, res = fit_layout({n: b.uv for n, b in by_name.items()})
    if res > LAYOUT_GATE:
        return None, (f"the best five blobs do not lie like a hand in the start pose (off its layout by "
                      f"{res:.2f} of the index-little distance)"), []
    out = dict(by_name)
    notes: dict[str, tuple[Blob, str]] = {}
    for _ in range(VERIFY_PASSES):
        # A marker replaced moves the layout the others are checked against: again, until
        # nothing changes (a wrong index also misplaces the thumb's predicted place).
        before = dict(out)
        why = _verify_pass(hsv, skin, out, notes)
        if why:
            return None, why, []
        if all(out[n] is before[n] for n in MARKER_NAMES):
            break
    # A note stands for the blob it took; one a later pass replaced says nothing.
    return out, "", [text for n, (took, text) in notes.items() if out[n] is took]


def _verify_pass(hsv: np.ndarray, skin: np.ndarray, out: dict[str, Blob],
                 notes: dict[str, tuple[Blob, str]]) -> str:
    """One pass of :func:`verify_set` over the five markers of ``out`` (changed in place;
    ``notes``: marker -> (blob taken, note) where two balls could be it): why the set
    fails, or ""."""
    for n in MARKER_NAMES:
        b = out[n]
        others = {m: out[m] for m in MARKER_NAMES if m != n}
        layout = _layout_of(hsv, others)
        fit, r, template = layout
        d = float(np.linalg.norm(b.uv - fit[n]))
        doubtful = context_fraction(hsv, b) > CONTEXT_DOUBT
        like = (ball_likeness(hsv[:, :, 2], b.uv, template) >= BALL_NCC if template is not None
                else blob_shading(hsv, b) >= 0.6 * SHADED_CV)
        if like and not doubtful and d <= search_radius(fit, n, r):
            continue
        ball, p, wide = _look_for(hsv, skin, n, others, layout)
        if ball is None:
            if doubtful and not (like and d <= wide):
                return (f"{n}: its blob at {b.uv[0]:.0f},{b.uv[1]:.0f} is part of a larger region of its "
                        f"colour and no ball with a finger attached lies where the hand puts the {n} "
                        f"(near {p[0]:.0f},{p[1]:.0f})")
            continue  # nothing better: kept
        if same_place(ball.blob, b):
            continue  # the chosen blob is the ball there
        if doubtful or not like:
            out[n] = ball.blob
            continue
        near = float(np.linalg.norm(ball.blob.uv - p)) < d
        took, other = (ball.blob, b) if near else (b, ball.blob)
        out[n] = took
        notes[n] = (took, f"--auto: two balls could be the {n}: took the one at {took.uv[0]:.0f},"
                          f"{took.uv[1]:.0f} (nearer where the hand's layout puts it), not the one at "
                          f"{other.uv[0]:.0f},{other.uv[1]:.0f}; check the preview, or give it with --pick {n}=X,Y")
    return ""


def mirrored_set_exists(blobs: list[Blob]) -> bool:
    """Whether ``blobs`` would hold a right hand's five markers if the image were
    mirrored left to right: the markers lie like a left hand seen palm-on (or a right
    hand seen from its back), which ``--auto`` does not name."""
    def flip(b: Blob) -> Blob:
        runs = None if b.runs is None else np.roll(b.runs[::-1], 1 + len(b.runs) // 2)
        return Blob(np.array([-b.uv[0], b.uv[1]]), b.area, b.hue, b.sat, b.bbox, b.skin, runs)

    return bool(choose_sets([flip(b) for b in blobs], 1))


__all__ = ["FOUR", "MAX_BLOBS", "MAX_RESCUE_SETS", "candidate_blobs", "choose_set", "choose_sets", "complete_set",
           "frame_blobs", "layout_hypotheses", "mirrored_set_exists", "rank_blobs", "rescue", "set_cost", "verify_set"]

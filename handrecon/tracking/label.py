"""Labelling with the hand: which 3D candidate of a marker's colour is that marker.

A candidate pair is judged by physical facts, each a gate and a cost:

* the hand allows it (:class:`handrecon.hand.reach.HandReach`: within its finger's reach
  and plane); before the start pose gives the bases, it lies within a hand's span of
  the other fingertips;
* it moved from where the marker was no more than a fingertip can in the frames since;
* its image radius in each view is the one the ball's learnt size gives at its distance
  from that camera (r = f R / D: one ball has one size at one depth);
* its two rays meet (the rectified rows agree).

The candidate with the least cost among those passing every gate is the marker; none
passing means the marker is not measured this frame (the hand never lets a marker be
tracked on something it cannot be).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from handrecon.core.numeric import floats3, median
from handrecon.hand.reach import HandReach
from handrecon.markers.detect import Blob, Window
from handrecon.stereo.pairing import Pair
from handrecon.tracking.state import MarkerTrack, TrackerConfig


@dataclass(slots=True)
class Scene:
    """What the candidates of one frame are judged against: the hand's reachable sets
    (None before the start pose), the cameras (focal px per view, the right camera's
    centre (3,) mm in the left camera frame) and the other markers' positions this
    frame (name -> (3,) mm)."""

    hand: HandReach | None
    focal: tuple[float, float]
    right_centre: np.ndarray | tuple[float, float, float]
    others: dict[str, np.ndarray]


def distance_to_camera(X, view: int, scene: Scene) -> float:
    """mm from the view's camera centre to ``X`` (3,) mm (an array, or three floats)."""
    x, y, z = floats3(X)
    if view:
        c = scene.right_centre
        x, y, z = x - c[0], y - c[1], z - c[2]
    return math.sqrt(x * x + y * y + z * z)


# A mask's area gives a radius short of the limb's (the gate cuts the blurred edge; a
# partly hidden ball has less of it): a blob measured that way is judged this much looser.
_AREA_RADIUS_TOL = 0.45


def size_error(track: MarkerTrack, view: int, blob: Blob, X, scene: Scene,
               cfg: TrackerConfig) -> float | None:
    """How far the blob is from the ball the marker's learnt size gives at ``X`` (3,) mm
    (an array, or three floats), in one view, as a fraction of its tolerance (over 1:
    refused); None before the size is learnt.

    Two measures: the blob's area against the ball's disc there, judged strictly where it
    is larger (a blob larger than the ball's disc holds something else of its colour,
    whatever circle its limb fit found; a smaller one is a ball partly hidden, or dimly
    lit); and its limb radius against the ball's, judged more loosely both ways (light
    moves where the limb is found by a few per cent)."""
    R = track.radius_mm(view)
    if R is None or blob.found_by == "look":
        return None  # (a look's match says nothing new of its size: it was found by its shading)
    return _size_fraction(blob, scene.focal[view] * R / max(distance_to_camera(X, view, scene), 1.0), cfg.size_tol)


def hand_excess(name: str, X, scene: Scene, cfg: TrackerConfig, first: bool = False) -> float | None:
    """How far (a fraction of the allowance) ``X`` (3,) mm (an array, or three floats)
    lies inside the hand's limit for marker ``name``: 0 deep inside, 1 at the edge; None
    beyond it.

    Before the start pose gives the bases, every fingertip lies within a hand's span of
    the others; and a marker seen for the ``first`` time is taken in the start pose
    (palm to the cameras, fingers straight): at about the others' depth."""
    if scene.hand is not None:
        e = scene.hand.excess(name, X)
        allow = scene.hand.allowance
        return None if e > allow else e / allow
    x, y, z = floats3(X)
    return _start_excess(_others_median(name, scene), first, x, y, z, cfg)


def _start_excess(med: list[float] | None, first: bool, x: float, y: float, z: float,
                  cfg: TrackerConfig) -> float | None:
    """:func:`hand_excess` before the start pose, ``med`` the other markers' median point
    (None when fewer than two: nothing to judge a marker seen for the first time by, so
    it is not taken alone)."""
    if med is None:
        return None if first else 0.0
    mx, my, mz = med
    if math.sqrt((x - mx) ** 2 + (y - my) ** 2 + (z - mz) ** 2) > cfg.hand_span_mm:
        return None
    if not first:
        return 0.0
    dz = abs(z - mz)
    return None if dz > cfg.start_depth_mm else (dz / cfg.start_depth_mm) ** 2


# Cost added to a candidate for how it was found, over the window's own blob.
_ALTERNATIVE = 1.5  # another blob in the window: the marker's blob is usually CAMSHIFT's


def window_candidates(w: Window) -> tuple[list[Blob], list[float]]:
    """A window's blobs to pair (its marker's own blob where clean, then the other
    sizeable ones) and the cost added to each for how it was found."""
    b = w.blob
    if b is not None and not (b.merged or b.doubtful):
        return [b, *w.others], [0.0] + [_ALTERNATIVE] * len(w.others)
    return list(w.others), [_ALTERNATIVE] * len(w.others)


def judge(track: MarkerTrack, pair: Pair, blobs: tuple[Blob, Blob], scene: Scene,
          cfg: TrackerConfig, row_sigma: float = 1.0, pred: tuple[float, float, float] | None = None,
          others: list[list[float]] | None = None) -> float | None:
    """The cost of taking ``pair`` (its blobs in the left and right view) for ``track``'s
    marker, or None when a gate refuses it. ``pred``: the track's predicted position as
    three floats, ``others``: the other markers' points of ``scene`` as three floats each
    (else made here)."""
    if pred is None and track.seen:
        pred = track.predicted_floats()
    return _costs(track, [pair], {pair.li: blobs[0]}, {pair.ri: blobs[1]}, scene, cfg, pred, others, row_sigma)[0]


def _costs(track: MarkerTrack, pairs: list[Pair], left, right, scene: Scene, cfg: TrackerConfig,
           pred: tuple[float, float, float] | None, others: list[list[float]] | None,
           row_sigma: float = 1.0) -> list[float | None]:
    """:func:`judge` of each of ``pairs`` (blobs ``left[p.li]``, ``right[p.ri]``) in one
    call: what does not depend on the pair is worked out once, and each pair's tests run
    on plain floats (numpy's per-call cost on a 3-vector is ~10x the arithmetic, a Python
    call ~0.2 us). Each sum is the one :func:`hand_excess`, :func:`size_error` and
    :func:`distance_to_camera` make, in their order: the same costs to the last bit."""
    name, first, hand = track.name, not track.seen, scene.hand
    if hand is not None:
        allow = hand.allowance
    else:
        med = _others_median(name, scene)
    if track.since >= 10**5:
        pred = None
    if pred is not None:
        px, py, pz = pred
        gate = cfg.motion_gate(track.since + 1)
        sigma = 0.3 * gate
    # Per view: focal px times the learnt radius mm (None before it is learnt).
    R0, R1 = track.radius_mm(0), track.radius_mm(1)
    fR0 = None if R0 is None else scene.focal[0] * R0
    fR1 = None if R1 is None else scene.focal[1] * R1
    cx, cy, cz = floats3(scene.right_centre)
    size_tol = cfg.size_tol
    if others is None:
        others = _other_points(track, scene)
    out: list[float | None] = []
    for p in pairs:
        out.append(None)
        X = p.xyz.tolist()
        x, y, z = X
        if hand is not None:
            e = hand.excess(name, X)
            if e > allow:
                continue
            inside = e / allow
        else:
            inside = _start_excess(med, first, x, y, z, cfg)
            if inside is None:
                continue
        cost = inside * inside
        if pred is not None:
            d = math.sqrt((x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2)
            if d > gate:
                continue
            cost += (d / sigma) ** 2
        bl, br = left[p.li], right[p.ri]
        # (a look's match says nothing new of its size: it was found by its shading)
        if fR0 is not None and bl.found_by != "look":
            e = _size_fraction(bl, fR0 / max(math.sqrt(x * x + y * y + z * z), 1.0), size_tol)
            if e > 1.0:
                continue
            cost += (e / 0.3) ** 2
        if fR1 is not None and br.found_by != "look":
            dx, dy, dz = x - cx, y - cy, z - cz
            e = _size_fraction(br, fR1 / max(math.sqrt(dx * dx + dy * dy + dz * dz), 1.0), size_tol)
            if e > 1.0:
                continue
            cost += (e / 0.3) ** 2
        # One ball seen from two points a few degrees apart has about one size in both views.
        if bl.limb and br.limb:
            lr = abs(math.log(bl.radius / max(br.radius, 0.5)))
            if lr > 2.0 * size_tol:
                continue
            cost += (lr / size_tol) ** 2
        cost += (p.row_error / row_sigma) ** 2
        for ox, oy, oz in others:
            # One place holds one ball. (A point over 8.5 mm off along an axis is over 8 mm
            # away whatever the rounding: the distance is only summed for the near ones.)
            if abs(x - ox) > 8.5 or abs(y - oy) > 8.5 or abs(z - oz) > 8.5:
                continue
            if math.sqrt((x - ox) ** 2 + (y - oy) ** 2 + (z - oz) ** 2) < 8.0:
                break
        else:
            out[-1] = cost
    return out


def _others_median(name: str, scene: Scene) -> list[float] | None:
    """Per coordinate, the median of the other markers' points of ``scene`` (None when
    fewer than two: nothing to judge a marker by before the start pose)."""
    pts = [p for m, p in scene.others.items() if m != name]
    if len(pts) < 2:
        return None
    return [median(p[k] for p in pts) for k in range(3)]


def _size_fraction(blob: Blob, expect: float, size_tol: float) -> float:
    """:func:`size_error` of ``blob`` against the ball's image radius ``expect`` px."""
    e = abs(math.log(max(blob.radius, 0.5) / expect))
    over = 0.5 * math.log(max(blob.area, 1.0) / (math.pi * expect * expect))
    if not blob.limb:  # a mask's radius, short of the limb's (the gate cuts the blurred edge)
        return max(over / size_tol, e / _AREA_RADIUS_TOL)
    return max(over, 0.5 * e) / size_tol


def _other_points(track: MarkerTrack, scene: Scene) -> list[list[float]]:
    """The scene's other markers' points, as three floats each."""
    return [p.tolist() for m, p in scene.others.items() if m != track.name]


def dist(a: np.ndarray, b: np.ndarray) -> float:
    """|a - b| of two (3,) points, in plain floats (numpy's norm costs ~5 us a call)."""
    return _dist(a.tolist(), b.tolist())


def _dist(a, b) -> float:
    """|a - b| of two points given as three floats each."""
    (ax, ay, az), (bx, by, bz) = a, b
    return math.sqrt((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2)


def best_pair(track: MarkerTrack, pairs: list[Pair], left: list[Blob], right: list[Blob], scene: Scene,
              cfg: TrackerConfig, penalties: tuple[list[float], list[float]] | None = None,
              others: list[list[float]] | None = None) -> tuple[Pair, float] | None:
    """The least-cost pair the gates let through, with its cost, or None (the first of
    equal costs). ``penalties``: per left and per right candidate, a cost added for how it
    was found (an alternative blob of the window, a search hit) over the window's own blob;
    ``others``: the other markers' points of ``scene`` as three floats each (else made here)."""
    if not pairs:
        return None
    best = None
    for p, c in zip(pairs, _costs(track, pairs, left, right, scene, cfg,
                                  track.predicted_floats() if track.seen else None, others)):
        if c is None:
            continue
        if penalties is not None:
            c += penalties[0][p.li] + penalties[1][p.ri]
        if best is None or c < best[1]:
            best = (p, c)
    return best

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
from handrecon.markers.detect import Blob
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
    expect = scene.focal[view] * R / max(distance_to_camera(X, view, scene), 1.0)
    e = abs(math.log(max(blob.radius, 0.5) / expect))
    over = 0.5 * math.log(max(blob.area, 1.0) / (math.pi * expect * expect))
    if not blob.limb:  # a mask's radius, short of the limb's (the gate cuts the blurred edge)
        return max(over / cfg.size_tol, e / _AREA_RADIUS_TOL)
    return max(over, 0.5 * e) / cfg.size_tol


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
    pts = [p for m, p in scene.others.items() if m != name]
    if len(pts) < 2:
        # Nothing to judge a marker seen for the first time by: not taken alone.
        return None if first else 0.0
    med = [median(p[k] for p in pts) for k in range(3)]
    x, y, z = floats3(X)
    d = math.sqrt((x - med[0]) ** 2 + (y - med[1]) ** 2 + (z - med[2]) ** 2)
    if d > cfg.hand_span_mm:
        return None
    if not first:
        return 0.0
    dz = abs(z - med[2])
    return None if dz > cfg.start_depth_mm else (dz / cfg.start_depth_mm) ** 2


def judge(track: MarkerTrack, pair: Pair, blobs: tuple[Blob, Blob], scene: Scene,
          cfg: TrackerConfig, row_sigma: float = 1.0, pred: tuple[float, float, float] | None = None,
          others: list[list[float]] | None = None) -> float | None:
    """The cost of taking ``pair`` (its blobs in the left and right view) for ``track``'s
    marker, or None when a gate refuses it. ``pred``: the track's predicted position as
    three floats, ``others``: the other markers' points of ``scene`` as three floats each,
    where the caller judges many pairs of one track (else made here)."""
    # Plain floats throughout: numpy's per-call cost on a 3-vector is ~10x the arithmetic.
    X = pair.xyz.tolist()
    inside = hand_excess(track.name, X, scene, cfg, first=not track.seen)
    if inside is None:
        return None
    cost = inside * inside
    if pred is None and track.seen:
        pred = track.predicted_floats()
    if pred is not None and track.since < 10**5:
        k = track.since + 1  # frames from its last fix to this one
        gate = cfg.motion_gate(k)
        d = _dist(X, pred)
        if d > gate:
            return None
        sigma = 0.3 * gate
        cost += (d / sigma) ** 2
    for v in (0, 1):
        e = size_error(track, v, blobs[v], X, scene, cfg)
        if e is not None:
            if e > 1.0:
                return None
            cost += (e / 0.3) ** 2
    # One ball seen from two points a few degrees apart has about one size in both views.
    if blobs[0].limb and blobs[1].limb:
        lr = abs(math.log(blobs[0].radius / max(blobs[1].radius, 0.5)))
        if lr > 2.0 * cfg.size_tol:
            return None
        cost += (lr / cfg.size_tol) ** 2
    cost += (pair.row_error / row_sigma) ** 2
    if others is None:
        others = _other_points(track, scene)
    for p in others:
        if _dist(X, p) < 8.0:
            return None  # one place holds one ball
    return cost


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
              cfg: TrackerConfig, penalties: tuple[list[float], list[float]] | None = None
              ) -> tuple[Pair, float] | None:
    """The least-cost pair the gates let through, with its cost, or None. ``penalties``:
    per left and per right candidate, a cost added for how it was found (an alternative
    blob of the window, a search hit) over the window's own blob."""
    best = None
    pred = track.predicted_floats() if track.seen and pairs else None
    others = _other_points(track, scene)
    for p in pairs:
        c = judge(track, p, (left[p.li], right[p.ri]), scene, cfg, pred=pred, others=others)
        if c is None:
            continue
        if penalties is not None:
            c += penalties[0][p.li] + penalties[1][p.ri]
        if best is None or c < best[1]:
            best = (p, c)
    return best

"""Whether a marker not tracked may still be where it was: its colour is still there.

A marker is one ball in one place. When its windows stop measuring it because its blob
ran into a region of its own colour (a red ball before a red cup), the ball is most
likely still inside that region, and a clean ball of its colour found elsewhere by the
search is a second object of its colour (another ball, a fruit, a poster) that the hand
may well allow: the thumb's reachable set spans much of the hand. Taking it would track
the marker on that object for as long as the object stays in view. So a search's find
that lies further from the marker's expected place than a marker moves in one frame is
not taken while that place, still inside its finger's reach, shows the marker's colour
in both views (over at least half the disc the ball would cover there).

A marker that moved away, or that something of another colour hides, leaves no colour
at its place and is taken wherever the hand allows it; so is one whose place the hand
has moved away from. What this costs: a marker lost inside a region of its colour that
then leaves it, the hand holding still, is not found by the search elsewhere while that
region stays in view.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from handrecon.markers.segment import gate_bits
from handrecon.tracking.label import Scene, dist, hand_excess
from handrecon.tracking.projection import RawProjector
from handrecon.tracking.state import MarkerTrack, TrackerConfig, camera_distances

# The share of the ball's disc that must show its colour for the place to count as still
# holding it (half: the ball partly behind its own finger, or its rim blurred, still does).
COVER = 0.5


def colour_cover(bgr: np.ndarray, uv: tuple[float, float], r: float, lut: np.ndarray, bit: int) -> float:
    """Share (0..1) of the disc of radius ``r`` px about ``uv`` (x, y) raw px of the (H, W,
    3) BGR view that the marker's colour gate (plane ``bit`` of the tracker's ``lut``,
    :func:`segment.channel_luts`) passes; 0 where the disc leaves the image."""
    H, W = bgr.shape[:2]
    x, y = float(uv[0]), float(uv[1])
    if not (math.isfinite(x) and math.isfinite(y)) or r <= 0:
        return 0.0
    k = int(math.ceil(r))
    x0, y0, x1, y1 = int(x) - k, int(y) - k, int(x) + k + 2, int(y) + k + 2
    if x0 < 0 or y0 < 0 or x1 > W or y1 > H:
        return 0.0
    passed = gate_bits(cv2.cvtColor(bgr[y0:y1, x0:x1], cv2.COLOR_BGR2HSV), lut) & np.uint8(1 << bit)
    yy, xx = np.ogrid[y0:y1, x0:x1]
    disc = (xx - x) ** 2 + (yy - y) ** 2 <= r * r
    n = int(disc.sum())
    return float((passed[disc] > 0).sum()) / n if n else 0.0


def still_there(images: tuple[np.ndarray, np.ndarray], uvs, radii: list[float], lut: np.ndarray,
                bit: int) -> bool:
    """Whether both views still show the marker's colour where it was expected: ``uvs``
    per view (x, y) raw px, ``radii`` per view its expected radius px there."""
    return all(colour_cover(images[v], uvs[v], radii[v], lut, bit) >= COVER for v in (0, 1))


class ColourPersistence:
    """The check for one tracker: its raw projection of both views, focal lengths (px),
    the right camera's centre (mm, left camera frame), colour gates (``lut``, one plane
    per marker) and settings."""

    def __init__(self, projector: RawProjector, focal: tuple[float, float],
                 right_centre: tuple[float, float, float], lut: np.ndarray, cfg: TrackerConfig) -> None:
        self.projector, self.focal, self.right_centre, self.lut, self.cfg = projector, focal, right_centre, lut, cfg

    def elsewhere(self, t: MarkerTrack, X, images, scene: Scene) -> bool:
        """Whether a search's find at ``X`` (3,) mm is further from marker ``t``'s expected
        place than it moves in a frame while that place, still inside its finger's reach,
        shows its colour in both (H, W, 3) BGR ``images``: the marker is likely inside a
        region of its colour there, and the find a second object of its colour."""
        P = t.predicted() if t.seen else None
        if P is None or dist(X, P) <= self.cfg.motion_gate(1):
            return False
        if hand_excess(t.name, P, scene, self.cfg) is None:
            return False  # the hand has moved on from there: the marker cannot be there
        uv = self.projector.project(P[None])
        dists = camera_distances(tuple(P.tolist()), self.right_centre)
        radii = []
        for v, vm in enumerate(t.views):
            R = t.radius_mm(v)
            radii.append(self.focal[v] * R / max(dists[v], 1.0) if R else vm.radius)
        return still_there(images, (uv[0][0], uv[1][0]), radii, self.lut, t.views[0].bit)

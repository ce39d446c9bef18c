"""A marker in front of an object of its own colour in one view: found there by its look.

Colour cannot separate a ball from a look-alike of its colour behind it: the mask is one
blob, and any centre taken from it slides towards the look-alike. The ball's shading still
differs (:mod:`handrecon.markers.look`). Where the other view measures the marker cleanly,
the ball lies on that view's epipolar row, at about the depth the marker's motion predicts:
its look is sought there, along the row, over the disparities that depth allows.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from handrecon.markers.detect import Blob, clip_box
from handrecon.markers.look import cut_template, find_template
from handrecon.markers.search import plane_mask
from handrecon.markers.search_scan import gate_count
from handrecon.stereo.rectify import Rectifier
from handrecon.tracking.projection import RawProjector
from handrecon.tracking.state import MarkerTrack, TrackerConfig

MIN_LOOK_SCORE = 0.8  # agreement with the marker's kept look (see find_template)
# A ball looks the same however the finger turns it: only light and distance change its
# look, so a kept look stays good for seconds (the score still checks every use).
LOOK_FRAMES = 150


def find_by_look(track: MarkerTrack, v: int, blob: Blob, images, rect: Rectifier, pred: np.ndarray,
                 cfg: TrackerConfig, lut: np.ndarray, frame: int, projector: RawProjector | None = None
                 ) -> Blob | None:
    """The marker in the view other than ``v`` (raw (H, W, 3) images of both views), on the
    epipolar row of ``blob`` (view ``v``'s clean measurement), near the disparity of the
    predicted position ``pred`` (3,) mm; None when its look does not match there."""
    depth = float((pred @ rect.R1.T)[2])
    return find_on_row(track, v, blob, images, rect, depth, 0.5 * cfg.motion_gate(track.since + 1), cfg, lut,
                       frame, projector)


def find_on_row(track: MarkerTrack, v: int, blob: Blob, images, rect: Rectifier, depth: float, depth_tol: float,
                cfg: TrackerConfig, lut: np.ndarray, frame: int, projector: RawProjector | None = None
                ) -> Blob | None:
    """The marker in the view other than ``v`` by its look, on the epipolar row of
    ``blob`` (view ``v``'s measurement) at ``depth`` +- ``depth_tol`` mm (rectified Z).
    ``projector``: the tracker's compiled one, to map the row's point back to raw px."""
    o = 1 - v
    vo, vv = track.views[o], track.views[v]
    img = images[o]
    to_rect = rect.left if v == 0 else rect.right
    to_raw_o = rect.raw_right if v == 0 else rect.raw_left
    pr = to_rect(blob.uv[None])[0]
    if depth <= 0:
        return None
    fb = rect.focal * rect.baseline
    d = rect.max_disparity_sign() * fb / depth  # x_left - x_right at that depth
    x = pr[0] - d if v == 0 else pr[0] + d
    # How far the disparity can be off: the depth tolerance, as px.
    span = fb / (depth * depth) * depth_tol
    search = int(min(max(3.0, span), 0.35 * abs(d))) + 2
    r = max(2.0, vo.radius if vo.area > 0 else blob.radius)
    vv_radius = vv.radius if vv.area > 0 else blob.radius
    H, W = img.shape[:2]
    # The ball must be mostly of its colour about there: a view the marker hides from has
    # too few such pixels, and the look's search (~0.25 ms) is spared.
    half = 0.9 * r + search + 2
    guess = _raw_guess(projector, o, x, float(pr[1]), half)
    if guess is None:
        guess = to_raw_o(np.array([[x, pr[1]]]))[0]
    x0, y0, x1, y1 = clip_box(guess[0] - half, guess[1] - half, guess[0] + half + 1, guess[1] + half + 1, W, H)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    if img.flags.c_contiguous:  # one compiled pass (markers.search_scan)
        near = gate_count(img, x0, y0, x1 - x0, y1 - y0, lut.reshape(256, 3), vo.bit)
    else:
        near = cv2.countNonZero(plane_mask(cv2.cvtColor(img[y0:y1, x0:x1], cv2.COLOR_BGR2HSV), lut, vo.bit, 0))
    if near < 0.5 * math.pi * (0.9 * r) ** 2:
        return None
    # Its own look in that view, from its last clean frame there; failing that, its look
    # in the other view now: the two views see the ball some degrees apart, so the
    # highlight sits elsewhere on it (a bias of ~1 px, 4-5 mm of depth), but it is this
    # frame's light and blur.
    found = None
    for tpl in (vo.look if vo.look is not None and frame - vo.look.frame <= LOOK_FRAMES else None,
                cut_template(images[v], blob.uv, vv_radius, frame)):
        if tpl is None:
            continue
        found = find_template(img, tpl, guess, search, MIN_LOOK_SCORE, search_y=int(cfg.row_tol) + 2,
                              floor=MIN_LOOK_SCORE)
        if found is not None and found[1] >= MIN_LOOK_SCORE:
            break
    if found is None or found[1] < MIN_LOOK_SCORE:
        return None
    uv = found[0]
    area = vo.area if vo.area > 0 else blob.area
    rr = math.sqrt(area / math.pi)
    return Blob(uv, (float(uv[0]), float(uv[1])), area, rr,
                (int(uv[0] - rr), int(uv[1] - rr), int(2 * rr) + 1, int(2 * rr) + 1), found_by="look")


_CLEAR_PX = 1e-6  # far beyond the compiled mapping's rounding (~1e-10 px) from OpenCV's


def _raw_guess(projector: RawProjector | None, o: int, x: float, y: float, half: float) -> np.ndarray | None:
    """Raw px (2,) of rectified px (x, y) of view ``o`` by the compiled mapping, where it
    decides what the rectifier's (OpenCV's) would: the guess is only ever used through
    whole pixels (the colour check's box, ``guess`` +- ``half`` through int and ceil; the
    look's search centre, rounded), and each of them is taken only where it lies further
    than :data:`_CLEAR_PX` from where it would flip. None otherwise (the caller asks the
    rectifier)."""
    uv = None if projector is None else projector.unrectified(o, x, y)
    if uv is None:
        return None
    for c in uv:
        if not math.isfinite(c):
            return None
        for e in (c - half, c + half + 1, c + 0.5):  # int / ceil / round's boundaries
            if not abs(e - round(e)) > _CLEAR_PX:
                return None
    return np.array(uv)


def find_near_prediction(track: MarkerTrack, v: int, image: np.ndarray, guess: np.ndarray, rect: Rectifier,
                         pred: np.ndarray, cfg: TrackerConfig, frame: int) -> Blob | None:
    """The marker in view ``v`` (raw image) by its own look near ``guess`` (2,) raw px,
    the projection of its predicted position ``pred`` (3,) mm: for a marker over
    look-alikes in both views, where neither view's colour can say where it is."""
    vm = track.views[v]
    # Its own look in this view; failing that, the other view's (biased by ~1 px where
    # the highlight sits elsewhere on the ball, but a view that never measured the marker
    # cleanly has no look of its own).
    tpl = next((look for look in (vm.look, track.views[1 - v].look)
                if look is not None and frame - look.frame <= LOOK_FRAMES), None)
    if tpl is None or not np.isfinite(guess).all():
        return None
    depth = float((pred @ rect.R1.T)[2])
    # The prediction's uncertainty as px at its depth (the motion gate, halved: a marker
    # fouled in both views for a frame or three has moved little from its prediction).
    search = int(min(max(3.0, rect.focal * 0.5 * cfg.motion_gate(track.since + 1) / max(depth, 1.0)),
                     2.0 * vm.radius)) + 1
    found = find_template(image, tpl, guess, search, MIN_LOOK_SCORE, floor=MIN_LOOK_SCORE)
    if found is None or found[1] < MIN_LOOK_SCORE:
        return None
    uv = found[0]
    rr = vm.radius
    return Blob(uv, (float(uv[0]), float(uv[1])), vm.area, rr,
                (int(uv[0] - rr), int(uv[1] - rr), int(2 * rr) + 1, int(2 * rr) + 1), found_by="look")


def looks_like(track: MarkerTrack, v: int, image: np.ndarray, uv: np.ndarray, frame: int) -> bool | None:
    """Whether the marker's own look in view ``v`` is at ``uv`` (2,) raw px (a ball of its
    colour is not the ball if its shading is another's); None with no recent look."""
    tpl = track.views[v].look
    if tpl is None or frame - tpl.frame > LOOK_FRAMES:
        return None
    # Only the score is asked for: no sub-pixel refinement of the place (it leaves the
    # score as it is, and costs more than the match).
    found = find_template(image, tpl, uv, 3, math.inf, floor=MIN_LOOK_SCORE)
    return found is not None and found[1] >= MIN_LOOK_SCORE

"""A marker never seen yet that no blob search can take out: its ball in front of an
object of its own colour from the first frame (a red thumb on a red saucer), so its
colour mask is one with the object's and it has no clean frame to learn its look from.

What still sets it apart is that it is a ball like the markers already held: the same
size and the same light, so its shading (V) matches theirs, which a flat object of its
colour does not (:func:`handrecon.markers.autotune_ball.find_ball`, what
``tune-colors --auto`` uses for the same case). The tracker looks for it by that where
the start pose's layout puts it in the left view, and on the right view's row at the
held markers' disparity; the pair is then judged by the hand like any other.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from handrecon.markers.autotune_ball import ball_template, find_ball
from handrecon.markers.autotune_blobs import mean_hue
from handrecon.markers.colors import MarkerColor
from handrecon.markers.segment import channel_luts, gate_bits


def _disc_hue(hsv: np.ndarray, uv: np.ndarray, r: float) -> float | None:
    """Mean hue (OpenCV units) of the saturated pixels within 0.6 r of ``uv``."""
    H, W = hsv.shape[:2]
    k = max(1, int(0.6 * r))
    x, y = int(round(uv[0])), int(round(uv[1]))
    if not (0 <= x < W and 0 <= y < H):
        return None
    win = hsv[max(0, y - k):y + k + 1, max(0, x - k):x + k + 1].reshape(-1, 3)
    sat = win[win[:, 1] >= 60]
    return mean_hue(sat[:, 0]) if len(sat) >= 3 else None


def _in_its_colour(hsv: np.ndarray, uv: np.ndarray, r: float, colour: MarkerColor) -> float:
    """Share of the disc of 0.8 r around ``uv`` that the marker's own colour gate passes."""
    H, W = hsv.shape[:2]
    k = max(1, int(math.ceil(0.8 * r)))
    x, y = int(round(uv[0])), int(round(uv[1]))
    x0, y0, x1, y1 = max(0, x - k), max(0, y - k), min(W, x + k + 1), min(H, y + k + 1)
    if x1 <= x0 or y1 <= y0:
        return 0.0
    win = hsv[y0:y1, x0:x1]
    yy, xx = np.mgrid[y0:y1, x0:x1]
    disc = (xx - uv[0]) ** 2 + (yy - uv[1]) ** 2 <= (0.8 * r) ** 2
    passed = gate_bits(win, channel_luts([colour])) > 0
    return float(passed[disc].mean()) if disc.any() else 0.0


def ball_by_shading(bgr: np.ndarray, guess: np.ndarray, radius: float, search: float,
                    held: list[tuple[np.ndarray, float]], colour: MarkerColor) -> np.ndarray | None:
    """(2,) raw px of the ball most like the held markers' within ``search`` px of
    ``guess`` in the (H, W, 3) BGR view, or None. ``held``: the held markers' (raw px
    centre, radius px) in this view; ``radius``: the ball's expected radius px;
    ``colour``: the marker's colour model, which most of the ball's disc must pass (a
    ball lit like the others but of another colour is not this marker)."""
    if len(held) < 2 or radius < 2.0:
        return None
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    template = ball_template(hsv[:, :, 2], [uv for uv, _ in held], radius)
    if template is None:
        return None  # flat balls: no shading to tell them from a flat object
    hues = [h for uv, r in held if (h := _disc_hue(hsv, uv, r)) is not None]
    skin = np.zeros(hsv.shape[:2], np.uint8)  # the shading and the colour gate decide
    ball = find_ball(hsv, skin, np.asarray(guess, float), radius, search, hues, template)
    if ball is None or not math.isfinite(float(ball.blob.uv[0])):
        return None
    uv = np.asarray(ball.blob.uv, float)
    return uv if _in_its_colour(hsv, uv, radius, colour) >= 0.5 else None

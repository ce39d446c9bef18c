"""Batched window gating: HSV boxes, the shared strip, the spur opening."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handrecon.colors import MarkerColor
from handrecon.segment import channel_luts, forward_neighbour_filter, gate_bits, hsv_boxes
from handrecon.window_gate import gate_windows

MARKERS = [
    MarkerColor("thumb", [0.0] * 16, [0, 15], (90, 255), val_min=40),    # red, across 0/180
    MarkerColor("index", [0.0] * 16, [5, 6], (120, 240), val_min=60),
    MarkerColor("middle", [0.0] * 16, [2, 9], (60, 255), val_min=30),    # two separate bins
    MarkerColor("ring", [0.0] * 16, [11], (150, 255), val_min=0),
    MarkerColor("little", [0.0] * 16, [], (60, 255), val_min=40),        # nothing selected
]


def _in_boxes(hsv: np.ndarray, boxes) -> np.ndarray:
    m = np.zeros(hsv.shape[:2], bool)
    for lo, hi in boxes:
        m |= cv2.inRange(hsv, lo, hi) > 0
    return m


def test_hsv_boxes_pass_exactly_what_the_lookup_gate_passes() -> None:
    rng = np.random.default_rng(0)
    hsv = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    hsv[:, :, 0] = rng.integers(0, 180, (64, 96))
    bits = gate_bits(hsv, channel_luts(MARKERS))
    for k, m in enumerate(MARKERS):
        np.testing.assert_array_equal(_in_boxes(hsv, hsv_boxes(m)), (bits >> k) & 1 > 0, err_msg=m.name)
    assert len(hsv_boxes(MARKERS[0])) == 2 and len(hsv_boxes(MARKERS[2])) == 2


def _reference(bgr: np.ndarray, marker: MarkerColor, box, L: int) -> np.ndarray:
    """One window on its own: gate, neighbour search, 0/255."""
    x0, y0, x1, y1 = box
    hsv = cv2.cvtColor(np.ascontiguousarray(bgr[y0:y1, x0:x1]), cv2.COLOR_BGR2HSV)
    g = forward_neighbour_filter(gate_bits(hsv, channel_luts([marker])), L)
    return np.where(g > 0, 255, 0).astype(np.uint8)


def _scene(rng: np.random.Generator) -> np.ndarray:
    img = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    for _ in range(12):  # saturated blobs of assorted hues on the noise
        hue = int(rng.integers(0, 180))
        colour = cv2.cvtColor(np.uint8([[[hue, 230, 220]]]), cv2.COLOR_HSV2BGR)[0, 0].tolist()
        cv2.circle(img, (int(rng.integers(0, 160)), int(rng.integers(0, 120))), int(rng.integers(2, 12)),
                   colour, -1)
    return img


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_gate_windows_equals_each_window_on_its_own(seed: int) -> None:
    rng = np.random.default_rng(seed)
    views = []
    for _ in range(2):
        bgr = _scene(rng)
        items = []
        for bit in range(4):
            x0, y0 = int(rng.integers(0, 120)), int(rng.integers(0, 80))
            box = (x0, y0, x0 + int(rng.integers(4, 40)), y0 + int(rng.integers(4, 40)))
            items.append((bit, hsv_boxes(MARKERS[bit]), box, 0))
        items.append((1, hsv_boxes(MARKERS[1]), None, 0))  # an empty window keeps its slot
        views.append((bgr, items))
    out = gate_windows(views, 2)
    for (bgr, items), got in zip(views, out):
        assert got[-1] is None
        for (bit, _, box, _), g in zip(items[:-1], got[:-1]):
            np.testing.assert_array_equal(g.mask, _reference(bgr, MARKERS[bit], box, 2))
            x0, y0, x1, y1 = box
            np.testing.assert_array_equal(g.hsv, cv2.cvtColor(np.ascontiguousarray(bgr[y0:y1, x0:x1]),
                                                              cv2.COLOR_BGR2HSV))
            np.testing.assert_array_equal(g.tile[:y1 - y0, g.col:g.col + x1 - x0], bgr[y0:y1, x0:x1])


def test_opening_cuts_a_touching_stripe_and_keeps_the_disc_outline() -> None:
    index = MARKERS[1]
    colour = cv2.cvtColor(np.uint8([[[62, 200, 200]]]), cv2.COLOR_HSV2BGR)[0, 0].tolist()
    bgr = np.full((60, 60, 3), 90, np.uint8)
    cv2.circle(bgr, (30, 30), 10, colour, -1)
    cv2.line(bgr, (40, 30), (59, 30), colour, 2)  # a cable of the marker's colour
    disc = np.zeros((60, 60), np.uint8)
    cv2.circle(disc, (30, 30), 10, 255, -1)
    (g,), = gate_windows([(bgr, [(0, hsv_boxes(index), (0, 0, 60, 60), 7)])], 2)
    assert (g.mask[30, 45:58] > 0).all()  # the stripe passes the colour gate ...
    assert not (g.clean[28:33, 45:58] > 0).any()  # ... and the opening cuts it off
    np.testing.assert_array_equal(g.clean & disc, disc)  # every disc pixel kept
    assert np.count_nonzero(g.clean & ~disc) <= 6  # at most the stripe's root

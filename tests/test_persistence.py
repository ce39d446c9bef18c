"""Whether a marker's colour is still at its expected place (:mod:`handrecon.tracking.persistence`),
on drawn images whose covered share is known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handrecon.markers.colors import MarkerColor
from handrecon.markers.segment import channel_luts
from handrecon.tracking.persistence import COVER, colour_cover, still_there

# Hue bin 0 (OpenCV hue 0-11) at full saturation: a red marker.
RED = MarkerColor("thumb", [1.0] + [0.0] * 15, [0], (120, 255), val_min=40)
LUT = channel_luts([RED])
BGR_RED, BGR_GREY = (30, 30, 210), (128, 128, 128)


def _image(split_x: int | None) -> np.ndarray:
    """200 x 200 grey; red from column ``split_x`` on (None: no red)."""
    img = np.full((200, 200, 3), BGR_GREY, np.uint8)
    if split_x is not None:
        img[:, split_x:] = BGR_RED
    return img


def test_cover_is_the_drawn_share_of_the_disc() -> None:
    r = 12.0
    assert colour_cover(_image(0), (100.0, 100.0), r, LUT, 0) == pytest.approx(1.0)
    assert colour_cover(_image(None), (100.0, 100.0), r, LUT, 0) == 0.0
    # The red edge through the disc's centre: half of it (pixel centres on the edge count
    # as red, a column's worth of the disc).
    half = colour_cover(_image(100), (100.0, 100.0), r, LUT, 0)
    assert half == pytest.approx(0.5, abs=2 * r / (math.pi * r * r) + 0.01)
    # The edge at distance r/2 from the centre: the circular segment's share.
    seg = colour_cover(_image(106), (100.0, 100.0), r, LUT, 0)
    h = 0.5 * r
    closed = (r * r * math.acos(h / r) - h * math.sqrt(r * r - h * h)) / (math.pi * r * r)
    assert seg == pytest.approx(closed, abs=2 * r / (math.pi * r * r) + 0.01)


def test_other_colours_and_places_off_the_image_count_as_absent() -> None:
    green = np.full((200, 200, 3), (30, 210, 30), np.uint8)
    assert colour_cover(green, (100.0, 100.0), 12.0, LUT, 0) == 0.0
    assert colour_cover(_image(0), (5.0, 100.0), 12.0, LUT, 0) == 0.0  # disc leaves the image
    assert colour_cover(_image(0), (float("nan"), 100.0), 12.0, LUT, 0) == 0.0


def test_still_there_needs_the_colour_in_both_views() -> None:
    red, grey = _image(0), _image(None)
    at = ((100.0, 100.0), (100.0, 100.0))
    assert still_there((red, red), at, (10.0, 10.0), LUT, 0)
    assert not still_there((red, grey), at, (10.0, 10.0), LUT, 0)
    assert not still_there((grey, red), at, (10.0, 10.0), LUT, 0)
    # Under the share that counts, in one view: not there.
    edge = _image(100 + 8)  # the disc of 10 px mostly grey
    assert colour_cover(edge, (100.0, 100.0), 10.0, LUT, 0) < COVER
    assert not still_there((red, edge), at, (10.0, 10.0), LUT, 0)

"""Pinch events with hysteresis, their points-file keys and their overlay."""

from __future__ import annotations

import numpy as np
import pytest

from handrecon import FINGERS
from handrecon.core.errors import HandreconError
from handrecon.loop.pinch import PinchConfig, PinchDetector, parse_pinch
from handrecon.loop.points_file import frame_record, validate_record, with_pinch
from handrecon.view.video_sink import draw_tracking_overlay

THUMB = np.array([0.0, 0.0, 450.0])
DIRECTION = np.array([0.6, -0.8, 0.0])  # any unit vector: the gap is a distance


def tips_at(gaps: dict[str, float | None], radius: float = 7.0) -> dict[str, np.ndarray | None]:
    """Marker centres with each finger's surface gap to the thumb as given (None: lost)."""
    tips: dict[str, np.ndarray | None] = {"thumb": THUMB.copy()}
    for k, f in enumerate(FINGERS[1:]):
        g = gaps.get(f, 80.0 + 10 * k)
        tips[f] = None if g is None else THUMB + (g + 2 * radius) * DIRECTION
    return tips


def test_hysteresis_on_a_kinematic_sequence():
    """The index closes on the thumb, hovers between the thresholds, opens, closes again;
    the middle finger hovers at 20 mm all along and never pinches."""
    # index gap per frame (mm) and the state the thresholds 15 / 25 mm imply.
    gaps = [40, 30, 20, 16, 15.5, 14.9, 10, 5, 12, 18, 24, 24.9, 20, 25.0, 25.1, 30, 22, 14, 26]
    expected = [False] * 5 + [True] * 9 + [False] * 3 + [True, False]
    det = PinchDetector(PinchConfig(start_mm=15, end_mm=25, marker_radius_mm=7))
    got, starts, ends, middle = [], [], [], []
    for k, g in enumerate(gaps):
        s = det.update(tips_at({"index": g, "middle": 20.0}), k / 30)
        got.append(s.active["index"])
        middle.append(s.active["middle"])
        starts += [k] * ("index" in s.started)
        ends += [k] * ("index" in s.ended)
        assert s.gap_mm["index"] == pytest.approx(g, abs=1e-9)
    assert got == expected
    assert starts == [5, 17] and ends == [14, 18]
    assert not any(middle)


def test_the_marker_radius_counts_twice():
    # Centres 28 mm apart: a 14 mm gap with 7 mm balls (pinch), 20 mm with 4 mm balls (not).
    for radius, pinching in ((7.0, True), (4.0, False)):
        det = PinchDetector(PinchConfig(marker_radius_mm=radius))
        tips = {"thumb": THUMB, "index": THUMB + 28.0 * DIRECTION}
        assert det.update(tips, 0.0).active["index"] is pinching


def test_a_lost_marker_holds_the_pinch_for_hold_s_then_ends_it():
    det = PinchDetector(PinchConfig(hold_s=0.5))
    assert det.update(tips_at({"index": 5.0}), 0.0).active["index"]
    held = [det.update(tips_at({"index": None}), k / 30).active["index"] for k in range(1, 30)]
    # Lost from t = 1/30: held while t - 1/30 <= 0.5 s, i.e. through frame 16.
    assert held == [True] * 16 + [False] * 13
    assert det.update(tips_at({"index": None}), 1.0).gap_mm["index"] is None
    # A lost marker never starts a pinch.
    det2 = PinchDetector()
    assert not det2.update(tips_at({"index": None}), 0.0).active["index"]


def test_settings():
    assert parse_pinch("off") is None
    c = parse_pinch("10,20", marker_radius_mm=5.0)
    assert (c.start_mm, c.end_mm, c.marker_radius_mm) == (10.0, 20.0, 5.0)
    for bad in ("20,10", "15", "a,b", "15,25,30"):
        with pytest.raises(HandreconError, match="pinch"):
            parse_pinch(bad)


def _record():
    markers = {f: {"uv_left": [10.0, 20.0], "uv_right": [5.0, 20.0], "xyz": [1.0, 2.0, 3.0],
                   "state": "tracked"} for f in FINGERS}
    return frame_record(0, 0.0, markers, {}, {})


def test_points_file_keys():
    rec = with_pinch(_record(), {"index": True, "ring": False}, {"index": 3.14159, "middle": None})
    assert rec["pinch"] == {"index": True, "middle": False, "ring": False, "little": False}
    assert rec["pinch_mm"] == {"index": 3.14, "middle": None, "ring": None, "little": None}
    assert validate_record(rec) == []
    rec["pinch"]["index"] = 1
    assert any("pinch" in e for e in validate_record(rec))
    # Keys a reader does not know are not an error.
    rec2 = _record()
    rec2["something_new"] = {"a": 1}
    assert validate_record(rec2) == []


def test_overlay_joins_pinching_markers():
    img = np.zeros((120, 160, 3), np.uint8)
    pts = {"thumb": (40.0, 60.0), "index": (120.0, 60.0)}
    states = {f: "tracked" for f in FINGERS}
    colors = {f: (0, 0, 255) for f in FINGERS}
    off = draw_tracking_overlay(img, {}, states, pts, colors)
    on = draw_tracking_overlay(img, {}, states, pts, colors, pinch={"index": True, "middle": False})
    mid = (60, 80)  # halfway between the two markers, away from the legend and the crosses
    assert tuple(on[mid]) == (255, 255, 255) and tuple(off[mid]) == (0, 0, 0)
    # The legend gains a line naming the pinch (white text below the five marker lines).
    legend_row = slice(16 * 5 + 4, 16 * 6 + 4)
    assert on[legend_row, :60].max() == 255 and off[legend_row, :60].max() == 0


def test_gaps_are_the_centres_distance_to_the_bit_less_two_radii():
    """The gaps come from one array step for all fingers; each is, to the last bit, the
    norm numpy gives the finger's offset from the thumb (the thresholds are compared with
    it), for any mix of lost and present markers."""
    rng = np.random.default_rng(5)
    det = PinchDetector(PinchConfig())
    for k in range(300):
        xyz = {f: rng.normal(0.0, 60.0, 3) + (0.0, 0.0, 450.0) for f in FINGERS}
        for f in FINGERS[1:]:
            if rng.random() < 0.2:
                xyz[f] = None
        state = det.update(xyz, k / 30)
        for f in FINGERS[1:]:
            want = (None if xyz[f] is None
                    else float(np.linalg.norm(xyz[f] - xyz["thumb"])) - 2.0 * det.config.marker_radius_mm)
            assert state.gap_mm[f] == want

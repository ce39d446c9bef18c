"""Marker candidates beyond the windows (:mod:`handrecon.markers.search`): the coarse
pass finds what a full-resolution pass finds, and blobs are marker discs, not stripes."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from handrecon.markers.search import blobs, find_candidates
from handrecon.synth.rig import StereoRig
from handrecon.synth.scene import FINGERS
from tracker_scenes import picked_model, pose_frames, sequence


@pytest.mark.parametrize("step", [2, 4])
def test_half_resolution_search_finds_what_the_full_search_finds(step: int) -> None:
    """The coarse search (a gate on every step-th pixel to find colour patches, then
    full-resolution patches) returns the same blobs, with the same centroids, as one
    full-resolution pass, on a 640x480 rendered frame with marker-coloured clutter."""
    rig, frames = sequence(2, "alt", 640, 1, marker_colored=6)
    img = frames[0][1]
    model = picked_model(frames)
    names = list(FINGERS)
    fine = find_candidates(img, model, names, coarse=False)
    fast = find_candidates(img, model, names, coarse=True, coarse_step=step)
    for n in names:
        a = sorted((round(float(c.uv[0]), 6), round(float(c.uv[1]), 6), c.area) for c in fine[n])
        b = sorted((round(float(c.uv[0]), 6), round(float(c.uv[1]), 6), c.area) for c in fast[n])
        assert a == b, n


def test_blobs_take_discs_out_of_elongated_blobs_but_not_out_of_stripes_or_areas() -> None:
    m = np.zeros((120, 200), np.uint8)
    cv2.circle(m, (60, 60), 9, 255, -1)
    cv2.line(m, (0, 46), (199, 50), 255, 4)  # touches the disc
    cs = blobs(m, 4, min_disc_r=4.5)
    assert len(cs) == 1 and np.linalg.norm(cs[0].uv - (60, 60)) < 1.0
    assert 0.7 < cs[0].area / (math.pi * 81) < 1.3
    stripe = np.zeros_like(m)
    cv2.line(stripe, (0, 48), (199, 52), 255, 5)
    assert blobs(stripe, 4, min_disc_r=4.5) == []
    cv2.line(m, (40, 0), (50, 119), 255, 5)  # a second one, touching it on the left
    cs = blobs(m, 4, min_disc_r=4.5)
    assert len(cs) == 1 and np.linalg.norm(cs[0].uv - (60, 60)) < 1.0
    band = np.zeros_like(m)
    band[40:80, :] = 255  # a long same-coloured poster edge: no marker anywhere in it
    assert blobs(band, 4, min_disc_r=4.5) == []


def test_a_marker_touched_by_a_stripe_of_its_colour_is_a_candidate_at_its_visible_centre() -> None:
    """A 3 mm stripe of the thumb's colour touches the thumb marker in a rendered frame: the
    search's candidate is the disc inside the elongated blob, at the centroid of the
    marker's visible pixels (within 1.5 px: a stripe along the edge widens the disc there)."""
    from handrecon.synth.scene import Occluder, hand_joints

    rig = StereoRig.make(seed=1)
    tip = hand_joints(np.array([rig.baseline_mm / 2, 10.0, 420.0]))["thumb"][3]
    a, b = tip + (-60.0, -8.2, 8.0), tip + (60.0, -8.2, 8.0)
    (clear,), pal = pose_frames(rig, [np.zeros(3)], [])
    model = picked_model([(0, clear[0], clear[1], clear[2], None)])
    (frame,), _ = pose_frames(rig, [np.zeros(3)], [Occluder(a=a, radius=1.5, colour=pal["thumb"], b=b)])
    for v, side in ((0, "left"), (1, "right")):
        cs = find_candidates(frame[v], model, ["thumb"])["thumb"]
        true = frame[2]["thumb"][side]["uv"]
        assert min(np.linalg.norm(c.uv - true) for c in cs) < 1.5, side


@pytest.mark.parametrize("L", [0, 1, 3, 5])
def test_one_plane_gate_is_the_lut_gate_search_and_compare(L: int) -> None:
    """The compiled one-plane mask is what gate_bits, forward_neighbour_filter and
    cv2.compare give for that plane, on random colour images of odd sizes."""
    from handrecon.markers.search import plane_mask
    from handrecon.markers.segment import forward_neighbour_filter, gate_bits

    rng = np.random.default_rng(L)
    for trial in range(6):
        h, w = int(rng.integers(1, 90)), int(rng.integers(1, 150))
        hsv = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        hsv[rng.random((h, w)) < 0.4] = (20, 200, 200)  # patches that pass
        lut = rng.integers(0, 256, (256, 1, 3), dtype=np.uint8)
        lut[20, 0, 0] = lut[200, 0, 1] = lut[200, 0, 2] = 255
        for bit in (0, 3, 7):
            bits = gate_bits(hsv, lut) & np.uint8(1 << bit)
            ref = cv2.compare(forward_neighbour_filter(bits, L) if L else bits, 0, cv2.CMP_GT)
            assert np.array_equal(plane_mask(hsv, lut, bit, L), ref)

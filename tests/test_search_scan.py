"""The search region's compiled scan (:mod:`handrecon.markers.search_scan`) against
OpenCV's own functions: its gate against cvtColor and the LUT gate (the HSV conversion
itself, :mod:`handrecon.markers.hsv`, is tested on every 8-bit colour in
test_window_gate), its morphology against erode / dilate / morphologyEx, its labelling
against connectedComponentsWithStats (BBDT), and a lost marker's search through it
against the same search through OpenCV's calls."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handrecon.markers import search_scan as S
from handrecon.markers.search import find_candidates
from handrecon.markers.segment import channel_luts, gate_bits
from handrecon.synth.scene import FINGERS
from tracker_scenes import picked_model, sequence


def _masks(rng: np.random.Generator, n: int):
    """Random 0/1 masks: speckle of any density, and smooth blobs (what gates give)."""
    for i in range(n):
        h, w = (int(v) for v in rng.integers(1, 70, 2))
        w = w if i % 3 else w + 100  # rows of two and three 64-bit words
        if i % 2:
            m = rng.random((h, w)) < rng.uniform(0.05, 0.95)
        else:
            m = cv2.GaussianBlur((rng.random((h, w)) * 255).astype(np.uint8), (0, 0), 2.0) > 128
        yield m.astype(np.uint8)


@pytest.mark.parametrize("k", [3, 5, 7])
def test_morphology_is_opencvs_with_its_default_border(k: int) -> None:
    se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    half = S.row_halves(se)
    for m in _masks(np.random.default_rng(k), 400):
        m255, w = m * 255, m.shape[1]
        p = S.pack(m)
        assert np.array_equal(S.unpack(p, w), m)
        assert np.array_equal(S.unpack(S._morph(p, w, half, True), w) * 255, cv2.erode(m255, se))
        assert np.array_equal(S.unpack(S._morph(p, w, half, False), w) * 255, cv2.dilate(m255, se))
        opened = S._morph(S._morph(p, w, half, True), w, half, False)
        assert np.array_equal(S.unpack(opened, w) * 255, cv2.morphologyEx(m255, cv2.MORPH_OPEN, se))


def test_labelling_is_opencvs_bbdt_on_the_box_and_on_the_whole_mask() -> None:
    for m in _masks(np.random.default_rng(7), 1500):
        m255 = m * 255
        bx, by, bw, bh = cv2.boundingRect(m255)
        n, lab, stats, cents, box = S.label_box(S.pack(m), m.shape[1], True, S.CTZ)
        if bw == 0:
            assert n == 1 and box == (0, 0, 0, 0)
            continue
        rn, rlab, rstats, rcents = cv2.connectedComponentsWithStatsWithAlgorithm(
            m255[by:by + bh, bx:bx + bw], 8, cv2.CV_32S, cv2.CCL_BBDT)
        assert box == (bx, by, bw, bh) and n == rn
        assert np.array_equal(lab, rlab) and np.array_equal(stats[1:], rstats[1:])
        assert np.array_equal(cents[1:], rcents[1:])  # to the last bit
        # Numbered as OpenCV numbers them on the whole mask (its blocks start at its corner).
        n, _, stats, _, (ox, oy, _, _) = S.label_box(S.pack(m), m.shape[1], False, S.CTZ)
        rn, _, rstats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(m255, 8, cv2.CV_32S, cv2.CCL_BBDT)
        stats[1:, 0] += ox
        stats[1:, 1] += oy
        assert n == rn and np.array_equal(stats[1:], rstats[1:])


def test_gate_is_cvtcolor_and_the_lut_gate_on_every_step_th_pixel() -> None:
    rig, frames = sequence(2, "alt", 640, 1, marker_colored=6)
    img = np.ascontiguousarray(frames[0][1])
    model = picked_model(frames)
    lut = channel_luts([model[n] for n in model.all_names()])
    lut3 = np.ascontiguousarray(lut.reshape(256, 3))
    rng = np.random.default_rng(3)
    for _ in range(60):
        x, y = int(rng.integers(0, 600)), int(rng.integers(0, 440))
        w, h = int(rng.integers(1, 640 - x)), int(rng.integers(1, 480 - y))
        step = int(rng.integers(1, 4))
        bit = int(rng.integers(0, len(model.all_names())))
        sub = img[y:y + h:step, x:x + w:step]
        want = (gate_bits(cv2.cvtColor(np.ascontiguousarray(sub), cv2.COLOR_BGR2HSV), lut) >> bit) & 1
        ws = -(-w // step)
        got = S.unpack(S._gate(img, x, y, -(-h // step), ws, step, lut3, bit), ws)
        assert np.array_equal(got, want)
        if step == 1:
            assert S.gate_count(img, x, y, w, h, lut3, bit) == cv2.countNonZero(want)


def test_a_lost_markers_search_is_the_one_opencvs_calls_give() -> None:
    """find_candidates for one marker, without skin or neighbour search, on random regions
    of a rendered frame with marker-coloured clutter (coarse and full-resolution): the
    compiled scan (a C-contiguous image) gives the candidates, in order, that OpenCV's
    calls give (the same pixels as a strided view, which the scan does not take)."""
    rig, frames = sequence(2, "alt", 640, 1, marker_colored=6)
    img = np.ascontiguousarray(frames[0][1])
    padded = np.zeros((img.shape[0], img.shape[1] + 1, 3), np.uint8)
    padded[:, :-1] = img
    strided = padded[:, :-1]
    assert not strided.flags.c_contiguous
    model = picked_model(frames)
    lut = channel_luts([model[n] for n in model.all_names()])
    rng = np.random.default_rng(5)
    seen = 0
    for i in range(160):
        x, y = int(rng.integers(0, 600)), int(rng.integers(0, 440))
        region = (x, y, int(rng.integers(2, 400)), int(rng.integers(2, 400)))  # may pass the image's edge
        if i < 10:
            region = (0, 0, 640, 480)  # the whole view: coarse patches
        name = [FINGERS[i % len(FINGERS)]]
        radius = None if i % 3 else (3.0, 15.0)
        a = find_candidates(img, model, name, lut, region, min_extent=2, radius=radius, skin=False)
        b = find_candidates(strided, model, name, lut, region, min_extent=2, radius=radius, skin=False)
        key = [[(c.uv.tolist(), c.area, tuple(int(v) for v in c.bbox)) for c in d[name[0]]] for d in (a, b)]
        assert key[0] == key[1], region
        seen += len(key[0])
    assert seen > 30  # the regions held candidates to compare

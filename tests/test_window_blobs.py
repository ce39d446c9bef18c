"""The compiled detection pass against OpenCV: CAMSHIFT against ``cv2.CamShift``, the run
labelling against ``cv2.connectedComponentsWithStats``, the weight table against its
numpy expression, and the whole detector against the former per-window OpenCV detection
(tests/detect_reference.py) on random scenes."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import cv2
import numpy as np

import handrecon.markers.detect as detect_mod
from handrecon.markers.blob_label import blob_runs, max_runs
from handrecon.markers.camshift import cam_shift
from handrecon.markers.colors import MarkerColor
from handrecon.markers.detect import CAMSHIFT_CRITERIA, Detector, ViewMarker, Window
from handrecon.markers.segment import hsv_boxes
from handrecon.markers.window_blobs import NEED_CAMSHIFT, NEED_ORDER, weight_lut

sys.path.insert(0, str(Path(__file__).parent))
from detect_reference import ReferenceDetector  # noqa: E402

_K5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))


def _padded(m: np.ndarray, rng, fill: int = 255) -> tuple[np.ndarray, int, int, int]:
    """m inside a larger array as the gate lays masks out (8-byte aligned column c, rows a
    multiple of 8 bytes), ``fill`` around it: (array, c, x0, y0) with m at [y0:, c + x0:]."""
    H, W = m.shape
    c, x0, y0 = 8 * int(rng.integers(0, 3)), int(rng.integers(0, 8)), int(rng.integers(0, 3))
    big = np.full((H + y0 + 2, (c + x0 + W + 8) // 8 * 8 + 8), fill, np.uint8)
    big[y0:y0 + H, c + x0:c + x0 + W] = m
    return big, c, x0, y0


def _random_mask(rng, i: int) -> np.ndarray:
    H, W = int(rng.integers(1, 90)), int(rng.integers(1, 90))
    m = (rng.random((H, W)) < rng.uniform(0, 0.7)).astype(np.uint8) * 255
    if i % 3 == 0:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _K5)
    if i % 4 == 0:  # a marker-like disc, often exactly symmetric
        m[:] = 0
        cv2.circle(m, (int(rng.integers(0, W)), int(rng.integers(0, H))), int(rng.integers(1, 30)), 255, -1)
    return m


def _cam_case(rng, m: np.ndarray, inside: bool) -> tuple[int, int, int, int]:
    H, W = m.shape
    if inside:
        x, y = int(rng.integers(0, W)), int(rng.integers(0, H))
        return x, y, int(rng.integers(1, W - x + 1)), int(rng.integers(1, H - y + 1))
    return (int(rng.integers(-20, W + 5)), int(rng.integers(-20, H + 5)),
            int(rng.integers(1, 60)), int(rng.integers(1, 60)))


def test_cam_shift_is_opencvs_wherever_it_is_sure():
    rng = np.random.default_rng(1)
    n, unsure = 6000, 0
    for i in range(n):
        m = _random_mask(rng, i)
        x, y, w, h = _cam_case(rng, m, inside=i % 2 == 1)
        _, want = cv2.CamShift(m, (x, y, w, h), CAMSHIFT_CRITERIA)
        c = 8 * int(rng.integers(0, 3))  # the mask at an aligned column, as the gate lays it
        img = np.zeros((m.shape[0], c + (m.shape[1] + 7) // 8 * 8 + 8), np.uint8)
        img[:, c:c + m.shape[1]] = m
        *got, sure = cam_shift(img, c, m.shape[1], m.shape[0], x, y, w, h, 10, 1.0)
        unsure += not sure
        if sure:
            assert tuple(got) == tuple(want), (i, (x, y, w, h))
    assert unsure < 0.1 * n  # mostly exact discs and single pixels, whose orientation is noise


def test_cam_shift_is_sure_of_tracking_like_blobs():
    """Blurred, noisy discs in 40-50 px windows (as tracking sees markers): OpenCV is
    rarely asked (mostly where the mass centre is exactly half-way between pixels, and its
    rounding depends on whether OpenCV's build fuses a multiply-add; 1 window in ~600 on the
    foreign take)."""
    rng = np.random.default_rng(2)
    n, unsure = 2000, 0
    for _ in range(n):
        W, H = int(rng.integers(36, 52)), int(rng.integers(36, 52))
        img = np.zeros((H, W), np.float32)
        r = rng.uniform(5, 15)
        cv2.circle(img, (int(rng.uniform(15, W - 15) * 16), int(rng.uniform(15, H - 15) * 16)),
                   int(r * 16), 1.0, -1, cv2.LINE_AA, 4)
        m = ((img + rng.normal(0, 0.15, img.shape)) > 0.5).astype(np.uint8) * 255
        x, y = int(rng.integers(0, W // 2)), int(rng.integers(0, H // 2))
        _, want = cv2.CamShift(m, (x, y, int(2 * r), int(2 * r)), CAMSHIFT_CRITERIA)
        img8 = np.zeros((H, (W + 7) // 8 * 8), np.uint8)
        img8[:, :W] = m
        *got, sure = cam_shift(img8, 0, W, H, x, y, int(2 * r), int(2 * r), 10, 1.0)
        unsure += not sure
        if sure:
            assert tuple(got) == tuple(want)
    assert unsure < 0.06 * n


def test_blob_runs_are_opencvs_blobs():
    rng = np.random.default_rng(3)
    k3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    for i in range(1500):
        m = (rng.random((rng.integers(1, 70), rng.integers(1, 70))) < rng.uniform(0.01, 0.95)).astype(np.uint8) * 255
        if i % 2:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, k3)
        n0, lab0, st0, c0 = cv2.connectedComponentsWithStats(m, connectivity=8)
        H, W = m.shape
        big, c, x0, y0 = _padded(m, rng)  # set pixels all round: the region's bounds hold
        runs = np.empty((max_runs(W, H), 4), np.int64)
        nr, n, st = blob_runs(big, c, x0, y0, x0 + W, y0 + H, runs)
        assert n == n0 - 1
        lab = np.zeros(m.shape, np.int32)
        for y, s, e, k in runs[:nr]:
            assert not lab[y, s:e + 1].any()
            lab[y, s:e + 1] = k
        for k in range(1, n + 1):
            ys, xs = np.nonzero(lab == k)
            j = lab0[ys[0], xs[0]]
            assert np.array_equal(lab == k, lab0 == j)
            s = st[k]
            assert (s[0], s[1], s[2] - s[0] + 1, s[3] - s[1] + 1, s[4]) == tuple(st0[j])
            assert s[5] / s[4] == c0[j, 0] and s[6] / s[4] == c0[j, 1]
        assert (lab > 0).sum() == (m > 0).sum()


def test_weight_lut_is_the_float32_ramp():
    rng = np.random.default_rng(4)
    v = np.arange(256, dtype=np.float32)
    out = np.empty(256, np.uint8)
    for _ in range(3000):
        lo, ref = float(rng.integers(0, 200)), float(rng.uniform(0, 255))
        if rng.random() < 0.3:
            ref = lo + float(rng.integers(-3, 12)) + float(rng.choice([0.0, 0.5, 1 / 3]))
        # Python floats, as the detector's blob means are: numpy computes in float32 then
        want = (np.clip((v - lo) / max(ref - lo, 8.0), 0.05, 1.0) * 255).astype(np.uint8)
        want[0] = 0
        weight_lut(lo, ref, out)
        assert np.array_equal(out, want), (lo, ref)


_YELLOW = MarkerColor("y", [0.0] * 16, [2, 3], (100, 255), 40)
_CYAN = MarkerColor("c", [0.0] * 16, [8], (100, 255), 40)
_BGR = {"y": (30, 200, 220), "c": (220, 200, 30)}


def _scene(rng, centres: dict, radius: dict) -> np.ndarray:
    """A noisy background with each marker's ball, some look-alikes of their colours (some
    touching the ball), exact squares of equal size (ties), and skin-coloured bars in
    front of some balls."""
    img = rng.integers(20, 90, (160, 240, 3)).astype(np.uint8)
    for n, (x, y) in centres.items():
        if rng.random() < 0.5:  # exact, symmetric discs too
            cv2.circle(img, (int(round(x)), int(round(y))), int(round(radius[n])), _BGR[n], -1)
        else:
            cv2.circle(img, (int(x * 16), int(y * 16)), int(radius[n] * 16), _BGR[n], -1, cv2.LINE_AA, 4)
        for _ in range(int(rng.integers(0, 3))):
            d = rng.uniform(radius[n] * 0.8, radius[n] * 3)
            a = rng.uniform(0, 2 * np.pi)
            cv2.circle(img, (int(x + d * np.cos(a)), int(y + d * np.sin(a))), int(rng.integers(1, 6)), _BGR[n], -1)
        if rng.random() < 0.3:
            for k in range(2):
                sx, sy = int(x) - 12 + 18 * k, int(y) + 14
                img[sy:sy + 3, sx:sx + 3] = _BGR[n]
        if rng.random() < 0.3:
            x0 = int(x + rng.uniform(-radius[n], radius[n]))
            cv2.rectangle(img, (x0, int(y - 2 * radius[n])), (x0 + int(rng.integers(3, 9)), int(y + 2 * radius[n])),
                          (120, 150, 200), -1)
    return img


def _same_blob(a, b) -> None:
    assert (a is None) == (b is None)
    if a is None:
        return
    assert np.array_equal(a.uv, b.uv) and a.centroid == b.centroid and a.area == b.area
    assert a.radius == b.radius and a.window == b.window
    assert (a.merged, a.doubtful, a.limb, a.fitted) == (b.merged, b.doubtful, b.limb, b.fitted)


def test_detector_equals_the_per_window_opencv_detection(monkeypatch):
    """Both detectors on the same windows, frame after frame (their weight tables and the
    markers' limb offsets, circle fits and whole discs carried on): the same blobs, to the
    bit, and the same marker memories. The scenes reach both of OpenCV's rare answers."""
    rng = np.random.default_rng(5)
    stops = set()
    real = detect_mod.window_blobs

    def spy(*a):
        r = real(*a)
        stops.add(int(r[1]))
        return r

    monkeypatch.setattr(detect_mod, "window_blobs", spy)
    boxes = {"y": hsv_boxes(_YELLOW), "c": hsv_boxes(_CYAN)}
    sat_lo = {"y": 100.0, "c": 100.0}
    for take in range(12):
        new, old = Detector(boxes, sat_lo), ReferenceDetector(boxes, sat_lo)
        radius = {n: rng.uniform(5, 13) for n in boxes}
        centres = [{n: (rng.uniform(40, 200), rng.uniform(40, 120)) for n in boxes} for _ in range(2)]
        vms = [[ViewMarker(n, b, area=0.0 if take % 3 == 0 else float(np.pi * radius[n] ** 2))
                for b, n in enumerate(boxes)] for _ in range(2)]
        vms_old = copy.deepcopy(vms)
        for frame in range(8):
            views_new, views_old = [], []
            for v in range(2):
                centres[v] = {n: (x + rng.normal(0, 2), y + rng.normal(0, 2)) for n, (x, y) in centres[v].items()}
                img = _scene(rng, centres[v], radius)
                wn, wo = [], []
                for vm_n, vm_o in zip(vms[v], vms_old[v]):
                    x, y = centres[v][vm_n.name]
                    p = (x + rng.normal(0, 3), y + rng.normal(0, 3))
                    half = 2.2 * radius[vm_n.name] + rng.uniform(-4, 8)
                    box = (max(0, int(p[0] - half)), max(0, int(p[1] - half)),
                           min(240, int(p[0] + half) + 2), min(160, int(p[1] + half) + 2))
                    wn.append(Window(vm_n, box, p))
                    wo.append(Window(vm_o, box, p))
                views_new.append((img, wn))
                views_old.append((img.copy(), wo))
            new.run(views_new, frame)
            old.run(views_old, frame)
            for (_, wn), (_, wo) in zip(views_new, views_old):
                for a, b in zip(wn, wo):
                    assert a.box == b.box
                    _same_blob(a.blob, b.blob)
                    assert len(a.others) == len(b.others)
                    for x, y in zip(a.others, b.others):
                        _same_blob(x, y)
                    for f in ("r_fit", "fit_misses", "whole", "limb_offset", "limb_frame"):
                        assert getattr(a.vm, f) == getattr(b.vm, f), f
            for v in range(2):  # the tracker's part: the markers' areas follow what was found
                for vm_n, vm_o, (_, wn) in zip(vms[v], vms_old[v], [views_new[v]] * 2):
                    w = next(w for w in wn if w.vm is vm_n)
                    if w.blob is not None and not w.blob.merged:
                        vm_n.area = vm_o.area = w.blob.area
                        vm_n.uv = vm_o.uv = w.blob.uv.copy()
    assert {NEED_CAMSHIFT, NEED_ORDER} <= stops

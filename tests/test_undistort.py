"""The compiled raw-to-rectified mapping (handrecon.stereo.undistort) against OpenCV's own
cv2.undistortPoints (the oracle), bit for bit: on random calibrations of every supported
distortion length, random points inside and far outside the image, NaN rows; and the
Rectifier, which leaves to OpenCV what the kernel does not cover, equal to OpenCV on all."""

import cv2
import numpy as np
import pytest

from handrecon.stereo import rectify
from handrecon.stereo.rectify import _CRIT, Rectifier
from handrecon.stereo.undistort import undistort, view_params


def _random_view(rng, n_coeffs: int, fov=(0.5, 2.0)):
    w = int(rng.choice([320, 640, 1280]))
    h = w * 3 // 4
    f = rng.uniform(*fov) * w
    K = np.array([[f * rng.uniform(0.95, 1.05), 0, w / 2 + rng.normal(0, 20)],
                  [0, f, h / 2 + rng.normal(0, 20)], [0, 0, 1]])
    D = np.zeros(n_coeffs)
    D[0], D[1] = rng.uniform(-0.5, 0.3), rng.uniform(-0.3, 0.3)
    D[2:4] = rng.normal(0, 0.003, 2)
    if n_coeffs >= 5:
        D[4] = rng.uniform(-0.1, 0.1)
    if n_coeffs >= 8:
        D[5:8] = rng.normal(0, 0.05, 3)
    if n_coeffs >= 12:
        D[8:12] = rng.normal(0, 0.003, 4)
    R = cv2.Rodrigues(rng.normal(0, 0.05, 3))[0]
    P = np.zeros((3, 4))
    P[0, 0] = P[1, 1] = f * rng.uniform(0.9, 1.1)
    P[0, 2], P[1, 2], P[2, 2] = w / 2 + rng.normal(0, 30), h / 2 + rng.normal(0, 30), 1.0
    P[0, 3] = -f * 60 * rng.uniform(0, 1)
    return K, D, R, P, (w, h)


def _opencv(pts, K, D, R, P):
    return cv2.undistortPoints(pts.reshape(-1, 1, 2), K, D, R=R, P=P, criteria=_CRIT).reshape(-1, 2)


def _same(a, b):
    return (a == b) | (np.isnan(a) & np.isnan(b))


@pytest.mark.parametrize("n_coeffs", [4, 5, 8, 12, 14])
def test_kernel_gives_opencvs_bits_where_it_maps(n_coeffs):
    rng = np.random.default_rng(100 + n_coeffs)
    handled = total = 0
    for _ in range(150):
        K, D, R, P, (w, h) = _random_view(rng, n_coeffs)
        pts = rng.uniform([-0.2 * w, -0.2 * h], [1.2 * w, 1.2 * h], (400, 2))
        pts[rng.random(len(pts)) < 0.02, int(rng.integers(0, 2))] = np.nan
        par = view_params(K, D, R, P, _CRIT)
        got = np.empty_like(pts)
        left = undistort(pts, par, got)
        done = ~np.isnan(got).any(1) | np.isnan(pts).any(1)
        assert left == (~done).sum()
        assert _same(got, _opencv(pts, K, D, R, P))[done].all()
        handled += done.sum()
        total += len(pts)
    assert handled > 0.8 * total  # what it leaves is the far outside of strong lenses


def test_kernel_maps_every_point_of_real_lenses_in_their_image():
    # Webcam lenses as the rigs of this project calibrate them (k1 about -0.1 to -0.3, a
    # focal length of about the image width): nothing inside the image (and a margin) is
    # left to OpenCV.
    rng = np.random.default_rng(3)
    for _ in range(100):
        K, D, R, P, (w, h) = _random_view(rng, 5, fov=(0.9, 1.5))
        D[0], D[1], D[4] = rng.uniform(-0.3, -0.1), rng.uniform(0.0, 0.1), 0.0
        pts = rng.uniform([-0.05 * w, -0.05 * h], [1.05 * w, 1.05 * h], (300, 2))
        got = np.empty_like(pts)
        assert undistort(pts, view_params(K, D, R, P, _CRIT), got) == 0
        assert np.array_equal(got, _opencv(pts, K, D, R, P))


def test_rectifier_equals_opencv_on_every_point():
    rng = np.random.default_rng(11)
    for trial in range(60):
        v1 = _random_view(rng, [4, 5, 8, 12][trial % 4])
        v2 = _random_view(rng, 5)
        rect = Rectifier(*v1[:4], *v2[:4], None)
        for v, (K, D, R, P, (w, h)) in enumerate((v1, v2)):
            pts = rng.uniform([-0.3 * w, -0.3 * h], [1.3 * w, 1.3 * h], (int(rng.integers(1, 12)), 2))
            want = _opencv(pts, K, D, R, P)
            f, g = (rect.left, rect.left_points) if v == 0 else (rect.right, rect.right_points)
            assert _same(f(pts), want).all()
            assert _same(np.array(g([tuple(p) for p in pts.tolist()])), want).all()
    assert rect.left(np.zeros((0, 2))).shape == (0, 2) and rect.left_points([]) == []


def test_tilt_and_unknown_lengths_go_to_opencv():
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    D = np.zeros(14)
    D[0], D[12] = -0.2, 0.01
    assert view_params(K, D, np.eye(3), np.eye(3, 4), _CRIT) is None
    assert view_params(K, np.zeros(6), np.eye(3), np.eye(3, 4), _CRIT) is None
    assert view_params(K, D[:5], np.eye(3), np.eye(3, 4), (cv2.TERM_CRITERIA_COUNT, 5, 0.0)) is None
    rect = Rectifier(K, D, np.eye(3), np.eye(3, 4), K, D[:5], np.eye(3), np.eye(3, 4), None)
    assert rect._par[0] is None and rect._par[1] is not None
    pts = np.array([[10.0, 20.0], [600.0, 450.0]])
    assert np.array_equal(rect.left(pts), _opencv(pts, K, D, np.eye(3), np.eye(3, 4)))


def test_an_opencv_that_maps_otherwise_is_used_as_it_is(monkeypatch):
    # The rectifier checks the kernel against the OpenCV it runs with: an OpenCV whose
    # results differ (a later version's iteration) keeps mapping every point itself.
    real = cv2.undistortPoints
    monkeypatch.setattr(rectify.cv2, "undistortPoints", lambda *a, **k: real(*a, **k) + 1e-9)
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    D = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
    rect = Rectifier(K, D, np.eye(3), np.eye(3, 4), K, D, np.eye(3), np.eye(3, 4), None)
    assert rect._par == (None, None)
    pts = np.array([[100.0, 50.0]])
    assert np.array_equal(rect.left(pts), real(pts.reshape(-1, 1, 2), K, D, R=np.eye(3), P=np.eye(3, 4),
                                               criteria=_CRIT).reshape(-1, 2) + 1e-9)


def test_point_lists_looked_up_again_are_opencvs_and_not_shared():
    # The second call of a pair (a subset of the first's points, in another order) is
    # looked up: still OpenCV's bits, and lists the caller changed do not leak back.
    rng = np.random.default_rng(23)
    K, D, R, P, (w, h) = _random_view(rng, 5, fov=(0.9, 1.5))
    rect = Rectifier(K, D, R, P, K, D, R, P, None)
    for _ in range(200):
        pts = [tuple(p) for p in rng.uniform([0, 0], [w, h], (int(rng.integers(1, 9)), 2)).tolist()]
        first = rect.right_points(pts)
        for q in first:
            q[1] += 1000.0  # the caller moves its copy (as a time shift would)
        sub = [pts[i] for i in rng.permutation(len(pts))[:int(rng.integers(1, len(pts) + 1))]]
        if rng.random() < 0.3:
            sub.append(tuple(rng.uniform([0, 0], [w, h]).tolist()))  # one not seen: mapped
        want = _opencv(np.array(sub), K, D, R, P)
        assert np.array_equal(np.array(rect.right_points(sub)), want)
        assert np.array_equal(np.array(rect.right_points(sub)), want)

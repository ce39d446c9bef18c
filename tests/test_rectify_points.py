"""Rectifier.left/right and its point lists (which look up the previous call's points):
whatever mix of new and looked-up points a call brings, in whatever batch, its output
equals OpenCV's own cv2.undistortPoints on the same points (the oracle), bit for bit."""

import cv2
import numpy as np

from handrecon.stereo.rectify import _CRIT, Rectifier


def _rig_rectifier():
    K1 = np.array([[620.0, 0, 330], [0, 615, 238], [0, 0, 1]])
    K2 = np.array([[600.0, 0, 310], [0, 604, 245], [0, 0, 1]])
    D1 = np.array([-0.21, 0.08, 0.001, -0.0007, 0.0])
    D2 = np.array([-0.18, 0.05, -0.0005, 0.0009, 0.0])
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    T = np.array([[-60.0], [0.8], [0.3]])
    R1, R2, P1, P2, Q, *_ = cv2.stereoRectify(K1, D1, K2, D2, (640, 480), R, T, alpha=0.0)
    return Rectifier(K1, D1, R1, P1, K2, D2, R2, P2, Q)


def test_points_give_opencvs_result_in_any_batch():
    rect = _rig_rectifier()
    rng = np.random.default_rng(5)
    seen = rng.uniform([0, 0], [640, 480], (40, 2))
    for _ in range(300):
        fresh = rng.uniform([0, 0], [640, 480], (int(rng.integers(0, 6)), 2))
        again = seen[rng.integers(0, len(seen), int(rng.integers(0, 6)))]
        pts = rng.permutation(np.concatenate([fresh, again]))
        for v, (f, K, D, R, P) in enumerate(((rect.left, rect.K1, rect.D1, rect.R1, rect.P1),
                                             (rect.right, rect.K2, rect.D2, rect.R2, rect.P2))):
            got = f(pts)
            want = cv2.undistortPoints(pts.reshape(-1, 1, 2), K, D, R=R, P=P, criteria=_CRIT).reshape(-1, 2)
            assert got.shape == (len(pts), 2) and np.array_equal(got, want)
        seen = np.concatenate([seen, fresh])[-60:]


def test_the_views_map_apart_and_empty_input_is_empty():
    rect = _rig_rectifier()
    p = np.array([[200.0, 150.0]])
    left, right = rect.left(p), rect.right(p)
    assert not np.array_equal(left, right)  # the same pixel in two cameras
    assert np.array_equal(rect.left(p), left) and np.array_equal(rect.right(p), right)
    assert rect.left(np.zeros((0, 2))).shape == (0, 2)


def test_point_lists_give_opencvs_result():
    rect = _rig_rectifier()
    rng = np.random.default_rng(9)
    pts = rng.uniform([0, 0], [640, 480], (12, 2))
    rect.left(pts[:5])  # some remembered, some not
    for f, K, D, R, P in ((rect.left_points, rect.K1, rect.D1, rect.R1, rect.P1),
                          (rect.right_points, rect.K2, rect.D2, rect.R2, rect.P2)):
        got = f([(float(x), float(y)) for x, y in pts])
        want = cv2.undistortPoints(pts.reshape(-1, 1, 2), K, D, R=R, P=P, criteria=_CRIT).reshape(-1, 2)
        assert np.array_equal(np.array(got), want)
        assert f([]) == []

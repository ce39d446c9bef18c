"""The tracker's compiled 3D -> raw px projection against OpenCV's own (through the
rectified views: cv2.undistortPoints' inverse, cv2.projectPoints)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handrecon.stereo.rectify import Rectifier
from handrecon.tracking.projection import RawProjector


def _rectifier(dist: np.ndarray) -> Rectifier:
    """A horizontal rig 70 mm wide, the right camera turned 3 degrees, lens ``dist``."""
    K = np.array([[610.0, 0.0, 322.0], [0.0, 605.0, 238.0], [0.0, 0.0, 1.0]])
    R, _ = cv2.Rodrigues(np.array([0.01, -0.05, 0.004]))
    T = np.array([[-70.0], [1.5], [0.8]])
    R1, R2, P1, P2, Q, *_ = cv2.stereoRectify(K, dist, K, dist, (640, 480), R, T, alpha=0.0)
    return Rectifier(K, dist, R1, P1, K, dist, R2, P2, Q)


@pytest.mark.parametrize("dist", [
    np.array([-0.21, 0.06, 0.0008, -0.0012, 0.0]),
    np.array([-0.21, 0.06, 0.0008, -0.0012, 0.01, 0.02, -0.01, 0.003]),
    np.array([-0.21, 0.06, 0.0008, -0.0012, 0.01, 0.02, -0.01, 0.003, 1e-3, -2e-3, 5e-4, 1e-3]),
])
def test_it_projects_as_opencv_does(dist):
    rect = _rectifier(dist)
    rng = np.random.default_rng(7)
    X = rng.normal([0.0, 0.0, 450.0], [120.0, 90.0, 150.0], (400, 3))
    X[:5, 2] = -50.0  # behind the rig: no pixel
    want, got = rect.project(X), RawProjector(rect).project(X)
    for v in (0, 1):
        finite = np.isfinite(want[v]).all(axis=1)
        assert np.array_equal(finite, np.isfinite(got[v]).all(axis=1))
        assert not finite[:5].any()
        # Within the image and a margin the lens model is well-behaved: the two paths
        # differ by rounding only.
        near = finite & (np.abs(want[v] - (320.0, 240.0)) < 600.0).all(axis=1)
        assert near.sum() > 300
        np.testing.assert_allclose(got[v][near], want[v][near], rtol=0.0, atol=1e-9)


def test_a_tilted_sensor_goes_through_the_rectifier():
    dist = np.array([-0.21, 0.06, 0.0008, -0.0012, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0])
    rect = _rectifier(dist)
    X = np.array([[10.0, -20.0, 400.0]])
    want, got = rect.project(X), RawProjector(rect).project(X)
    for v in (0, 1):
        np.testing.assert_array_equal(got[v], want[v])


@pytest.mark.parametrize("dist", [
    np.array([-0.21, 0.06, 0.0008, -0.0012, 0.0]),
    np.array([-0.21, 0.06, 0.0008, -0.0012, 0.01, 0.02, -0.01, 0.003, 1e-3, -2e-3, 5e-4, 1e-3]),
])
def test_rectified_pixels_map_back_as_the_rectifier_maps_them(dist):
    """unrectified against Rectifier.raw_left / raw_right (np.linalg.solve, cv2.projectPoints)
    within 1e-8 px over the image and a margin; and the look recovery's guess built on it
    gives the rectifier's whole pixels wherever it does not hand over to the rectifier."""
    from handrecon.markers.detect import clip_box
    from handrecon.tracking.look_recovery import _raw_guess

    rect = _rectifier(dist)
    proj = RawProjector(rect)
    rng = np.random.default_rng(9)
    uv = rng.uniform((-100.0, -100.0), (740.0, 580.0), (3000, 2))
    handed = 0
    for v, exact in ((0, rect.raw_left), (1, rect.raw_right)):
        want = exact(uv)
        got = np.array([proj.unrectified(v, x, y) for x, y in uv])
        assert np.abs(got - want).max() < 1e-8
        for (x, y), w in zip(uv[:600], want[:600]):
            half = float(rng.uniform(4.0, 30.0))
            g = _raw_guess(proj, v, float(x), float(y), half)
            if g is None:
                handed += 1
                continue
            assert clip_box(g[0] - half, g[1] - half, g[0] + half + 1, g[1] + half + 1, 640, 480) == \
                clip_box(w[0] - half, w[1] - half, w[0] + half + 1, w[1] + half + 1, 640, 480)
            assert (round(float(g[0])), round(float(g[1]))) == (round(float(w[0])), round(float(w[1])))
    assert handed < 10  # it hands over only within 1e-6 px of a whole pixel's edge
    # At an edge it hands over: a point the rectifier maps to exactly half a pixel.
    x0, y0 = 300.0, 200.0
    w = rect.raw_right(np.array([[x0, y0]]))[0]
    assert _raw_guess(proj, 1, x0, y0, float(np.ceil(w[0]) - w[0])) is None  # guess + half on a whole pixel

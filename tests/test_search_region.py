"""A lost marker's search region: the boxes its points project into, as the numpy code
that computed them before the compiled extent (kept here as the reference)."""

from __future__ import annotations

import cv2
import numpy as np

from handrecon.markers.detect import clip_box
from handrecon.stereo.rectify import Rectifier
from handrecon.tracking.projection import RawProjector
from handrecon.tracking.search import project_region, region_points


def _rectifier() -> Rectifier:
    K = np.array([[610.0, 0.0, 322.0], [0.0, 605.0, 238.0], [0.0, 0.0, 1.0]])
    dist = np.array([-0.21, 0.06, 0.0008, -0.0012, 0.0])
    R, _ = cv2.Rodrigues(np.array([0.01, -0.05, 0.004]))
    R1, R2, P1, P2, Q, *_ = cv2.stereoRectify(K, dist, K, dist, (640, 480), R, np.array([[-70.0], [1.5], [0.8]]),
                                              alpha=0.0)
    return Rectifier(K, dist, R1, P1, K, dist, R2, P2, Q)


def _reference(points, rect, size, pad_px):
    H, W = size
    out = []
    for uv in rect.project(points):
        uv = uv[np.isfinite(uv).all(axis=1)]
        if len(uv) == 0:
            out.append(None)
            continue
        x0, y0, x1, y1 = clip_box(uv[:, 0].min() - pad_px, uv[:, 1].min() - pad_px,
                                  uv[:, 0].max() + pad_px + 1, uv[:, 1].max() + pad_px + 1, W, H)
        out.append((x0, y0, x1 - x0, y1 - y0) if x1 - x0 >= 4 and y1 - y0 >= 4 else None)
    return out[0], out[1]


def test_the_region_is_the_box_of_the_finite_projections() -> None:
    rect = _rectifier()
    rng = np.random.default_rng(5)
    for proj in (rect, RawProjector(rect)):
        for trial in range(40):
            n = int(rng.integers(1, 130))
            X = rng.normal(rng.normal([0.0, 0.0, 450.0], [150.0, 100.0, 100.0]), rng.uniform(1, 80), (n, 3))
            X[rng.random(n) < 0.2, 2] = -30.0  # some behind the rig (no pixel), all of them at times
            pad = float(rng.uniform(0, 30))
            assert project_region(X, proj, (480, 640), pad) == _reference(X, proj, (480, 640), pad)
    # Nothing in front of the rig: no box in either view.
    assert project_region(np.array([[0.0, 0.0, -10.0]]), rect, (480, 640), 4.0) == (None, None)


def _reference_points(track, reach_points, cfg):
    """The region's points as the numpy code computed them before the compiled cut."""
    pred = track.predicted()
    gate = cfg.motion_gate(track.since + 1)
    near = reach_points[np.linalg.norm(reach_points - pred, axis=1) <= gate]
    g = np.linspace(-1.0, 1.0, 5)
    idx = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), -1).reshape(-1, 3)
    cells = idx[(g[idx] ** 2).sum(axis=1) <= 1.0001]
    r = min(gate, 25.0)
    return np.vstack([near, pred + np.linspace(-r, r, 5)[cells]]) if len(near) else reach_points


def test_the_region_points_near_the_prediction_are_the_numpy_codes_to_the_bit() -> None:
    from handrecon.markers.detect import ViewMarker
    from handrecon.tracking.state import MarkerTrack, TrackerConfig

    cfg = TrackerConfig()
    rng = np.random.default_rng(11)
    cut = 0
    for i in range(300):
        t = MarkerTrack("index", (ViewMarker("index", 0), ViewMarker("index", 0)))
        t.seen, t.since = True, int(rng.integers(0, 8))
        t.xyz, t.vel = rng.normal(0.0, 40.0, 3) + (0.0, 0.0, 450.0), tuple(rng.normal(0.0, 3.0, 3).tolist())
        reach = t.xyz + rng.normal(0.0, 20.0 + 30.0 * (i % 4), (int(rng.integers(1, 300)), 3))
        want = _reference_points(t, reach, cfg)
        got = region_points(t, reach, [], cfg)
        assert got.shape == want.shape and np.array_equal(got, want)
        cut += got is not reach
    assert 50 < cut < 300  # both branches: a set cut down, and one left whole

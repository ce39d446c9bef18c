"""A lost marker's search region: the boxes its points project into, as the numpy code
that computed them before the compiled extent (kept here as the reference)."""

from __future__ import annotations

import cv2
import numpy as np

from handrecon.markers.detect import clip_box
from handrecon.stereo.rectify import Rectifier
from handrecon.tracking.projection import RawProjector
from handrecon.tracking.search import project_region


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

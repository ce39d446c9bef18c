"""Where each view looks: the outer rectangle and the expected disc areas, against the
plain formulas (min and max over the markers, the distance to each camera centre)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handrecon.markers.detect import ViewMarker, clip_box
from handrecon.tracking.state import MarkerTrack, TrackerConfig
from handrecon.tracking.windows import _motion, expect_areas, outer_rectangle


def _reference_outer(act, size, cfg):
    """The thesis's outer rectangle written out with the builtins over every marker."""
    H, W = size
    xs, ys = [a[1] for a in act], [a[2] for a in act]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    speed, rmax = max(a[3] for a in act), max(a[4] for a in act)
    grow = min(cfg.outer_max, 2.0 * speed / max(x1 - x0, y1 - y0, 4 * rmax))
    gx, gy = 0.5 * grow * (x1 - x0), 0.5 * grow * (y1 - y0)
    m = cfg.search_scale * rmax + speed + 2 + max(min(a[0].missing, 4) for a in act) * rmax
    return clip_box(x0 - gx - m, y0 - gy - m, x1 + gx + m + 1, y1 + gy + m + 1, W, H)


def _tracks(rng, n):
    out = []
    for k in range(n):
        views = (ViewMarker("m", k), ViewMarker("m", k))
        for vm in views:
            vm.uv = rng.uniform(0, 640, 2)
            vm.vel = tuple(rng.normal(0, 8, 2).tolist())
            vm.area = float(rng.uniform(0, 900))
            vm.missing = int(rng.integers(0, 7))
        out.append(MarkerTrack("m", views))
    return out


def test_outer_rectangle_is_the_min_max_one():
    rng = np.random.default_rng(3)
    cfg = TrackerConfig()
    for _ in range(500):
        act = _motion(_tracks(rng, int(rng.integers(1, 8))), int(rng.integers(0, 2)))
        if rng.random() < 0.2:  # ties: markers at one place
            act = act[:1] * 2 + act[1:]
        assert outer_rectangle(act, (480, 640), cfg) == _reference_outer(act, (480, 640), cfg)
    assert outer_rectangle([], (480, 640), cfg) is None


def test_expected_areas_are_the_learnt_ball_at_each_cameras_distance():
    rng = np.random.default_rng(4)
    focal, right = (610.0, 598.0), (61.5, -0.4, 1.2)
    tracks = _tracks(rng, 6)
    for k, t in enumerate(tracks):
        t.xyz, t.vel, t.seen, t.state = rng.normal(0, 80, 3) + (0, 0, 450), (1.0, -2.0, 0.5), k != 0, "tracked"
        for v in (0, 1):
            for r in rng.uniform(6.5, 7.5, 5 if (k + v) % 3 else 2):  # too few samples: no size
                t.learn_radius(v, float(r))
    tracks[1].state = "lost"
    expect_areas(tracks, focal, right)
    for t in tracks:
        X = t.xyz + np.array(t.vel)
        for v, vm in enumerate(t.views):
            R = t.radius_mm(v)
            if R is None or not t.seen or t.state == "lost":
                assert vm.expect_area == 0.0
                continue
            d = float(np.linalg.norm(X - (np.array(right) if v else 0.0)))
            r = focal[v] * R / max(d, 1.0)
            assert math.isclose(vm.expect_area, math.pi * r * r, rel_tol=1e-12)


def test_a_view_markers_radius_is_that_of_a_disc_of_its_area_at_least_two_px():
    # Closed form: a disc of area a has radius sqrt(a / pi); areas under 1 px count as 1.
    for area, want in ((0.0, 2.0), (-5.0, 2.0), (4 * math.pi, 2.0), (4 * math.pi * 1.0001, 2.0 * math.sqrt(1.0001)),
                       (100 * math.pi, 10.0), (2500.0, math.sqrt(2500.0 / math.pi))):
        assert ViewMarker("a", 0, area=area).radius == pytest.approx(want, rel=1e-12)

"""The hand's reachable sets (:mod:`handrecon.hand.reach`) against brute-force forward
kinematics: every pose the model allows puts the tip inside, and points far from every
such tip are outside."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handrecon.hand.finger_ik import finger_fk, in_solution_space
from handrecon.hand.model import default_hand_model, hand_to_camera
from handrecon.hand.reach import HandReach, ReachConfig
from handrecon.hand.thumb_ik import thumb_fk

MODEL = default_hand_model()
AXES = hand_to_camera(np.eye(3)).T  # columns: x_H, y_H, z_H in the camera frame


def _reach(bases=None, **cfg) -> HandReach:
    bases = bases or {f: np.array([10.0 * k, 0.0, 450.0]) for k, f in enumerate(MODEL.phalanx_mm)}
    return HandReach(MODEL, bases, AXES, ReachConfig(**cfg) if cfg else ReachConfig())


def _finger_tips(u: float, n: int = 25) -> np.ndarray:
    """(K, 3) mm in H about the base: tips of a brute-force scan of the three angles whose
    tip lies in the thesis's solution space."""
    out = []
    for t1 in np.linspace(-0.6, 1.6, n):
        for be in np.linspace(0.0, 1.6, n // 2):
            for al in np.linspace(0.0, 1.6, n // 2):
                tip = finger_fk(np.zeros(3), u, t1, be, al)[3]
                if in_solution_space(tip[2] / u, tip[1] / u):
                    out.append(tip)
    return np.array(out)


def test_every_allowed_finger_pose_is_inside_and_far_points_are_not() -> None:
    reach = _reach()
    f = "index"
    u = MODEL.phalanx_mm[f]
    B = reach.bases[f]
    tips = _finger_tips(u)
    assert len(tips) > 200
    cam = B + tips @ AXES.T
    assert max(reach.excess(f, p) for p in cam) < 1e-6
    # Points 30 mm beyond the reach sphere, and 40 mm off the finger's plane: outside.
    rng = np.random.default_rng(0)
    for _ in range(50):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        far = B + (3 * u + 30.0) * d
        assert not reach.admits(f, far)
    side = B + AXES @ np.array([40.0, 30.0, 20.0])
    assert not reach.admits(f, side)
    # Within the margin of an allowed tip: still allowed.
    assert reach.admits(f, cam[0] + AXES @ np.array([0.0, 0.0, 0.5 * reach.allowance]))


def _thumb_bend(u: float, d: float) -> float:
    """Angle (rad) between the thumb's first link and its chord to a tip d mm away, as the
    outer-most pose (:func:`solve_thumb`) puts P1."""
    j = thumb_fk(np.zeros(3), u, 0.0, 0.0, d)
    return math.acos(float(np.dot(j[1], j[3]) / (np.linalg.norm(j[1]) * np.linalg.norm(j[3]))))


def _perp(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.cross(v, [0.0, 0.0, 1.0] if abs(v[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    return a, np.cross(v, a)


def _thumb_chords(td: np.ndarray, cone: float, bend: float, n: int = 12) -> np.ndarray:
    """(K, 3) unit chords of every pose a brute-force scan allows: a first link within
    ``cone`` rad of ``td`` (the base joint's swing), the chord within ``bend`` rad of it
    (the outer-most pose's bend at that distance; a thumb less bent than that points its
    tip nearer its first link), turned any way about it."""
    a, b = _perp(td)
    out = []
    for c in np.linspace(0.0, cone, n):
        for p in np.linspace(0.0, 2 * math.pi, 3 * n, endpoint=False):
            e1 = math.cos(c) * td + math.sin(c) * (math.cos(p) * a + math.sin(p) * b)
            e1a, e1b = _perp(e1)
            for k in np.linspace(0.0, bend, max(2, n // 2)):
                for q in np.linspace(0.0, 2 * math.pi, 3 * n, endpoint=False):
                    out.append(math.cos(k) * e1 + math.sin(k) * (math.cos(q) * e1a + math.sin(q) * e1b))
    return np.array(out)


def test_the_thumb_reaches_a_shell_between_one_and_three_links_within_its_base_joints_swing() -> None:
    """Every tip of a brute-force scan of thumb poses (first link within the cone about the
    start direction, chord bent from it as the outer-most pose bends) is inside; a tip whose
    chord is far from every scanned one is outside by about its distance from them."""
    reach = _reach()
    u = MODEL.phalanx_mm["thumb"]
    B = reach.bases["thumb"]
    td = np.asarray(MODEL.thumb_direction, float)
    cone = math.radians(reach.config.thumb_cone_deg)
    rng = np.random.default_rng(3)
    for d in (1.3 * u, 2.0 * u, 2.95 * u):
        chords = _thumb_chords(td, cone, _thumb_bend(u, d))
        for c in chords[rng.choice(len(chords), 150, replace=False)]:
            assert reach.excess("thumb", B + hand_to_camera(d * c)) < 1e-6
        far = 0
        for v in rng.normal(size=(400, 3)):
            v /= np.linalg.norm(v)
            gap = math.acos(min(1.0, float((chords @ v).max())))  # rad to the nearest allowed chord
            if gap > math.radians(8.0):
                e = reach.excess("thumb", B + hand_to_camera(d * v))
                assert e == pytest.approx(d * math.sin(gap), abs=d * math.sin(math.radians(4.0)))
                far += 1
        assert far > 10  # the scan left directions out: the cone is a real limit
    assert reach.excess("thumb", B) == pytest.approx(u)
    assert reach.excess("thumb", B + hand_to_camera(-(3 * u + 20.0) * td)) >= 20.0
    assert reach.excess("thumb", B + hand_to_camera((3 * u + 20.0) * td)) == pytest.approx(20.0)


def test_the_search_region_covers_the_reachable_set() -> None:
    """Every tip of the brute-force scan lies within the region's box (in H about the
    base), which is itself not much bigger than the reach."""
    reach = _reach()
    f = "middle"
    u = MODEL.phalanx_mm[f]
    P = (reach.region_points(f) - reach.bases[f]) @ AXES  # back to H
    tips = _finger_tips(u)
    lo, hi = P.min(0), P.max(0)
    assert (tips >= lo - 1e-6).all() and (tips <= hi + 1e-6).all()
    assert (hi - lo).max() <= 2 * (3 * u + reach.allowance) + 1e-6


def test_a_palm_marker_is_where_the_palm_puts_it() -> None:
    reach = HandReach(MODEL, {f: np.zeros(3) for f in MODEL.phalanx_mm}, AXES,
                      fixed={"wrist": np.array([0.0, 50.0, 450.0])})
    assert reach.excess("wrist", np.array([3.0, 54.0, 450.0])) == pytest.approx(5.0)
    assert not reach.admits("wrist", np.array([0.0, 50.0 + 2 * reach.allowance, 450.0]))
    assert math.isclose(float(np.abs(reach.region_points("wrist") - [0.0, 50.0, 450.0]).max()), reach.allowance)

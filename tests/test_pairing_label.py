"""Candidate pairs across the views (:mod:`handrecon.stereo.pairing`) against OpenCV's own
triangulation, and the labelling gates (:mod:`handrecon.tracking.label`) on hand-computed
cases."""

from __future__ import annotations

import math

import cv2
import numpy as np

from handrecon.hand.model import default_hand_model, hand_to_camera
from handrecon.hand.reach import HandReach
from handrecon.markers.detect import Blob, ViewMarker
from handrecon.stereo.pairing import Pair, pair_candidates, pair_groups
from handrecon.stereo.rectify import Rectifier
from handrecon.synth.rig import StereoRig
from handrecon.tracking.label import Scene, best_pair, judge
from handrecon.tracking.state import MarkerTrack, TrackerConfig


def test_pairs_meet_the_rows_and_triangulate_as_opencv_does() -> None:
    rig = StereoRig.make(seed=3)
    rect = Rectifier.from_rig(rig)
    X = np.array([[20.0, -10.0, 450.0], [60.0, 40.0, 420.0], [-30.0, 5.0, 500.0]])
    ul, ur = rect.project_rectified(X)
    sign = rect.max_disparity_sign()
    pairs = pair_candidates(ul, ur, rect.Q, rect.R1, 2.5, sign)
    # The pairs are exactly those a brute-force scan finds: rows within 2.5 px, in front.
    brute = sorted((i, j) for i in range(3) for j in range(3)
                   if abs(ul[i, 1] - ur[j, 1]) <= 2.5 and (ul[i, 0] - ur[j, 0]) * sign > 0)
    assert sorted((p.li, p.ri) for p in pairs) == brute
    assert {(i, i) for i in range(3)} <= set(brute)
    for p in pairs:
        h = cv2.triangulatePoints(rect.P1, rect.P2, np.array(p.uv_left).reshape(2, 1),
                                  np.array(p.uv_right).reshape(2, 1))
        oracle = (h[:3, 0] / h[3, 0]) @ rect.R1  # rectified frame -> left camera frame
        assert np.linalg.norm(p.xyz - oracle) < 1e-6 * np.linalg.norm(oracle)
        if p.li == p.ri:
            assert np.linalg.norm(p.xyz - X[p.li]) < 1e-6
    # Left and right given the other way round: every disparity has the wrong sign.
    assert pair_candidates(ur, ul, rect.Q, rect.R1, 2.5, sign) == []
    # A right observation moved in time carries an error bound: its row may be off by it.
    off = ur[:1] + (0.0, 3.0)
    assert pair_candidates(ul[:1], off, rect.Q, rect.R1, 2.5, sign) == []
    assert len(pair_groups([(ul[:1], off, 1.0)], rect.Q, rect.R1, 2.5, sign)[0]) == 1


def _blob(r: float, limb: bool = True, area: float | None = None) -> Blob:
    return Blob(np.zeros(2), (0.0, 0.0), math.pi * r * r if area is None else area, r, (0, 0, 1, 1), limb=limb)


def _pair(X) -> Pair:
    return Pair(0, 0, (0.0, 0.0), (0.0, 0.0), 0.0, 10.0, np.asarray(X, float), float(X[2]))


def _track(X, R_mm=None) -> MarkerTrack:
    t = MarkerTrack("index", (ViewMarker("index", 1), ViewMarker("index", 1)))
    t.xyz, t.seen, t.since, t.state = np.asarray(X, float), True, 0, "tracked"
    if R_mm is not None:
        for v in (0, 1):
            for _ in range(5):
                t.learn_radius(v, R_mm)
    return t


def test_the_gates_by_hand_computed_cases() -> None:
    """f = 600 px, the ball 7 mm at 450 mm: r = 9.33 px. The reach: the index base at
    (0, 0, 450), phalanges 28 mm."""
    cfg = TrackerConfig()
    model = default_hand_model()
    axes = hand_to_camera(np.eye(3)).T
    base = np.array([0.0, 0.0, 450.0])
    hand = HandReach(model, {f: base for f in model.phalanx_mm}, axes)
    scene = Scene(hand, (600.0, 600.0), np.array([60.0, 0.0, 0.0]), {})  # the right camera 60 mm to the right
    tip = base + np.array([0.0, -84.0, 0.0])  # straight up, 3u from the base
    t = _track(tip, R_mm=7.0)
    r = 600.0 * 7.0 / np.linalg.norm(tip)
    right_r = 600.0 * 7.0 / np.linalg.norm(tip - scene.right_centre)
    ok = (_blob(r), _blob(right_r))
    assert judge(t, _pair(tip), ok, scene, cfg) is not None
    # Beyond the finger's reach by more than its allowance: refused.
    assert judge(t, _pair(base + np.array([0.0, -84.0 - hand.allowance - 5.0, 0.0])), ok, scene, cfg) is None
    # Off its plane (sideways) by more than the plane margin and the allowance: refused.
    side = tip + np.array([cfg.reach.plane_mm + hand.allowance + 5.0, 10.0, 0.0])
    assert judge(_track(side, 7.0), _pair(side), ok, scene, cfg) is None
    # Moved further than a fingertip can in one frame: refused.
    t.vel = np.zeros(3)
    jump = tip + np.array([0.0, 0.0, -(cfg.motion_gate(1) + 1.0)])
    assert judge(t, _pair(jump), ok, scene, cfg) is None
    # A blob with half again the disc's area at that depth holds something else.
    assert judge(t, _pair(tip), (_blob(r, area=1.6 * math.pi * r * r), ok[1]), scene, cfg) is None
    # A ball looking 30 % larger than it is at that depth is nearer, or another ball.
    assert judge(t, _pair(tip), (_blob(1.3 * r), ok[1]), scene, cfg) is None
    # One ball, two views, about one size: 40 % apart is two things.
    t2 = _track(tip)  # no learnt size: only the views' agreement judges it
    assert judge(t2, _pair(tip), (_blob(r), _blob(1.4 * r)), scene, cfg) is None
    assert judge(t2, _pair(tip), (_blob(r), _blob(1.02 * r)), scene, cfg) is not None
    # One place holds one ball.
    scene.others["middle"] = tip + np.array([2.0, 0.0, 0.0])
    assert judge(t, _pair(tip), ok, scene, cfg) is None


# The labelling's gates as plain Python before they were folded into label._costs (one
# call a pair): kept as the reference the folded code must match to the last bit.
def _ref_distance(X, view, scene):
    x, y, z = (float(c) for c in X)
    if view:
        c = scene.right_centre
        x, y, z = x - c[0], y - c[1], z - c[2]
    return math.sqrt(x * x + y * y + z * z)


def _ref_size_error(track, view, blob, X, scene, cfg):
    R = track.radius_mm(view)
    if R is None or blob.found_by == "look":
        return None
    expect = scene.focal[view] * R / max(_ref_distance(X, view, scene), 1.0)
    e = abs(math.log(max(blob.radius, 0.5) / expect))
    over = 0.5 * math.log(max(blob.area, 1.0) / (math.pi * expect * expect))
    if not blob.limb:
        return max(over / cfg.size_tol, e / 0.45)
    return max(over, 0.5 * e) / cfg.size_tol


def _ref_hand_excess(name, X, scene, cfg, first):
    if scene.hand is not None:
        e = scene.hand.excess(name, X)
        return None if e > scene.hand.allowance else e / scene.hand.allowance
    pts = [p for m, p in scene.others.items() if m != name]
    if len(pts) < 2:
        return None if first else 0.0
    med = [float(np.median([float(p[k]) for p in pts])) for k in range(3)]
    x, y, z = X
    if math.sqrt((x - med[0]) ** 2 + (y - med[1]) ** 2 + (z - med[2]) ** 2) > cfg.hand_span_mm:
        return None
    if not first:
        return 0.0
    dz = abs(z - med[2])
    return None if dz > cfg.start_depth_mm else (dz / cfg.start_depth_mm) ** 2


def _ref_judge(track, pair, blobs, scene, cfg):
    X = pair.xyz.tolist()
    inside = _ref_hand_excess(track.name, X, scene, cfg, not track.seen)
    if inside is None:
        return None
    cost = inside * inside
    pred = track.predicted_floats() if track.seen else None
    if pred is not None and track.since < 10**5:
        gate = cfg.motion_gate(track.since + 1)
        d = math.sqrt(sum((a - b) ** 2 for a, b in zip(X, pred)))
        if d > gate:
            return None
        cost += (d / (0.3 * gate)) ** 2
    for v in (0, 1):
        e = _ref_size_error(track, v, blobs[v], X, scene, cfg)
        if e is not None:
            if e > 1.0:
                return None
            cost += (e / 0.3) ** 2
    if blobs[0].limb and blobs[1].limb:
        lr = abs(math.log(blobs[0].radius / max(blobs[1].radius, 0.5)))
        if lr > 2.0 * cfg.size_tol:
            return None
        cost += (lr / cfg.size_tol) ** 2
    cost += pair.row_error ** 2
    for m, p in scene.others.items():
        if m != track.name and math.sqrt(sum((a - b) ** 2 for a, b in zip(X, p.tolist()))) < 8.0:
            return None
    return cost


def test_judging_matches_the_plain_python_gates_bit_for_bit() -> None:
    """Random scenes (with and without the hand, learnt sizes or not, limb, mask and look
    blobs, first sightings): every cost is the reference's to the last bit, and
    best_pair takes the first of the least costs a brute-force scan finds."""
    rng = np.random.default_rng(5)
    cfg = TrackerConfig()
    model = default_hand_model()
    axes = hand_to_camera(np.eye(3)).T
    names = ["thumb", "index", "middle", "ring", "little"]
    judged = refused = 0
    for trial in range(300):
        base = np.array([0.0, 0.0, 450.0]) + rng.normal(0, 20, 3)
        hand = None if trial % 3 == 0 else HandReach(
            model, {f: base + rng.normal(0, 15, 3) for f in model.phalanx_mm}, axes, slack_mm=rng.uniform(0, 10))
        others = {m: base + rng.normal(0, 40, 3) for m in names[:rng.integers(0, 5)]}
        scene = Scene(hand, (600.0, 610.0), (60.0, 1.0, -2.0), others)
        name = names[trial % 5]
        tip = base + np.array([0.0, -70.0, 0.0]) + rng.normal(0, 15, 3)
        t = _track(tip, R_mm=7.0 if trial % 4 else None)
        t.name, t.vel = name, rng.normal(0, 3, 3)
        if trial % 7 == 0:
            t.seen, t.since = False, 10**6
        else:
            t.since = int(rng.integers(0, 4))
        n_l, n_r = rng.integers(1, 4, 2)
        L = [_blob(rng.uniform(6, 12), limb=bool(rng.integers(0, 2)), area=rng.uniform(80, 400)) for _ in range(n_l)]
        R = [_blob(rng.uniform(6, 12), limb=bool(rng.integers(0, 2)), area=rng.uniform(80, 400)) for _ in range(n_r)]
        if trial % 5 == 1:
            R[0].found_by = "look"
        pairs = [Pair(i, j, (0.0, 0.0), (0.0, 0.0), float(rng.uniform(0, 2)), 10.0,
                      tip + rng.normal(0, 12, 3), 450.0) for i in range(n_l) for j in range(n_r)]
        pen = ([float(rng.choice([0.0, 1.5])) for _ in L], [float(rng.choice([0.0, 1.5])) for _ in R])
        ref = []
        for p in pairs:
            c = _ref_judge(t, p, (L[p.li], R[p.ri]), scene, cfg)
            assert judge(t, p, (L[p.li], R[p.ri]), scene, cfg) == c
            ref.append(None if c is None else c + (pen[0][p.li] + pen[1][p.ri]))
            judged += c is not None
            refused += c is None
        got = best_pair(t, pairs, L, R, scene, cfg, pen)
        costs = [c for c in ref if c is not None]
        if not costs:
            assert got is None
        else:
            k = ref.index(min(costs))
            assert got is not None and got[0] is pairs[k] and got[1] == ref[k]
    assert judged > 100 and refused > 100  # both sides of the gates were exercised

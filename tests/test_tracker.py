"""The stereo tracker end to end, on pixels: drawn pairs with exact geometry, and rendered
takes of the synthetic rig (its truth is the oracle)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

import handrecon.tracking.tracker as tracker_mod
from handrecon.evaluate.tracking import evaluate_tracking
from handrecon.stereo.rectify import Rectifier
from handrecon.synth.rig import StereoRig
from handrecon.synth.scene import FINGERS
from handrecon.tracking.state import TrackerConfig
from handrecon.tracking.tracker import StereoTracker, warm_up
from tracker_scenes import (BASE_MM, F_PX, blob_area_at, drawn_model, drawn_pair, drawn_point, drawn_rectifier,
                            layout, lookalike_pair, picked_model, pose_frames, reach_from_start,
                            ring_behind_a_ball, sequence)

DEPTH = 400.0


def _drawn_tracker(**cfg) -> StereoTracker:
    return StereoTracker(drawn_model(), drawn_rectifier(), TrackerConfig(**cfg))


def _check_at(res, centres, depth=DEPTH, tol_px=0.6):
    for n, p in centres.items():
        m = res[n]
        assert m.state == "tracked", n
        assert np.hypot(*np.subtract(m.left.uv, p)) < tol_px, (n, m.left.uv, p)
        assert np.linalg.norm(m.xyz - drawn_point(p, depth)) < 0.02 * depth, n


# --------------------------------------------------------------------------- drawn pairs


def test_first_search_finds_the_hand_and_ignores_lookalikes_in_the_background() -> None:
    """Discs of four markers' colours far from the hand, larger than the markers, at the
    hand's depth: the first search takes the five that make a hand."""
    extra = [("thumb", (40, 40), 9, DEPTH), ("index", (290, 220), 9, DEPTH), ("ring", (30, 200), 9, DEPTH),
             ("little", (300, 30), 9, DEPTH)]
    tk = _drawn_tracker()
    res = tk.update(*drawn_pair(layout(), extra=extra))
    _check_at(res, layout(), tol_px=1.0)


def test_a_moving_hand_is_followed_and_a_hidden_marker_predicted_then_refound() -> None:
    """The hand drifts 2 px a frame; the ring hides for six frames (predicted, never
    claimed tracked, its value moving on with its motion), then shows and is tracked at
    once."""
    tk = _drawn_tracker()
    for k in range(20):
        c = layout((2.0 * k, 0.5 * k))
        res = tk.update(*drawn_pair(c, hidden=("ring",) if 8 <= k < 14 else (), seed=k))
        if 8 <= k < 14:
            assert res["ring"].state == "predicted", k
            assert abs(res["ring"].left.uv[0] - c["ring"][0]) < 6.0, k
        elif k > 0:
            _check_at(res, c)


@pytest.mark.parametrize("jump", [(0.0, -15.0), (11.0, 10.0), (-13.0, -6.0)])
def test_a_hand_starting_off_from_rest_is_followed_out_of_its_windows(jump) -> None:
    """The hand holds still, then moves ~15 px in one frame: every marker leaves much of its
    search window. The windows are widened the same frame, and every marker is tracked
    where it was drawn."""
    tk = _drawn_tracker()
    for k in range(5):
        tk.update(*drawn_pair(layout(), seed=k))
    moved = layout(jump)
    res = tk.update(*drawn_pair(moved, seed=9))
    _check_at(res, moved, tol_px=0.25)


def _hidden_beside(c: dict, name: str, fake: tuple, hand) -> list:
    """Start-pose frames 0-3; ``name`` hidden at 4-13 while the look-alike disc ``fake``
    shows from 6 on; [(frame, result)] of frames 4-15. The marker must not be tracked
    while hidden, and must be tracked where it was drawn the frame it shows again."""
    tk = _drawn_tracker()
    for k in range(4):
        tk.update(*drawn_pair(c, seed=k), hand)
    out = []
    for k in range(4, 16):
        hidden = (name,) if k < 14 else ()
        extra = [fake] if k >= 6 else []
        res = tk.update(*drawn_pair(c, hidden=hidden, extra=extra, seed=k), hand)
        if k < 14:
            assert res[name].state != "tracked", k
        else:
            assert res[name].state == "tracked", k
            assert np.hypot(*np.subtract(res[name].left.uv, c[name])) < 0.6
        out.append((k, res))
    return out


def test_a_lookalike_outside_its_fingers_reach_is_never_taken_not_even_while_hidden() -> None:
    """Once the start pose gives the bases, the ring marker hides for ten frames while a
    disc of its colour and size shows 70 px beside the hand at the hand's depth (further
    from the ring's base than its finger reaches): the ring is never tracked there, and
    it is tracked again the frame it shows."""
    c = layout()
    tips = {n: drawn_point(p, DEPTH) for n, p in c.items()}
    hand = reach_from_start(tips)
    fake = ("ring", (c["ring"][0] - 90.0, c["ring"][1] + 10.0), 7, DEPTH)
    assert not hand.admits("ring", drawn_point(fake[1], DEPTH))  # the scene does what it says
    for k, res in _hidden_beside(c, "ring", fake, hand):
        if k < 14 and res["ring"].xyz is not None:
            assert np.linalg.norm(res["ring"].xyz - tips["ring"]) < 30.0, k


def test_a_thumb_lookalike_its_base_joint_cannot_swing_to_is_never_taken() -> None:
    """The thumb hides for ten frames while a disc of its colour and size shows across the
    hand at the hand's depth: within the thesis's shell about the thumb's base (u to 3 u),
    but further round from the start pose's thumb direction than the thumb's base joint
    swings. The thumb is never tracked there, and is tracked again the frame it shows."""
    from handrecon.hand.reach import thumb_excess

    c = layout()
    tips = {n: drawn_point(p, DEPTH) for n, p in c.items()}
    hand = reach_from_start(tips)
    u = hand.model.phalanx_mm["thumb"]
    to_h = hand.axes.T

    def shell_and_cone(uv):
        h = to_h @ (drawn_point(uv, DEPTH) - hand.bases["thumb"])
        d = float(np.linalg.norm(h))
        return max(0.0, d - 3 * u, u - d), hand.excess("thumb", drawn_point(uv, DEPTH))

    # A place the shell allows that the cone does not, clear of the other markers.
    spots = [(x, y) for x in range(60, 300, 4) for y in range(40, 230, 4)
             if shell_and_cone((x, y))[0] == 0.0 and shell_and_cone((x, y))[1] > hand.allowance + 10.0
             and min(np.hypot(x - p[0], y - p[1]) for p in c.values()) > 30.0]
    assert spots  # the scene does what it says
    spot = min(spots, key=lambda q: np.hypot(q[0] - c["thumb"][0], q[1] - c["thumb"][1]))
    fake = ("thumb", spot, 7, DEPTH)
    assert thumb_excess(u, 0.0, 3 * u, 0.0, (0.0, 1.0, 0.0), 60.0) == 0.0  # straight along its direction
    _hidden_beside(c, "thumb", fake, hand)


def test_a_lost_marker_is_searched_only_where_its_finger_reaches(monkeypatch) -> None:
    """With the hand known, a hidden marker's search covers the projection of its finger's
    reachable set, not the image: each region is a small part of the frame and holds the
    marker's start position."""
    c = layout()
    tips = {n: drawn_point(p, DEPTH) for n, p in c.items()}
    hand = reach_from_start(tips)
    regions = []
    real = tracker_mod.find_candidates

    def spy(bgr, model, names, lut=None, region=None, **kw):
        if names == ["index"] and region is not None:
            regions.append(region)
        return real(bgr, model, names, lut, region, **kw)

    monkeypatch.setattr(tracker_mod, "find_candidates", spy)
    tk = _drawn_tracker()
    for k in range(3):
        tk.update(*drawn_pair(c, seed=k), hand)
    for k in range(3, 20):
        tk.update(*drawn_pair(c, hidden=("index",), seed=k), hand)
    assert regions
    W, H = 320, 240
    for x, y, w, h in regions:
        assert w * h < 0.35 * W * H
    x, y, w, h = regions[-1]
    assert x <= c["index"][0] <= x + w and y <= c["index"][1] <= y + h


def test_a_wrong_depth_pair_on_the_markers_row_is_refused_by_its_size() -> None:
    """A disc of the index's colour and size sits on the index's epipolar row in the right
    view only, 6 px (about 30 mm of depth) from the index's own right image: the pair with
    it lies inside the finger's reach, near the prediction, on the row; but a ball that
    near would look larger than the index does. The index stays tracked on itself."""
    c = layout()
    tips = {n: drawn_point(p, DEPTH) for n, p in c.items()}
    hand = reach_from_start(tips)
    tk = _drawn_tracker()
    for k in range(8):
        tk.update(*drawn_pair(c, seed=k), hand)
    d = F_PX * BASE_MM / DEPTH
    for k in range(8, 14):
        left, right = drawn_pair(c, seed=k)
        p = (int(round((c["index"][0] - d + 6.0) * 8)), int(round(c["index"][1] * 8)))
        cv2.circle(right, p, 7 * 8, (40, 200, 30), -1, cv2.LINE_AA, shift=3)
        res = tk.update(left, right, hand)
        m = res["index"]
        if m.state == "tracked":
            assert np.linalg.norm(m.xyz - tips["index"]) < 3.0, k


# --------------------------------------------------------------------------- rendered takes


def test_rendered_sequence_640_accuracy_and_reacquisition() -> None:
    """At the camera resolution: a moving, bending hand before clutter (marker- and
    skin-coloured shapes, stripes), brightness drift, noise, JPEG, one occlusion."""
    rig, frames = sequence(2, "alt", 640, 30, marker_colored=4)
    r = evaluate_tracking(rig, frames, picked_model(frames))
    assert r["median_error_px"] < 0.4
    assert r["tracked_fraction"] >= 0.99
    assert r["wrong_fraction"] == 0.0  # "tracked" yet > 3 px off
    assert r["reacquire_frames"] and max(r["reacquire_frames"]) <= 3


@pytest.mark.parametrize("seed, palette", [(4, "warm"), (7, "classic")])
def test_rendered_sequences_320_states(seed: int, palette: str) -> None:
    """Small images, other rigs, colours (one skin-hued orange marker), backgrounds: the
    occluded marker is never claimed while hidden and re-found within 3 frames."""
    rig, frames = sequence(seed, palette, 320, 24, marker_colored=2, moving=1)
    model = picked_model(frames)
    tk = StereoTracker(model, Rectifier.from_rig(rig))
    states = [tk.update(left, right)["middle"].state for _, left, right, _, _ in frames]
    assert states[12:17].count("tracked") == 0
    assert "tracked" in states[17:20]
    r = evaluate_tracking(rig, frames, model)
    assert r["median_error_px"] < 0.6
    assert r["tracked_fraction"] >= 0.95


def test_marker_touched_by_a_same_coloured_stripe_is_found() -> None:
    """A 3 mm stripe of the thumb's colour runs just behind the thumb marker and touches it
    in both views: the five markers are tracked from the first frame, the thumb within a
    few mm (the stripe along the ball's edge pulls its limb circle ~2 px towards it in
    both views alike: a known limit of the centre estimate, README "Left")."""
    from handrecon.synth.scene import Occluder, hand_joints

    rig = StereoRig.make(seed=1)
    tip = hand_joints(np.array([rig.baseline_mm / 2, 10.0, 420.0]))["thumb"][3]
    a, b = tip + (-60.0, -8.2, 8.0), tip + (60.0, -8.2, 8.0)
    (frame,), pal = pose_frames(rig, [np.zeros(3)], [])
    model = picked_model([(0, frame[0], frame[1], frame[2], None)])
    (frame,), _ = pose_frames(rig, [np.zeros(3)], [Occluder(a=a, radius=1.5, colour=pal["thumb"], b=b)])
    left, right, truth, _ = frame
    tk = StereoTracker(model, Rectifier.from_rig(rig))
    for _ in range(3):
        res = tk.update(left, right)
        assert all(r.state == "tracked" for r in res.values())
        assert np.linalg.norm(res["thumb"].xyz - truth["thumb"]["center"]) < 8.0


def _merge_scene():
    """16 frames: the index marker moves onto a big ball of its own colour far behind the
    hand; by parallax they merge in the left view only (from about frame 11)."""
    from handrecon.synth.scene import Occluder, hand_joints

    rig = StereoRig.make(seed=0)
    n = 16
    shifts = np.array([[2.0 * (k - n + 1), 0.0, 0.0] for k in range(n)])
    tip = hand_joints(np.array([rig.baseline_mm / 2, 10.0, 420.0]))["index"][3]
    z = 800.0
    sep = (7.0 + 25.0 * 420.0 / z - 8.0) / 420.0
    ball = Occluder(a=np.array([(tip[0] / tip[2] + sep) * z, tip[1] / tip[2] * z, z]), radius=25.0)
    frames, pal = pose_frames(rig, shifts[:1], [])
    model = picked_model([(0, frames[0][0], frames[0][1], frames[0][2], None)])
    ball.colour = pal["index"]
    frames, _ = pose_frames(rig, shifts, [ball])
    return rig, model, frames


def test_marker_merged_with_a_lookalike_in_one_view_is_tracked_through_its_partner() -> None:
    """By parallax the index merges with a look-alike in the left view only; its look is
    found on the right view's epipolar row, so the pair stays tracked, close to the true
    centre, in every frame."""
    rig, model, frames = _merge_scene()
    tk = StereoTracker(model, Rectifier.from_rig(rig))
    merged = 0
    for k, (left, right, truth, _) in enumerate(frames):
        r = tk.update(left, right)["index"]
        t = truth["index"]
        merged += blob_area_at(left, model, "index", t["left"]["uv"]) > 3 * blob_area_at(right, model, "index",
                                                                                        t["right"]["uv"])
        assert r.state == "tracked", k
        if k > 0:
            for side, o in (("left", r.left), ("right", r.right)):
                assert np.linalg.norm(np.subtract(o.uv, t[side]["uv_center"])) < 1.0, (k, side)
    assert merged >= 4


def test_marker_inside_a_large_object_of_its_colour_is_tracked_by_its_look() -> None:
    """A cluttered, moving take in which the thumb sits inside a large object of its own
    colour in the right view, then passes in front of such objects in both views: tracked
    where it is visible, and never far off."""
    rig, frames = sequence(6, "warm", 640, 40, marker_colored=6, moving=1)
    tk = StereoTracker(picked_model(frames), Rectifier.from_rig(rig))
    visible = tracked = far = 0
    for k, left, right, truth, _ in frames:
        r = tk.update(left, right)["thumb"]
        t = truth["thumb"]
        if t["left"]["uv"] is None or t["right"]["uv"] is None or min(t["left"]["visible"], t["right"]["visible"]) < 0.5:
            continue
        visible += 1
        if r.state == "tracked":
            tracked += 1
            err = max(np.linalg.norm(np.subtract(o.uv, t[s]["uv_center"])) for s, o in (("left", r.left), ("right", r.right)))
            far += err > 3.0
    # 38 of 40: the start-up takes pairs of blobs only (the thumb's look finds it from the
    # next frame on), and one frame merged in both views.
    assert tracked >= 0.95 * visible
    assert far <= 1  # one frame: its blob in one view grown into a look-alike's edge, 5 px


def test_a_speck_of_its_colour_on_the_row_is_not_taken_for_a_hidden_marker() -> None:
    """The left view loses the ring behind a grey ball (the right view still sees it) while
    a speck of its colour, a sixth of its size, shows beside it on the same row at the
    same depth: never tracked, and the left view never follows the speck."""
    from handrecon.synth.scene import Occluder, hand_joints

    rig = StereoRig.make(seed=2)
    frames, pal = pose_frames(rig, [np.zeros(3)] * 3, [])
    model = picked_model([(0, frames[0][0], frames[0][1], frames[0][2], None)])
    tip = hand_joints(np.array([rig.baseline_mm / 2, 10.0, 420.0]))["ring"][3]
    hide = Occluder(a=tip + 0.4 * (rig.left.center - tip), radius=10.0)
    speck = Occluder(a=tip + np.array([-18.0, 0.0, 0.0]), radius=3.0, colour=pal["ring"])
    hidden, _ = pose_frames(rig, [np.zeros(3)] * 4, [hide, speck])
    tk = StereoTracker(model, Rectifier.from_rig(rig))
    for left, right, _, _ in frames:
        assert tk.update(left, right)["ring"].state == "tracked"
    for left, right, truth, _ in hidden:
        assert truth["ring"]["left"]["visible"] < 0.2 < truth["ring"]["right"]["visible"]
        r = tk.update(left, right)["ring"]
        assert r.state != "tracked"
        assert np.hypot(*np.subtract(r.left.uv, truth["ring"]["left"]["uv_center"])) < 3.0


def _swapped(rig: StereoRig) -> Rectifier:
    """The rig's rectification with the cameras' roles swapped (negative disparities)."""
    R = rig.R.T
    T = -R @ rig.T
    R1, R2, P1, P2, Q, *_ = cv2.stereoRectify(rig.right.K, rig.right.dist, rig.left.K, rig.left.dist,
                                              rig.size, R, T.reshape(3, 1), alpha=0.0)
    return Rectifier(rig.right.K, rig.right.dist, R1, P1, rig.left.K, rig.left.dist, R2, P2, Q)


@pytest.mark.parametrize("swapped", [False, True])
def test_a_marker_hidden_in_one_view_is_predicted_where_the_other_view_sees_it(swapped: bool) -> None:
    """The hand moves right, then back while the ring is hidden from the left camera (the
    right one sees it): the hidden view's estimate follows the other view's ray back
    instead of running on, and the marker is tracked again the frame it shows. Also with
    the cameras given the other way round."""
    from handrecon.synth.scene import Occluder, hand_joints

    rig = StereoRig.make(seed=2)
    xs = [0.0, 4.0, 8.0, 12.0, 8.0, 4.0, 0.0, -4.0]
    hidden_at = {4, 5, 6}
    centre = np.array([rig.baseline_mm / 2, 10.0, 420.0])
    frames = []
    for k, x in enumerate(xs):
        occ = []
        if k in hidden_at:
            tip = hand_joints(centre + (x, 0.0, 0.0))["ring"][3]
            occ = [Occluder(a=tip + 0.4 * (rig.left.center - tip), radius=10.0)]
        (f,), _ = pose_frames(rig, [np.array([x, 0.0, 0.0])], occ)
        frames.append(f)
    side = "right" if swapped else "left"
    first = frames[0][1] if swapped else frames[0][0]
    from handrecon.markers.autotune import model_from_picks

    model = model_from_picks(first, {f: frames[0][2][f][side]["uv"] for f in FINGERS})
    tk = StereoTracker(model, _swapped(rig) if swapped else Rectifier.from_rig(rig))
    assert tk.rect.max_disparity_sign() == (-1.0 if swapped else 1.0)
    for k, (left, right, truth, _) in enumerate(frames):
        r = tk.update(right, left)["ring"] if swapped else tk.update(left, right)["ring"]
        hidden, seen = (r.right, r.left) if swapped else (r.left, r.right)
        c = truth["ring"]["left"]["uv_center"]
        if k in hidden_at:
            assert truth["ring"]["left"]["visible"] < 0.2 and seen.state == "tracked"
            assert hidden.uv is not None and np.hypot(*np.subtract(hidden.uv, c)) < 3.0, (k, hidden.uv, c)
        else:
            assert r.state == "tracked", k


def test_a_pair_of_lookalikes_at_the_wrong_depth_is_not_taken() -> None:
    """While the ring hides, discs of its colour show in both views on one epipolar row at
    a third of the hand's disparity (far behind it): not taken, and the marker is tracked
    within a frame of showing again."""
    rig, clear, hidden, model = ring_behind_a_ball()
    tk = StereoTracker(model, Rectifier.from_rig(rig))
    colour, fake_l, fake_r = lookalike_pair(rig, clear, (-120, 40), 1 / 3)
    states = []
    for k in range(18):
        left, right = (hidden[0].copy(), hidden[1].copy()) if 3 <= k < 14 else (clear[0], clear[1])
        if 5 <= k < 11:
            for img, p in ((left, fake_l), (right, fake_r)):
                cv2.circle(img, (int(round(p[0])), int(round(p[1]))), 9, colour, -1, cv2.LINE_AA)
        states.append(tk.update(left, right)["ring"].state)
    assert "tracked" not in states[3:14]
    assert "tracked" in states[14:16] and all(s == "tracked" for s in states[16:])


def test_a_lookalike_far_bigger_than_the_hidden_marker_is_not_taken_for_it() -> None:
    """While the ring hides, a disc of its colour 1.7x its radius shows beside the hand in
    both views, on one row at the hand's own depth: a ball has one size at one depth, so
    this is not it; the marker is tracked within a frame of showing again."""
    rig, clear, hidden, model = ring_behind_a_ball()
    tk = StereoTracker(model, Rectifier.from_rig(rig))
    colour, fake_l, fake_r = lookalike_pair(rig, clear, (10, 45), 1.0)
    for _ in range(8):
        tk.update(clear[0], clear[1])
    r_px = tk.tracks["ring"].views[0].radius
    states, taken = [], []
    for k in range(8, 23):
        left, right = (hidden[0].copy(), hidden[1].copy()) if k < 19 else (clear[0], clear[1])
        if 10 <= k < 16:
            for img, p in ((left, fake_l), (right, fake_r)):
                cv2.circle(img, (int(round(p[0])), int(round(p[1]))), int(round(1.7 * r_px)), colour, -1, cv2.LINE_AA)
        m = tk.update(left, right)["ring"]
        states.append(m.state)
        if m.state == "tracked" and k < 19:
            taken.append(k)
    assert not taken
    assert "tracked" in states[11:13] and all(s == "tracked" for s in states[13:])


def test_a_crescent_of_a_marker_beside_an_occluder_is_predicted_not_measured() -> None:
    """A grey ball in front of the left camera hides 70 % of the ring for four frames: it is
    not triangulated from the crescent; the left view follows the right view's ray (within
    0.5 px) and measures it again once it shows."""
    from handrecon.synth.scene import Occluder, hand_joints

    rig = StereoRig.make(seed=2)
    centre = np.array([rig.baseline_mm / 2, 10.0, 420.0])
    tip = hand_joints(centre)["ring"][3]
    frames = []
    for k in range(10):
        occ = [Occluder(a=tip + 0.4 * (rig.left.center - tip) + np.array([4.5, 0.0, 0.0]), radius=6.0)] \
            if 3 <= k < 7 else []
        (f,), _ = pose_frames(rig, [np.zeros(3)], occ)
        frames.append(f)
    model = picked_model([(0, frames[0][0], frames[0][1], frames[0][2], None)])
    tk = StereoTracker(model, Rectifier.from_rig(rig))
    for k, (left, right, truth, _) in enumerate(frames):
        r = tk.update(left, right)["ring"]
        err = np.hypot(*np.subtract(r.left.uv, truth["ring"]["left"]["uv_center"]))
        if 3 <= k < 7:
            assert truth["ring"]["left"]["visible"] < 0.35
            assert r.state == "predicted" and r.right.state == "tracked", k
        elif k > 0:
            assert r.state == "tracked", k
        if k > 0:
            assert err < 0.5, (k, err)


def test_a_finger_moving_fast_in_depth_past_a_moving_lookalike_stays_tracked() -> None:
    """The index runs into a moving disc of its colour in the left view while its finger
    moves 2-3 px of disparity a frame: tracked through it, never wrongly."""
    rig, frames = sequence(12, "classic", 640, 40, marker_colored=6, moving=2)
    r = evaluate_tracking(rig, frames, picked_model(frames))
    assert r["tracked_fraction"] >= 0.98
    assert r["wrong_fraction"] == 0.0
    assert r["median_error_px"] < 0.3


def test_warm_up_leaves_tracking_as_it_was() -> None:
    """Loading the compiled kernels ahead of a run changes no result."""
    rig, frames = sequence(3, "classic", 320, 6)
    model = picked_model(frames)
    runs = []
    for warm in (False, True):
        if warm:
            warm_up()
        tk = StereoTracker(model, Rectifier.from_rig(rig))
        runs.append([{n: (m.state, m.left.uv) for n, m in tk.update(l, r).items()} for _, l, r, _, _ in frames])
    assert runs[0] == runs[1]
    assert sum(m[0] == "tracked" for m in runs[1][-1].values()) >= 4


# --------------------------------------------------------------------------- free-running cameras


def _free_running_take(n: int = 24, late_frames: float = 0.5):
    """Drawn pairs of a hand bobbing up and down (up to ~9 px a frame) whose right view is
    exposed ``late_frames`` of a frame after the left one: [(left, right, t_left, t_right,
    left-time centres)]."""
    out = []
    for k in range(n):
        def at(frame):
            return layout((0.0, 30.0 * math.sin(2 * math.pi * frame / 20.0)))
        c_left, c_right = at(k), at(k + late_frames)
        d = F_PX * BASE_MM / DEPTH
        from tracker_scenes import draw
        left = draw(c_left, seed=k)
        right = draw({m: p - (d, 0.0) for m, p in c_right.items()}, seed=k + 100)
        out.append((left, right, k / 30.0, (k + late_frames) / 30.0, c_left))
    return out


def test_a_late_right_camera_is_aligned_to_the_left_instant_by_its_capture_times() -> None:
    """The right camera exposes half a frame after the left while the hand moves up and
    down: unaligned, the rows disagree by up to ~4 px and pairs fail; with the frames'
    capture times each right observation is moved along its own track to the left's
    instant, every marker is tracked and its 3D point is the left-time one."""
    from handrecon.stereo.time_align import TimeSync

    take = _free_running_take()
    plain = _drawn_tracker()
    aligned = _drawn_tracker()
    sync = TimeSync()
    lost_plain = 0
    for k, (left, right, tl, tr, c) in enumerate(take):
        lost_plain += sum(m.state != "tracked" for m in plain.update(left, right).values())
        res = aligned.update(left, right, timing=sync.pair(tl, tr, True))
        if k >= 6:  # the marker acquired, and a right track of a few observations
            _check_at(res, c, tol_px=0.8)
            assert all(not m.unaligned for m in res.values())
    assert lost_plain > 10  # the situation the test is about


def test_with_the_offset_not_yet_known_a_moving_marker_still_pairs_within_half_a_frame() -> None:
    """The same late right camera, no capture times and no estimate yet (the motion has
    not told the offset): the two images are at most half a frame apart, so each marker's
    rows may differ by its row speed times half a frame. Every marker stays tracked, on
    its left-view centre; its depth is off only by what the skew does to the disparity."""
    from handrecon.stereo.time_align import TimeSync

    take = _free_running_take()
    tk = _drawn_tracker()
    sync = TimeSync(None, None)  # no estimator: the offset stays unknown
    for k, (left, right, tl, _, c) in enumerate(take):
        timing = sync.pair(tl, tl, False)
        assert timing.dt_right is None
        res = tk.update(left, right, timing=timing)
        if k >= 6:
            for n, p in c.items():
                assert res[n].state == "tracked", (k, n)
                assert np.hypot(*np.subtract(res[n].left.uv, p)) < 0.8, (k, n)


def test_a_marker_in_front_of_its_colour_from_the_first_frame_is_found_by_its_shading() -> None:
    """The thumb's ball before a large ball of its own colour from frame 0 (its mask is one
    with the object's, so it has no clean frame to learn a look from): it is taken where
    the start pose's layout puts it as a ball shaded like the four held ones, on its
    rendered centre, and followed by that look; never tracked anywhere else."""
    from handrecon.markers.autotune import model_from_picks
    from handrecon.synth.scene import PALETTES, Occluder, hand_joints

    rig = StereoRig.make(seed=2)
    tip = hand_joints(np.array([rig.baseline_mm / 2, 10.0, 420.0]))["thumb"][3]
    colour = tuple(0.75 * float(c) for c in PALETTES["classic"]["thumb"])
    frames, _ = pose_frames(rig, np.zeros((8, 3)), [Occluder(a=tip + np.array([25.0, 10.0, 120.0]), radius=45.0,
                                                              colour=colour)])
    model = model_from_picks(frames[0][0], {f: frames[0][2][f]["left"]["uv"] for f in FINGERS})
    tk = StereoTracker(model, Rectifier.from_rig(rig))
    states = []
    for left, right, truth, _ in frames:
        m = tk.update(left, right)["thumb"]
        if m.state == "tracked":  # its shading's centre: ~2 px, 2-3 mm (a finger hides part of it)
            assert np.hypot(*np.subtract(m.left.uv, truth["thumb"]["left"]["uv_center"])) < 3.0
            assert np.linalg.norm(m.xyz - np.asarray(truth["thumb"]["center"])) < 3.0
        states.append(m.state)
    assert "tracked" in states[:4] and states[-4:] == ["tracked"] * 4, states

"""Whole-hand solver: start-pose initialisation, late markers, per-frame solving, pose_hand."""

import numpy as np
import pytest

from handrecon import FINGERS
from handrecon.hand.model import (base_layout, camera_to_hand, default_hand_model,
                                  hand_model_from_mapping, hand_to_camera)
from handrecon.hand.solver import (HandSolver, bench_ik, pose_hand, random_finger_angles,
                                   synthetic_start_tips)

PALM = np.array([-20.0, 30.0, 420.0])  # mm, camera frame


@pytest.fixture
def model():
    return default_hand_model()


def _noisy(tips, rng, sigma):
    return {f: p + rng.normal(0, sigma, 3) for f, p in tips.items()}


def test_start_pose_is_exact_and_right_handed(model):
    j = pose_hand(model, PALM)
    for f in ("index", "middle", "ring", "little"):
        u = model.phalanx_mm[f]
        # straight up in the image: -Y of the camera
        assert np.allclose(j[f] - j[f][0], np.outer([0, 1, 2, 3], [0, -u, 0]))
    td_cam = np.array(model.thumb_direction) * [1, -1, -1]
    assert np.allclose(j["thumb"] - j["thumb"][0], np.outer([0, 1, 2, 3], model.phalanx_mm["thumb"] * td_cam))
    assert j["index"][0, 0] > j["middle"][0, 0] > j["ring"][0, 0] > j["little"][0, 0]  # image right..left
    assert j["thumb"][0, 0] > j["middle"][0, 0] and j["thumb"][0, 1] > j["index"][0, 1]  # index side, lower


def test_bases_recovered_exactly_from_start_tips(model):
    solver = HandSolver(model)
    tips = synthetic_start_tips(model, PALM)
    for k in range(model.start_frames - 1):
        pose = solver.update(tips)
        assert not pose.initialised and pose.status.startswith(f"collecting start pose {k + 1}/")
        assert all(v is None for v in pose.joints.values())
    pose = solver.update(tips)
    assert pose.initialised and pose.status == "ready"
    want = base_layout(camera_to_hand(PALM))
    for f in FINGERS:
        assert np.abs(solver.bases[f] - want[f]).max() < 1e-9
        # Start pose comes back exactly.
        assert np.abs(pose.joints[f] - pose_hand(model, PALM)[f]).max() < 1e-9


def test_noisy_start_frames_average_out(model):
    rng = np.random.default_rng(0)
    m = hand_model_from_mapping({**_as_mapping(model), "start_frames": 200})
    solver = HandSolver(m)
    tips = synthetic_start_tips(m, PALM)
    for _ in range(200):
        solver.update(_noisy(tips, rng, 1.0))
    want = base_layout(camera_to_hand(PALM))
    assert max(np.abs(solver.bases[f] - want[f]).max() for f in FINGERS) < 0.3


def _as_mapping(m):
    return {"phalanx_mm": dict(m.phalanx_mm), "coupling": list(m.coupling), "dift": m.dift,
            "max_iterations": m.max_iterations, "start_frames": m.start_frames,
            "thumb_direction": list(m.thumb_direction)}


def test_late_markers_initialise_when_they_appear(model):
    solver = HandSolver(model)
    tips = synthetic_start_tips(model, PALM)
    partial = dict(tips, little=None)
    for _ in range(7):
        pose = solver.update(partial)
        assert not pose.initialised and "0/" in pose.status and "little" in pose.status
    nan = dict(tips, ring=np.array([np.nan, 0, 0]))
    assert not solver.update(nan).initialised and "0/" in solver.update(nan).status
    for k in range(model.start_frames):
        pose = solver.update(tips)
    assert pose.initialised and k == model.start_frames - 1


def test_moving_hand_is_solved_in_camera_frame(model):
    # Random poses frame after frame (the fingers jump, some bend back at the MCP) with the
    # palm held where the start pose put it: the palm="fixed" solver, the thesis's.
    tight = hand_model_from_mapping({**_as_mapping(model), "dift": 1e-9, "max_iterations": 60})
    solver = HandSolver(tight, palm="fixed")
    for _ in range(tight.start_frames):
        solver.update(synthetic_start_tips(tight, PALM))
    rng = np.random.default_rng(8)
    checked = 0
    for _ in range(100):
        angles = {f: random_finger_angles(rng, tight.coupling) for f in FINGERS[1:]}
        thumb = (rng.uniform(0.5, 1.8), rng.uniform(0.0, 1.2), rng.uniform(1.2, 2.9) * tight.phalanx_mm["thumb"])
        truth = pose_hand(tight, PALM, angles, thumb)
        pose = solver.update({f: j[3] for f, j in truth.items()})
        for f in FINGERS:
            assert np.abs(pose.joints[f][3] - truth[f][3]).max() < 1e-9  # tip on the marker
            L = np.linalg.norm(np.diff(pose.joints[f], axis=0), axis=1)
            assert np.allclose(L, tight.phalanx_mm[f])
        assert np.abs(pose.joints["thumb"] - truth["thumb"]).max() < 1e-9
        for f in FINGERS[1:]:
            if pose.flags[f] == "" and not pose.clamped[f] and \
                    np.linalg.norm(truth[f][3] - truth[f][0]) > 1.05 * tight.phalanx_mm[f]:
                # The coupled pose is the unique root: all joints come back.
                assert np.abs(pose.joints[f] - truth[f]).max() < 1e-5
                checked += 1
    assert checked > 200


def test_untracked_finger_after_init_has_no_joints(model):
    solver = HandSolver(model, palm="fixed")
    tips = synthetic_start_tips(model, PALM)
    for _ in range(model.start_frames):
        solver.update(tips)
    pose = solver.update(dict(tips, middle=None, thumb=[np.nan, 1, 2]))
    assert pose.joints["middle"] is None and pose.flags["middle"] == "not tracked"
    assert pose.joints["thumb"] is None
    assert pose.joints["index"] is not None
    far = dict(tips, index=tips["index"] + [0, -500.0, 0])  # far above the hand
    pose = solver.update(far)
    assert pose.clamped["index"] and pose.joints["index"] is not None


def test_bench_ik_reports_both_methods():
    r = bench_ik(30)
    for k in ("root_ms_per_frame", "thesis_ms_per_frame", "root_mean_iterations", "thesis_mean_iterations"):
        assert r[k] > 0
    assert r["root_mean_iterations"] < r["thesis_mean_iterations"]


def test_start_pose_needs_a_still_hand():
    """A finger that is already bending keeps the start pose from being taken; a single
    mis-measured frame does not, and is left out of the mean."""
    from handrecon.hand.model import default_hand_model
    from handrecon.hand.solver import HandSolver, synthetic_start_tips

    model = default_hand_model()
    solver = HandSolver(model)
    tips = synthetic_start_tips(model, np.array([30.0, 40.0, 450.0]))
    n = model.start_frames
    for k in range(2 * n):  # the index finger bends 3 mm per frame: never still
        moving = dict(tips)
        moving["index"] = tips["index"] + np.array([0.0, 0.5 * k, -3.0 * k])
        pose = solver.update(moving)
        assert not pose.initialised
    assert "still" in pose.status
    for k in range(n):  # held still, with one wild frame in the middle
        frame = dict(tips)
        if k == n // 2:
            frame["ring"] = tips["ring"] + np.array([0.0, 0.0, 40.0])
        pose = solver.update(frame)
    assert pose.initialised
    for f, b in solver.bases_camera().items():
        expect = tips[f] - 3 * model.phalanx_mm[f] * (
            np.array([0, -1.0, 0]) if f != "thumb" else
            np.array([1, -1, -1]) * model.thumb_direction / np.linalg.norm(model.thumb_direction))
        assert np.linalg.norm(b - expect) < 1e-6, f


@pytest.mark.parametrize("method", ["root", "thesis"])
def test_update_poses_each_finger_on_its_own_with_gaps_and_bad_tips(model, method):
    """Missing, broken or far tips of some fingers change nothing for the others (a solver
    given that finger's tip alone poses it bit for bit the same), and every posed finger is
    a chain of its phalanx length from its start-pose base (SPEC: tip - 3 u dir), its tip on
    the target (a finger's moved into its plane) unless the target lies outside the
    solution space, which is exactly when it is reported clamped."""
    from hand_oracles import in_fig37

    start = synthetic_start_tips(model, PALM)
    # The fixed palm (the thesis): with its pose tracked, a finger's tip moves the palm too.
    solver, alone = HandSolver(model, method=method, palm="fixed"), HandSolver(model, method=method, palm="fixed")
    for _ in range(model.start_frames):
        solver.update(start)
        alone.update(start)
    rng = np.random.default_rng(21)
    seen = {"none": 0, "bad": 0, "clamped": 0, "posed": 0}
    for _ in range(150):
        angles = {f: random_finger_angles(rng, model.coupling) for f in FINGERS[1:]}
        truth = pose_hand(model, PALM, angles)
        tips = {}
        for f in FINGERS:
            p, r = truth[f][3] + rng.normal(0, 1.0, 3), rng.random()
            if r < 0.15:
                p = None
            elif r < 0.25:
                p = [np.nan, 1.0, 2.0]
            elif r < 0.4:
                p = truth[f][0] + 4.0 * (p - truth[f][0])  # out of reach
            elif r < 0.5:
                p = list(p)
            tips[f] = p
        pose = solver.update(tips)
        for f in FINGERS:
            p = tips[f]
            if p is None or not np.isfinite(p).all():
                assert pose.joints[f] is None and pose.flags[f] == "not tracked"
                seen["none" if p is None else "bad"] += 1
                continue
            u, j, T = model.phalanx_mm[f], pose.joints[f], np.asarray(p, float)
            np.testing.assert_array_equal(alone.update({f: p}).joints[f], j)
            direction = (np.array([0, -1.0, 0]) if f != "thumb" else
                         np.array([1, -1, -1]) * model.thumb_direction / np.linalg.norm(model.thumb_direction))
            base = start[f] - 3 * u * direction  # camera frame
            assert np.abs(j[0] - base).max() < 1e-9
            assert np.abs(np.linalg.norm(np.diff(j, axis=0), axis=1) - u).max() < 1e-9 * u
            if f == "thumb":
                outside = not u <= np.linalg.norm(T - base) <= 3 * u
                on_target = T
            else:  # camera -> thesis units: a along z_H = -Z, b along y_H = -Y
                outside = not in_fig37(-(T[2] - base[2]) / u, -(T[1] - base[1]) / u)
                on_target = np.array([base[0], T[1], T[2]])
                assert np.abs(j[:, 0] - base[0]).max() < 1e-9  # no sideways motion
            assert pose.clamped[f] == outside
            if not outside:
                assert np.abs(j[3] - on_target).max() < 1e-9 * u
                seen["posed"] += 1
            seen["clamped"] += pose.clamped[f]
    assert min(seen.values()) > 20


@pytest.mark.parametrize("wobble_mm, still", [(7.9, True), (8.1, False)])
def test_start_pose_frames_count_within_8_mm_of_their_median(model, wobble_mm, still):
    """README: a start-pose frame counts only while every fingertip stays within 8 mm of
    the median: a tip that wobbles 7.9 mm either side of it lets the pose be taken, 8.1 mm
    does not (every frame is then out, more than the one in five allowed)."""
    solver = HandSolver(model)
    tips = synthetic_start_tips(model, PALM)
    for k in range(model.start_frames):
        frame = dict(tips)
        frame["ring"] = tips["ring"] + np.array([wobble_mm if k % 2 else -wobble_mm, 0.0, 0.0])
        pose = solver.update(frame)
    # an even count of frames: the median of the ring's x lies halfway, each tip wobble_mm off
    assert model.start_frames % 2 == 0
    assert pose.initialised == still


def test_moved_palm_is_solved_in_the_moved_hand_frame(model):
    """The whole hand turned 15 degrees and moved 30 mm, its pose measured exactly by
    three palm markers: every finger's joints are the truth's (pose_hand's joints moved
    with the palm), as with the palm at rest; the tips are posed, unmoved onto the
    marker within the solver's tolerance."""
    import cv2
    from dataclasses import replace

    from handrecon.hand.model import palm_marker_layout

    tight = replace(hand_model_from_mapping({**_as_mapping(model), "dift": 1e-9, "max_iterations": 60}),
                    palm_markers={"knuckle": (0.0, -12.0, 12.0), "wrist": (-10.0, -100.0, 15.0),
                                  "edge": (-52.0, -40.0, 0.0)})
    marks0 = {n: hand_to_camera(p) for n, p in palm_marker_layout(tight, camera_to_hand(PALM)).items()}
    solver = HandSolver(tight)
    for _ in range(tight.start_frames):
        solver.update(synthetic_start_tips(tight, PALM), marks0)
    R, _ = cv2.Rodrigues(np.array([0.1, 0.2, -0.12]))
    t = np.array([20.0, -15.0, 16.0])
    marks = {n: R @ p + t for n, p in marks0.items()}
    for _ in range(40):  # the filter settles on the new place
        solver.update({}, marks)
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(40):
        angles = {f: random_finger_angles(rng, tight.coupling) for f in FINGERS[1:]}
        truth = {f: j @ R.T + t for f, j in pose_hand(tight, PALM, angles).items()}
        # measured=(): the random poses (some bend back at the MCP, which the palm's prior
        # takes for a tilt) do not inform the palm; the markers alone place it.
        pose = solver.update({f: j[3] for f, j in truth.items()}, marks, measured=())
        np.testing.assert_allclose(pose.palm.R, R, atol=2e-5)
        for f in FINGERS[1:]:
            if pose.flags[f] == "" and not pose.clamped[f]:
                np.testing.assert_allclose(pose.joints[f], truth[f], atol=5e-3)
                checked += 1
    assert checked > 80


def test_predicted_tips_are_posed_but_move_the_palm_no_more_than_absent_ones(model):
    """With the palm tracked, a tip given but not ``measured`` (the tracker's prediction) is
    posed, yet the palm's pose is, bit for bit, the one a copy of the palm estimator
    reaches from the measured tips alone through its own mapping API (a hand drifting
    sideways and flexing, some tips missing, some predicted)."""
    import copy

    start = synthetic_start_tips(model, PALM)
    solver = HandSolver(model)
    for _ in range(model.start_frames):
        solver.update(start)
    oracle = copy.deepcopy(solver.palm)
    rng = np.random.default_rng(8)
    posed_predicted = moved = 0
    for k in range(80):
        angles = {f: random_finger_angles(rng, model.coupling) for f in FINGERS[1:]}
        truth = pose_hand(model, PALM + np.array([0.6 * k, 0.2 * k, 0.0]), angles)
        tips = {f: (None if rng.random() < 0.1 else truth[f][3] + rng.normal(0, 0.5, 3)) for f in FINGERS}
        measured = [f for f in FINGERS if rng.random() < 0.75]
        pose = solver.update(tips, measured=measured)
        want = oracle.update({f: tips[f] for f in measured})
        assert pose.palm.R.tobytes() == want.R.tobytes() and pose.palm.t.tobytes() == want.t.tobytes()
        moved += not solver.palm.held
        for f in FINGERS:
            assert (pose.joints[f] is None) == (tips[f] is None)
            posed_predicted += tips[f] is not None and f not in measured
    assert moved > 10 and posed_predicted > 40

"""Reprojection: rectified pixel pairs back to 3D in the left camera's own frame."""

import cv2
import numpy as np
import pytest

from handrecon.stereo.reproject import reproject, triangulate_rows


@pytest.fixture(scope="module")
def rig():
    """A known, slightly misaligned stereo rig and its OpenCV rectification."""
    K1 = np.array([[620.0, 0, 318.0], [0, 615.0, 241.0], [0, 0, 1]])
    K2 = np.array([[640.0, 0, 325.0], [0, 636.0, 236.0], [0, 0, 1]])
    D = np.zeros(5)
    R, _ = cv2.Rodrigues(np.array([0.02, -0.05, 0.01]))
    T = np.array([-62.0, 1.5, 2.0])  # mm: right camera to the right of the left one
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D, K2, D, (640, 480), R, T.reshape(3, 1), alpha=0)
    return dict(R=R, T=T, R1=R1, R2=R2, P1=P1, P2=P2, Q=Q)


def _project_rectified(X, rig):
    """(N, 3) mm left-camera points -> rectified (N, 2) pixels in both views."""
    Xr = X @ rig["R1"].T  # into the rectified left frame
    hom = np.c_[Xr, np.ones(len(X))]
    l = hom @ rig["P1"].T
    r = hom @ rig["P2"].T
    return l[:, :2] / l[:, 2:], r[:, :2] / r[:, 2:]


def test_known_points_come_back_to_within_1e_6_mm(rig):
    rng = np.random.default_rng(3)
    X = np.c_[rng.uniform(-150, 150, 500), rng.uniform(-120, 120, 500), rng.uniform(250, 900, 500)]
    uv_l, uv_r = _project_rectified(X, rig)
    # The construction really is the rectified pair of the physical right camera.
    phys, _ = cv2.projectPoints(X, cv2.Rodrigues(rig["R2"] @ rig["R"])[0], rig["R2"] @ rig["T"],
                                rig["P2"][:3, :3], None)
    assert np.abs(phys.reshape(-1, 2) - uv_r).max() < 1e-6
    assert np.abs(uv_l[:, 1] - uv_r[:, 1]).max() < 1e-6  # row-aligned
    out = reproject(uv_l, uv_r, rig["Q"], rig["R1"])
    assert out.shape == (500, 3)
    assert np.abs(out - X).max() < 1e-6


def test_bad_rows_are_nan_not_exceptions(rig):
    X = np.array([[10.0, -20.0, 400.0], [0.0, 0.0, 600.0], [30.0, 5.0, 500.0], [1.0, 2.0, 300.0]])
    uv_l, uv_r = _project_rectified(X, rig)
    uv_l[1, 0] = np.nan                  # lost marker
    uv_r[2, 0] = uv_l[2, 0]              # zero disparity: at infinity
    uv_r[3, 0] = uv_l[3, 0] + 15.0       # wrong-signed disparity: behind the cameras
    out = reproject(uv_l, uv_r, rig["Q"], rig["R1"])
    assert np.abs(out[0] - X[0]).max() < 1e-6
    assert np.isnan(out[1:]).all()


def test_single_point_and_empty_input(rig):
    X = np.array([[5.0, 5.0, 450.0]])
    uv_l, uv_r = _project_rectified(X, rig)
    assert np.abs(reproject(uv_l[0], uv_r[0], rig["Q"], rig["R1"]) - X).max() < 1e-6
    assert reproject(np.zeros((0, 2)), np.zeros((0, 2)), rig["Q"], rig["R1"]).shape == (0, 3)


def _depth_per_px(Q, R1, P1, z=450.0):
    """mm of depth (in the rectified frame, where Z = f B / d holds) that one px of
    disparity is worth at depth z on the optical axis, from reproject: Z at d -/+ 0.5 px."""
    f, B = P1[0, 0], 1.0 / abs(Q[3, 2])  # Q[3, 2] = -1 / Tx
    d = f * B / z
    c = np.array([[P1[0, 2], P1[1, 2]]])
    zs = [(reproject(c, c - [[dd, 0.0]], Q, R1) @ R1.T)[0, 2] for dd in (d - 0.5, d + 0.5)]
    return zs[0] - zs[1], z * z / (f * B)


def test_one_px_of_disparity_in_depth_is_z2_over_f_b(rig):
    got, closed = _depth_per_px(rig["Q"], rig["R1"], rig["P1"])
    assert got == pytest.approx(closed, rel=1e-3)


def test_one_px_of_disparity_on_the_demo_rig_at_45_cm():
    """README: depth comes from the disparity, and 1 px of it is ~4.6 mm at 45 cm (the
    demo's rig: f 732 px, baseline 61 mm)."""
    from handrecon.synth.rig import StereoRig

    r = StereoRig.make(seed=0)  # SessionSpec's default seed: the demo's rig
    R1, _, P1, _, Q, _, _ = cv2.stereoRectify(r.left.K, r.left.dist, r.right.K, r.right.dist, r.size,
                                              r.R, r.T.reshape(3, 1), alpha=0)
    got, _ = _depth_per_px(Q, R1, P1)
    assert 4.4 <= got <= 4.8, got


def test_compiled_rows_are_opencvs_triangulation_and_numpys_reprojection(rig):
    """triangulate_rows against cv2.triangulatePoints (an independent oracle) and against
    the numpy reprojection on random pairs, bad rows (NaN, zero and wrong-signed
    disparity) included: the same rows are refused, the rest agree to float rounding."""
    rng = np.random.default_rng(11)
    X = np.c_[rng.uniform(-150, 150, 400), rng.uniform(-120, 120, 400), rng.uniform(250, 900, 400)]
    uv_l, uv_r = _project_rectified(X, rig)
    uv_r[:, 1] += rng.uniform(-2.0, 2.0, len(X))  # rows off by noise: only the left row counts
    uv_l[0, 0] = np.nan
    uv_r[1, 0] = uv_l[1, 0]  # zero disparity
    uv_r[2, 0] = uv_l[2, 0] + 30.0  # behind the rig
    Q, R1 = np.ascontiguousarray(rig["Q"]), np.ascontiguousarray(rig["R1"])
    out = triangulate_rows(np.c_[uv_l, uv_r], Q, R1)
    ref = reproject(uv_l, uv_r, Q, R1)
    ok = np.isfinite(ref).all(axis=1)
    assert not ok[:3].any() and ok[3:].all()
    assert np.array_equal(out[:, 4] == 1.0, ok)
    assert np.allclose(out[ok, :3], ref[ok], rtol=1e-13, atol=1e-10)
    assert np.allclose(out[ok, 3], (ref[ok] @ R1.T)[:, 2], rtol=1e-13, atol=1e-10)
    h = cv2.triangulatePoints(rig["P1"], rig["P2"], uv_l[ok].T, np.c_[uv_r[ok, 0], uv_l[ok, 1]].T)
    oracle = (h[:3] / h[3]).T @ R1  # rectified frame -> left camera frame
    assert np.abs(out[ok, :3] - oracle).max() < 1e-6 * np.abs(oracle).max()

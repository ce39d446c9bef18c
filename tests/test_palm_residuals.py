"""The palm's compiled residuals: values from the geometry, Jacobian rows by finite differences."""

import math

import numpy as np

from handrecon import FINGERS
from handrecon.hand.model import default_hand_model
from handrecon.hand.palm_pose import rotation_from_vector
from handrecon.hand.palm_residuals import PARAMS, McpBound, buffer_rows, palm_residuals

PARAM = {"tip_sigma_mm": 1.0, "marker_sigma_mm": 1.0, "bound_margin_mm": 2.0, "huber_sigmas": 3.0,
         "mcp_tolerance_rad": 0.1}


def _evaluate(R, c, tips, marks, bases0, marks0, u, mcp):
    out = np.empty((buffer_rows(len(marks)), 9))
    params = np.array([PARAM[k] for k in PARAMS])
    n, used, rej, nis, bound = palm_residuals(tips, marks, R, c, bases0, marks0, u, mcp.D, mcp.psi,
                                              params, math.inf, math.inf, out)
    return out[:n].copy(), used, rej, nis, bound


def test_residuals_and_their_jacobian():
    rng = np.random.default_rng(3)
    model = default_hand_model()
    u = np.array([model.phalanx_mm[f] for f in FINGERS])
    mcp = McpBound(model.coupling)
    bases0 = rng.normal(0, 30, (5, 3))
    marks0 = rng.normal(0, 40, (2, 3))
    R = rotation_from_vector(rng.normal(0, 0.2, 3))
    c = rng.normal(0, 50, 3) + np.array([0.0, 0.0, 450.0])
    # Tips well outside every bound too (far out along -y_H, i.e. +Y), so bound rows appear.
    tips = c + (bases0 + rng.normal(0, 8, (5, 3)) + np.array([0.0, 120.0, 0.0])) @ R.T
    tips[2] = np.nan  # the middle finger not measured
    # Markers where the pose puts them: their rows linearise about the start position,
    # exact at zero residual (Gauss-Newton's own approximation elsewhere).
    marks = c + marks0 @ R.T
    rows, used, rej, nis, bound = _evaluate(R, c, tips, marks, bases0, marks0, u, mcp)
    assert (used, rej) == (3 + 2, 0) and bound
    L = (tips - c) @ R  # each tip taken back to the start pose, relative to the pivot
    planes = rows[rows[:, 8] == 0.0, 0]
    want = [L[f, 0] - bases0[f, 0] for f in (1, 3, 4)]
    want += list((marks0 - (marks - c) @ R).ravel())
    assert np.allclose(planes, want, atol=1e-9)
    # Jacobian rows: the residuals' derivatives over (rotation vector, pivot shift) with
    # R -> R Exp(w), c -> c + R dc, by central differences.
    h = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        plus = _evaluate(R @ rotation_from_vector(e[:3]), c + R @ e[3:], tips, marks, bases0, marks0, u, mcp)[0]
        minus = _evaluate(R @ rotation_from_vector(-e[:3]), c - R @ e[3:], tips, marks, bases0, marks0, u, mcp)[0]
        assert plus.shape == minus.shape == rows.shape
        assert np.allclose((plus[:, 0] - minus[:, 0]) / (2 * h), rows[:, 1 + k], atol=1e-5)
    # Held statistics: the Huber-clipped mean square of the planes and markers.
    k = PARAM["huber_sigmas"] * PARAM["tip_sigma_mm"]
    assert math.isclose(nis, float(np.mean(np.minimum(np.abs(planes), k) ** 2)), rel_tol=1e-12)

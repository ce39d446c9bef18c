"""The palm's rigid motion after the start pose: one pose per frame, from what is measured.

A :class:`PalmPose` ``(R, t)`` maps start-pose positions to this frame's, in the LEFT
CAMERA frame: ``X_now = R @ X_start + t`` (R (3, 3), t (3,) mm). The start pose is the
identity. :class:`PalmEstimator` holds the start-pose state (finger bases, palm markers)
and the current pose; the IK (:class:`handrecon.hand.solver.HandSolver`) and the marker
tracker both read it: the bases, each finger's plane, the hand frame's axes, the reach,
the pose's uncertainty, and the next frame's predicted pose.

The estimator (an extended Kalman filter on the pose and its velocity, its update a
Gauss-Newton step on the cost below; ``iterations`` steps, eight when re-acquiring):

* State: rotation R and the position c of the pivot (the start bases' centroid, so that
  turning and moving are nearly independent), their angular and linear velocities in
  the palm's own axes, and a 12 x 12 covariance there. Between frames: constant
  velocity, damped (a hand stops as readily as it starts), with white-acceleration
  process noise.
* Cost per frame, minimised over the pose (Gauss-Newton from the prediction, with the
  prediction's covariance as the prior), each term in mm over the marker noise:
  - **finger planes**: each of the four fingers moves in its (z_H, y_H) plane through
    its base (SPEC), so its tip, taken back to the start pose, has the base's x_H;
  - **solution spaces**: a finger's tip outside its Fig. 3.7 region (thesis units), the
    thumb's outside its shell [u, 3u], by more than ``bound_margin_mm``: the distance
    beyond;
  - **no MCP hyperextension**: the coupled pose that reaches a finger's tip must not bend
    its first joint backwards by more than ``mcp_tolerance_rad``: the tip's distance
    beyond the curve of poses that bend it back that far (:class:`handrecon.hand.palm_residuals.McpBound`);
  - **palm markers**: each measured palm marker against its start-pose position moved
    by the pose.
  Residuals are Huber-weighted (``huber_sigmas``) and a tip or marker off by more than
  ``outlier_mm`` is left out this frame (a mislabelled or mis-measured marker is not
  palm motion); a bound's pull also fades to nothing at ``bound_outlier_mm`` beyond it
  (Tukey), so one tip pushed out of its finger's reach cannot drag the palm. When every
  plane and marker is left out ``reacquire_frames`` frames in a row, the palm jumped
  (tracking lost and found elsewhere) and the pose starts again from them.
* **Held while nothing says it moved** (fingertips only): without a palm marker the pose
  is only partly determined, so before each update the residuals are taken at the last
  pose; while their normalised mean over the last ``hold_frames`` frames stays below
  ``hold_nis``, and no bound is broken beyond its margin, the pose is kept and the
  velocity set to zero. A hand that does not move stays exactly at the identity, however
  its fingers flex. With a palm marker every frame is an update.

What the fingertips alone cannot tell apart: the four finger planes are parallel, so any
motion of the palm within them (up and down the fingers, towards and away from the
cameras, and tilting about the knuckle line) moves every fingertip the way the four
fingers flexing together would. The planes fix the other three (sideways, turning about
the vertical and about the viewing axis); the in-plane three only follow where a finger's
solution space or the MCP bound forces them, so they lag or stay behind. One palm marker
fixes the translation and leaves the tilt about an axis through it along x_H; two fix all
but the roll about their line; three make the pose exact.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from handrecon import FINGERS
from handrecon.hand.model import HandModel
from handrecon.hand.palm_residuals import PARAMS, McpBound, buffer_rows, palm_residuals
from handrecon.hand.palm_pose import (START_AXES, PalmPose, _skew, palm_record_problem, rotation_from_vector,
                                      rotation_vector)

__all__ = ["PalmConfig", "PalmEstimator", "PalmPose", "START_AXES", "palm_record_problem",
           "rotation_from_vector", "rotation_vector"]

FOUR = FINGERS[1:]
_EX = np.array([1.0, 0.0, 0.0])
_AT_REST = np.zeros(3)


@dataclass(frozen=True)
class PalmConfig:
    """Tuning of :class:`PalmEstimator` (mm, s, rad). The defaults were chosen on kinematic
    takes (``handrecon.evaluate.palm``) and are what the README's figures use.

    tip_sigma_mm / marker_sigma_mm: 1-sigma noise of a measured fingertip / palm marker.
    accel_mm_s2 / ang_accel_rad_s2: process noise (white acceleration) of the moving palm.
    in_plane_factor: that noise's scale for the three motions the fingertips cannot see
    (see the module docstring); damping / damping_in_plane: velocity kept per 1/30 s, of
    the three motions the planes fix / of the in-plane three; bound_margin_mm:
    violations of a solution space up to this are noise; mcp_tolerance_rad: the most
    backwards bend of a first joint taken as real; huber_sigmas: residuals beyond this
    many sigma count linearly; outlier_mm: beyond this a tip or marker is left out;
    bound_outlier_mm: a bound's violation is weighted down to nothing at this (plus 3
    sigma of the pose: Tukey's biweight);
    hold_nis / hold_frames: the held test (fingertips only); reacquire_frames: frames in
    a row in which every plane and marker is beyond outlier_mm before the pose starts
    again from them (the palm jumped); iterations: Gauss-Newton steps; max_sigma_mm: cap
    of the reported uncertainty.
    """

    tip_sigma_mm: float = 1.0
    marker_sigma_mm: float = 1.0
    accel_mm_s2: float = 150.0
    ang_accel_rad_s2: float = 1.5
    in_plane_factor: float = 1.0
    damping: float = 0.97
    damping_in_plane: float = 0.8
    bound_margin_mm: float = 2.0
    mcp_tolerance_rad: float = 0.1
    huber_sigmas: float = 3.0
    outlier_mm: float = 15.0
    bound_outlier_mm: float = 6.0
    hold_nis: float = 2.0
    hold_frames: int = 4
    reacquire_frames: int = 3
    iterations: int = 1
    max_sigma_mm: float = 50.0
    dt_s: float = 1.0 / 30.0


class PalmEstimator:
    """Start-pose state and the current palm pose (see the module docstring).

    Per frame: :meth:`predict` (before the tracker labels the markers: where the palm will
    be), then :meth:`update` with the labelled tips (and palm markers). Until
    :meth:`start` has been called (the start pose is complete) ``initialised`` is False,
    ``pose`` is None and every query returns None.
    """

    def __init__(self, model: HandModel, config: PalmConfig | None = None) -> None:
        self.model = model
        self.config = config or PalmConfig()
        #: 3 u_f, the straight finger's reach from base to tip, mm.
        self.reach: dict[str, float] = {f: 3.0 * model.phalanx_mm[f] for f in FINGERS}
        self._mcp = McpBound(model.coupling)
        self._params = np.array([float(getattr(self.config, k)) for k in PARAMS])
        self._u = np.array([model.phalanx_mm[f] for f in FINGERS], float)
        self.reset()

    # ------------------------------------------------------------------ start pose
    def reset(self) -> None:
        """Forget the start pose (``initialised`` False until :meth:`start`)."""
        self._B0: dict[str, np.ndarray] | None = None
        self._M0: dict[str, np.ndarray] = {}
        self._marker_names: tuple[str, ...] = ()
        self.pose: PalmPose | None = None
        #: True when the last update kept the pose (fingertips only, nothing said it moved).
        self.held = True
        self._nis: deque[float] = deque(maxlen=max(1, self.config.hold_frames))
        self._lost = 0
        self._markers_used = 0  # palm markers in the last update
        self._model_cache: dict = {}
        self._sigma = self._sigma_bound = 0.0  # the bases' uncertainty bound, mm (bounds' gate)

    @property
    def initialised(self) -> bool:
        return self._B0 is not None

    def start(self, bases: Mapping[str, np.ndarray], palm_markers: Mapping[str, np.ndarray] | None = None) -> None:
        """Begin at the start pose: bases (3,) mm camera frame for all five fingers, and
        the start-pose positions (3,) mm of the palm markers that were seen there."""
        self.reset()
        self._B0 = {f: np.asarray(bases[f], float).reshape(3).copy() for f in FINGERS}
        self._M0 = {n: np.asarray(p, float).reshape(3).copy() for n, p in (palm_markers or {}).items()}
        self._c0 = np.mean([self._B0[f] for f in FINGERS], axis=0)
        self._B0rel = {f: tuple((b - self._c0).tolist()) for f, b in self._B0.items()}
        self._M0f = {n: tuple((p - self._c0).tolist()) for n, p in self._M0.items()}
        self._B0rel_a = np.array([self._B0rel[f] for f in FINGERS], float)
        self._M0f_a = np.array(list(self._M0f.values()), float).reshape(-1, 3)
        self._marker_names = tuple(self._M0f)
        self._res_buf = np.empty((buffer_rows(len(self._M0f)), 9))
        self._levers0 = np.array([self._B0[f] - self._c0 for f in FINGERS])
        self._lever_max = float(np.linalg.norm(self._levers0, axis=1).max())
        self._R = np.eye(3)
        self._c = self._c0.copy()
        self._w = np.zeros(3)
        self._v = np.zeros(3)
        # The start pose defines the frame: its own pose is certain.
        self._P = np.diag([1e-8] * 3 + [1e-4] * 3 + [1e-8] * 3 + [1e-4] * 3)
        self.pose = self._make_pose(self._R, self._c, self._P)

    @property
    def start_markers(self) -> dict[str, np.ndarray]:
        """Palm marker name -> (3,) mm, its start-pose position (camera frame)."""
        return {n: p.copy() for n, p in self._M0.items()}

    # ------------------------------------------------------------------ queries
    def bases(self, pose: PalmPose | None = None) -> dict[str, np.ndarray] | None:
        """Finger base (3,) mm camera frame under ``pose`` (default: the current one)."""
        pose = pose or self.pose
        if pose is None or self._B0 is None:
            return None
        return {f: pose.apply(b) for f, b in self._B0.items()}

    def planes(self, pose: PalmPose | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
        """For index..little: (point (3,) mm, unit normal (3,)) of the finger's plane, in the
        camera frame: the plane through its base spanned by y_H and z_H (normal x_H)."""
        pose = pose or self.pose
        b = self.bases(pose)
        if b is None:
            return None
        n = pose.R @ _EX
        return {f: (b[f], n.copy()) for f in FOUR}

    def axes(self, pose: PalmPose | None = None) -> np.ndarray | None:
        """(3, 3): columns x_H, y_H, z_H of the moved hand frame in the camera frame."""
        pose = pose or self.pose
        if pose is None or self._B0 is None:
            return None
        return pose.R @ START_AXES

    def palm_markers(self, pose: PalmPose | None = None) -> dict[str, np.ndarray] | None:
        """Where each palm marker seen at the start pose is under ``pose``, (3,) mm."""
        pose = pose or self.pose
        if pose is None or self._B0 is None:
            return None
        return {n: pose.apply(p) for n, p in self._M0.items()}

    def base_covariances(self, pose: PalmPose | None = None) -> dict[str, np.ndarray] | None:
        """Each finger base's position covariance (3, 3) mm^2 in the camera frame under
        ``pose`` (default: the current one; a :meth:`predict` pose carries the prediction's):
        how far, and along which directions, the base may be off. ``pose.sigma_mm`` is the
        square root of the largest trace."""
        pose = pose or self.pose
        if pose is None or self._B0 is None or pose.cov is None:
            return None
        P = pose.cov
        out = {}
        for f, p in zip(FINGERS, self._levers0):
            G = np.hstack((-_skew(p), np.eye(3)))  # d = dc - [p]x w, in the palm's axes
            out[f] = pose.R @ (G @ P @ G.T) @ pose.R.T
        return out

    def predict(self, dt: float | None = None) -> PalmPose | None:
        """The pose expected ``dt`` seconds (default one frame) after the last update,
        with its uncertainty; the state is not changed."""
        if self._B0 is None:
            return None
        R, c, _, _, P = self._propagate(self._dt(dt))
        return self._make_pose(R, c, P)

    # ------------------------------------------------------------------ update
    def update(self, tips: Mapping[str, np.ndarray | None],
               palm_markers: Mapping[str, np.ndarray | None] | None = None,
               dt: float | None = None) -> PalmPose | None:
        """One frame: tips (3,) mm camera frame per finger (None when not measured), palm
        markers likewise; returns the new pose (None before :meth:`start`)."""
        if self._B0 is None:
            return None
        return self.update_points(*self._measurements(tips, palm_markers or {}), dt)

    @property
    def marker_names(self) -> tuple[str, ...]:
        """The palm markers seen at the start pose, in :meth:`update_points`' order."""
        return self._marker_names

    def update_points(self, tips: np.ndarray, marks: np.ndarray, n_marks: int,
                      dt: float | None = None) -> PalmPose | None:
        """:meth:`update` on arrays: tips (5, 3) mm in FINGERS order and palm markers (M, 3)
        mm in :attr:`marker_names` order, a row that was not measured not finite; n_marks:
        how many markers were measured."""
        if self._B0 is None:
            return None
        cfg = self.config
        meas = (tips, marks, n_marks)
        self._sigma = self._sigma_bound
        if not meas[2]:
            # Fingertips only: keep the pose while the tips agree with it within noise.
            _, n_used, n_rej, nis, bound = self._residuals(self._R, self._c, meas)
            self._lost = self._lost + 1 if (n_used == 0 and n_rej > 0) else 0
            if nis == nis:  # NaN: no plane was used
                self._nis.append(nis)
            if (self._lost < cfg.reacquire_frames and not bound
                    and (not self._nis or sum(self._nis) / len(self._nis) < cfg.hold_nis)):
                self.held = True
                self._markers_used = 0
                self._w = self._v = _AT_REST  # never changed in place: only replaced
                return self.pose
        else:
            self._nis.clear()
        self.held = False
        R0, c0, w0, v0, P = self._propagate(self._dt(dt))
        iterations = max(1, cfg.iterations)
        first = self._residual_rows(R0, c0, meas)
        if meas[2]:
            n_used, n_rej = first[3], first[4]
            self._lost = self._lost + 1 if (n_used == 0 and n_rej > 0) else 0
        reacquire = self._lost >= cfg.reacquire_frames
        if reacquire:
            # Everything measured disagreed with the pose beyond outlier_mm, frames in a
            # row: not a mislabel but a palm that jumped (tracking lost and found again).
            # Start again from the last pose, at rest, unsure of it, every measurement used.
            w0, v0 = np.zeros(3), np.zeros(3)
            P = P + np.diag([0.35 ** 2] * 3 + [40.0 ** 2] * 3 + [0.0] * 6)
            iterations = 8
            self._lost = 0
        lam = np.linalg.inv(P)
        x = np.zeros(12)
        Hinv = P
        R, c = R0, c0
        for it in range(iterations):
            r, rows, w = (first if it == 0 and not reacquire
                          else self._residual_rows(R, c, meas, gate=not reacquire))[:3]
            H = lam.copy()
            g = lam @ x
            if len(r):
                J = rows
                JW = J.T * w
                H[:6, :6] += JW @ J
                g[:6] += JW @ r
            Hinv = np.linalg.inv(H)
            step = Hinv @ g
            x = x - step
            # The error state is in the palm's own axes: R = R0 Exp(w), c = c0 + R0 dc.
            R = R0 @ rotation_from_vector(x[:3])
            c = c0 + R0 @ x[3:6]
            if float(np.abs(step[:6]).max()) < 1e-5:
                break
        self._markers_used = meas[2]
        self._R, self._c = R, c
        self._w = w0 + x[6:9]
        self._v = v0 + x[9:12]
        self._P = 0.5 * (Hinv + Hinv.T)
        self.pose = self._make_pose(self._R, self._c, self._P)
        return self.pose

    # ------------------------------------------------------------------ internals
    def _dt(self, dt: float | None) -> float:
        if dt is None or not (dt > 0.0) or not math.isfinite(dt):
            return self.config.dt_s
        return min(float(dt), 0.5)  # a long gap is not a long prediction

    def _propagate(self, dt: float):
        """(R, pivot, angular and linear velocity, 12 x 12 covariance) ``dt`` s on. The
        velocities and the covariance are in the palm's own axes (R's columns), where the
        motion model is the same every frame."""
        R = self._R @ rotation_from_vector(self._w * dt)
        c = self._c + self._R @ (self._v * dt)
        F, Q = self._motion_model(dt, self._markers_used)
        P = F @ self._P @ F.T + Q
        return R, c, F[6:9, 6:9] @ self._w, F[9:12, 9:12] @ self._v, P

    def _motion_model(self, dt: float, markers: int) -> tuple[np.ndarray, np.ndarray]:
        """(F, Q) 12 x 12 in the palm's own axes for a step of ``dt`` s: constant velocity,
        damped, white acceleration; cached (dt and the number of palm markers repeat)."""
        key = (round(dt, 6), min(markers, 2))
        hit = self._model_cache.get(key)
        if hit is not None:
            return hit
        cfg = self.config
        # Axes: rotation about x (the in-plane tilt), y, z; translation along x, y, z (the
        # last two in plane). What the fingertips cannot see stops soon; a palm marker sees
        # the in-plane translation, two the tilt too.
        k = dt * 30.0
        rho_o, rho_i = cfg.damping ** k, cfg.damping_in_plane ** k
        tilt = rho_o if markers >= 2 else rho_i
        shift = rho_o if markers >= 1 else rho_i
        F = np.eye(12)
        F[0:6, 6:12] = np.eye(6) * dt
        F[6:12, 6:12] = np.diag([tilt, rho_o, rho_o, rho_o, shift, shift])
        ip = cfg.in_plane_factor
        qa, ql = cfg.ang_accel_rad_s2 ** 2, cfg.accel_mm_s2 ** 2
        q = np.array([ip * ip * qa, qa, qa, ql, ip * ip * ql, ip * ip * ql])
        Q = np.zeros((12, 12))
        i = np.arange(6)
        Q[i, i] = q * dt ** 3 / 3.0
        Q[i, i + 6] = Q[i + 6, i] = q * dt ** 2 / 2.0
        Q[i + 6, i + 6] = q * dt
        if len(self._model_cache) > 64:
            self._model_cache.clear()
        self._model_cache[key] = (F, Q)
        return F, Q

    def _measurements(self, tips, markers) -> tuple[np.ndarray, np.ndarray, int]:
        """(tips (5, 3) mm in FINGERS order, palm markers (M, 3) mm in the start markers'
        order, how many of those were measured); a missing or non-finite point is a NaN row."""
        pts = [_point(tips.get(f)) or _NAN3 for f in FINGERS]
        mk = [_point(markers.get(n)) or _NAN3 for n in self._M0f]
        return (np.array(pts), np.array(mk).reshape(-1, 3),
                sum(1 for p in mk if p is not _NAN3))

    def _residual_rows(self, R: np.ndarray, c: np.ndarray, meas, gate: bool = True):
        """:meth:`_residuals` as fresh arrays: (residuals (n,) mm, Jacobian rows (n, 6),
        weights (n,) 1/mm^2, used, rejected)."""
        n, used, rej, _, _ = self._residuals(R, c, meas, gate)
        out = self._res_buf[:n]
        return (np.array(out[:, 0]), np.array(out[:, 1:7]), np.array(out[:, 7]), used, rej)

    def _residuals(self, R: np.ndarray, c: np.ndarray, meas, gate: bool = True):
        """At the pose (R, pivot c), into ``self._res_buf``: residuals (mm), their Jacobian
        rows over the error state in the palm's own axes (rotation vector, pivot shift),
        weights (1/mm^2, robust), kinds (0: a plane or a marker coordinate, 1: a bound).
        Returns (how many, how many planes and markers were used / left out beyond
        ``outlier_mm`` (``gate`` False: none is), the held test's statistics: the planes'
        and markers' mean (Huber-clipped) squared residual over sigma^2 (NaN without
        any), and whether a bound is broken beyond its margin (a hand that has not moved
        breaks none: its tips are where its fingers can reach)). See
        :func:`handrecon.hand.palm_residuals.palm_residuals`.

        A measured point is taken back to the start pose, L = R^T (X - c) + c0; with
        R -> R Exp(w) and c -> c + R dc, L moves by d x w - dc (d = L - c0), so a residual
        with gradient g in L has the row (g x d, -g)."""
        cfg = self.config
        far = cfg.outlier_mm if gate else math.inf
        # A bound violated by more than one frame's plausible motion (plus the pose's own
        # uncertainty) is one marker's error, not the palm's: it would drag the in-plane
        # motion, which nothing else holds (Tukey's biweight on far_b).
        far_b = cfg.bound_outlier_mm + 3.0 * self._sigma if gate else math.inf
        return palm_residuals(meas[0], meas[1], R, c, self._B0rel_a, self._M0f_a, self._u,
                              self._mcp.D, self._mcp.psi, self._params, float(far), float(far_b), self._res_buf)

    def _make_pose(self, R: np.ndarray, c: np.ndarray, P: np.ndarray) -> PalmPose:
        # An upper bound of the bases' uncertainty, cheap, for the bounds' gate:
        # sqrt(tr Pcc) + |lever| sqrt(tr Pww) (Cauchy-Schwarz on the cross term).
        self._sigma_bound = (math.sqrt(max(0.0, P[3, 3] + P[4, 4] + P[5, 5]))
                             + self._lever_max * math.sqrt(max(0.0, P[0, 0] + P[1, 1] + P[2, 2])))
        # The covariance is in the palm's own axes, where the bases' levers are the start's.
        return PalmPose(R, c - R @ self._c0, P[:6, :6], self._levers0, self.config.max_sigma_mm)


_NAN3 = (math.nan, math.nan, math.nan)


def _point(p) -> tuple[float, float, float] | None:
    if p is None:
        return None
    try:
        if type(p) is np.ndarray:
            if p.dtype == np.float64 and p.shape == (3,):
                x, y, z = p.tolist()  # the tracker's own points: floats already
                return (x, y, z) if (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) else None
            p = p.tolist()
        x, y, z = (float(v) for v in p)
    except (TypeError, ValueError):
        return None
    return (x, y, z) if (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) else None

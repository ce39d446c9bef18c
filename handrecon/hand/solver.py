"""The whole hand per frame: start-pose initialisation, the palm's pose, five IK solves (step 7).

:class:`HandSolver` takes fingertip marker positions in the LEFT CAMERA frame (mm), and
optionally palm marker positions, and returns every finger's joints (base, P1, P2, tip)
in the same frame. Until it has seen ``start_frames`` frames with all five markers it
only collects (SPEC start pose: B_f = mean tip - 3 u_f dir_f). After that the palm may
move: :class:`handrecon.hand.palm.PalmEstimator` (``solver.palm``) follows its rigid
motion from the measured tips (and palm markers), and each finger is solved in the moved
hand frame: the tip is taken back to the start pose, solved there against the start
bases, and its joints moved with the palm. ``palm="fixed"`` keeps the thesis's fixed hand.

After initialisation a finger whose tip is missing (None or non-finite) this frame gets
``joints[f] = None`` and ``flags[f] = "not tracked"``: the tracker already carries a
predicted position when it has one, so a None here means there is nothing to pose.

:func:`pose_hand` is the forward direction, used by the synthetic rig: a palm placement
and per-finger angles give all joints, with the start pose exactly as the solver assumes.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Collection, Mapping

import numpy as np

from handrecon import FINGERS
from handrecon.core.numeric import median_point
from handrecon.core.jit import kernel
from handrecon.hand.finger_ik import (_finger_joints, _flag_text, _solve_plane, coupled_angles, finger_fk,
                                      in_solution_space, solve_finger, solve_finger_floats)
from handrecon.hand.model import HandModel, base_layout, camera_to_hand, default_hand_model, hand_to_camera
from handrecon.hand.palm import PalmConfig, PalmEstimator, PalmPose
from handrecon.hand.palm_residuals import warm_up as warm_up_palm
from handrecon.hand.thumb_ik import (AT_BASE_FLAG, _thumb_joints, solve_thumb, solve_thumb_floats, thumb_fk,
                                     thumb_params_from_direction)


# A start-pose frame counts only while every fingertip stays this close to the median of
# the last start_frames frames: marker noise at 45 cm is 1-2 mm, a bending finger moves more.
START_STILL_MM = 8.0


@dataclass
class HandPose:
    """One frame's articulation.

    initialised: the bases are known. status: "collecting start pose k/N ..." or "ready".
    joints: finger -> (4, 3) mm in the left camera frame (base, P1, P2, tip), or None.
    clamped: the target was moved onto the solution space's boundary.
    iterations: evaluated poses of the finger search (0 for the thumb, solved directly).
    flags: "" or a one-line reason ("not tracked", degenerate input, no root, ...).
    palm: the palm's pose this frame (identity with ``palm="fixed"``), None before
    initialisation.
    """

    initialised: bool
    status: str
    joints: dict[str, np.ndarray | None] = field(default_factory=dict)
    clamped: dict[str, bool] = field(default_factory=dict)
    iterations: dict[str, int] = field(default_factory=dict)
    flags: dict[str, str] = field(default_factory=dict)
    palm: PalmPose | None = None


def _as_point(p) -> np.ndarray | None:
    if p is None:
        return None
    if type(p) is np.ndarray and p.shape == (3,) and p.dtype == np.float64:
        # The tracker's own (3,) points, every frame: checked on Python floats, which is
        # several times cheaper than np.asarray + np.isfinite on a 3-vector.
        x, y, z = p.tolist()
        return p if (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)) else None
    try:
        a = np.asarray(p, dtype=float).reshape(3)
    except (TypeError, ValueError):
        return None
    return a if np.isfinite(a).all() else None


PALM_MODES = ("track", "fixed")


class HandSolver:
    """Stateful per-frame hand articulation.

    model: the validated hand model. method: "root" (default) or "thesis" for the four
    fingers. palm: "track" (default: the palm's pose is estimated every frame) or "fixed"
    (the thesis: the hand stays where the start pose put it). palm_config: the palm
    estimator's tuning. ``bases`` (finger -> (3,) mm in H, the start pose's) is set once
    initialised; ``palm`` is the :class:`PalmEstimator` the tracker reads too.
    """

    def __init__(self, model: HandModel, method: str = "root", palm: str = "track",
                 palm_config: PalmConfig | None = None) -> None:
        if palm not in PALM_MODES:
            raise ValueError(f"palm must be one of {PALM_MODES}, got {palm!r}")
        self.model = model
        self.method = method
        self.palm_mode = palm
        self.palm = PalmEstimator(model, palm_config)
        self.bases: dict[str, np.ndarray] | None = None
        # Start-pose frames: (tips, palm markers) per frame.
        self._window: deque[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = \
            deque(maxlen=max(1, model.start_frames))
        self._last_t: float | None = None
        self._masks: dict[tuple[bool, ...], np.ndarray] = {}  # which fingers are seen, as _solve_fingers takes it
        self._start_checked: tuple[PalmPose | None, bool] = (None, False)
        self._bases_h: tuple[dict | None, np.ndarray] = (None, np.zeros((5, 3)))  # self.bases as (5, 3) mm
        self._u = np.array([model.phalanx_mm[f] for f in FINGERS], dtype=float)
        self._args: tuple = (None, ())  # (model, the kernel's scalars from it)
        self._info = np.zeros((5, 6))  # _solve_fingers' per-finger report, reused
        warm_up()

    @property
    def initialised(self) -> bool:
        return self.bases is not None

    def bases_camera(self) -> dict[str, np.ndarray] | None:
        """Finger bases (3,) mm in the left camera frame where the palm is now, or None
        before initialisation."""
        if self.bases is None:
            return None
        moved = self.palm.bases()
        return moved if moved is not None else {f: hand_to_camera(b) for f, b in self.bases.items()}

    def reset(self) -> None:
        """Forget the start pose; the next frames collect it again."""
        self.bases = None
        self._window.clear()
        self.palm.reset()
        self._last_t = None

    def initialise_from_tips(self, mean_tips_cam: Mapping[str, np.ndarray],
                             palm_markers_cam: Mapping[str, np.ndarray] | None = None) -> None:
        """Set the bases from start-pose tips (3,) mm camera frame: B = tip - 3 u dir; the
        palm starts at the identity, with the palm markers' start positions (3,) mm."""
        bases = {}
        for f in FINGERS:
            tip_h = camera_to_hand(np.asarray(mean_tips_cam[f], dtype=float))
            bases[f] = tip_h - 3.0 * self.model.phalanx_mm[f] * self.model.start_direction(f)
        self.bases = bases
        self.palm.start({f: hand_to_camera(b) for f, b in bases.items()}, palm_markers_cam)

    def update(self, tips: Mapping[str, np.ndarray | None],
               palm_markers: Mapping[str, np.ndarray | None] | None = None,
               t: float | None = None, measured: Collection[str] | None = None) -> HandPose:
        """Pose the hand for one frame.

        tips: finger -> (3,) mm camera frame or None. palm_markers: name (hand.yaml's
        ``palm_markers``) -> (3,) mm or None. t: the frame's time in seconds (the palm's
        motion model; default: frames 1/30 s apart). measured: the fingers whose tips were
        measured this frame (default: all given); the others (predicted positions) are
        posed but do not move the palm.
        """
        # One pass over the fingers: each tip checked (the tracker's own (3,) float64
        # points on Python floats, several times cheaper than np.isfinite on a 3-vector),
        # and the (5, 3) rows the palm and the fingers' kernels take (NaN where missing;
        # ``used``: also NaN where the tip was predicted, not measured).
        pts: dict[str, np.ndarray | None] = {}
        flat: list[float] = []
        used_flat: list[float] | None = None
        key = []
        for i, f in enumerate(FINGERS):
            p = tips.get(f)
            if type(p) is np.ndarray and p.shape == (3,) and p.dtype == np.float64:
                xyz = p.tolist()
                x, y, z = xyz
                # x - x is 0.0 exactly for a finite x, NaN for inf or NaN.
                if (x - x) + (y - y) + (z - z) != 0.0:
                    p = xyz = None
            else:
                p = _as_point(p)
                xyz = p.tolist() if p is not None else None
            pts[f] = p
            key.append(p is not None)
            flat.extend(xyz or _NAN3)
            if measured is not None and p is not None and f not in measured and used_flat is None:
                used_flat = flat[:-3] + list(_NAN3)
            elif used_flat is not None:
                used_flat.extend(xyz if (xyz is not None and f in measured) else _NAN3)
        names = self.model.palm_markers
        if names:
            pm = palm_markers or {}
            marks = {n: _as_point(pm.get(n)) for n in names}
        else:
            marks = {}
        dt = None
        if t is not None and self._last_t is not None:
            dt = float(t) - self._last_t
        if t is not None:
            self._last_t = float(t)
        n_need = self.model.start_frames
        started = self.bases is None  # this frame completes the start pose: the palm is at it
        if started:
            if all(key):
                self._window.append((pts, marks))
            still = self._still_frames() if len(self._window) == n_need else None
            if still is None:
                missing = [f for f in FINGERS if pts[f] is None]
                extra = f", waiting for {', '.join(missing)}" if missing else ""
                if len(self._window) == n_need:
                    extra += ", hold the hand still"
                return HandPose(False, f"collecting start pose {len(self._window)}/{n_need}{extra}",
                                joints={f: None for f in FINGERS},
                                clamped={f: False for f in FINGERS},
                                iterations={f: 0 for f in FINGERS},
                                flags={f: "not initialised" for f in FINGERS})
            self.initialise_from_tips({f: np.mean([w[f] for w, _ in still], axis=0) for f in FINGERS},
                                      _start_markers([mk for _, mk in still]))
        tips5 = np.array(flat).reshape(5, 3)
        if self.palm_mode == "track" and not started:
            used = tips5 if used_flat is None else np.array(used_flat).reshape(5, 3)
            names = self.palm.marker_names
            if names:
                mk = [marks.get(n) for n in names]
                palm = self.palm.update_points(used, np.array([p if p is not None else _NAN3 for p in mk]),
                                               sum(1 for p in mk if p is not None), dt)
            else:
                palm = self.palm.update_points(used, _NO_MARKS, 0, dt)
        else:
            palm = self.palm.pose
        return self._solve(pts, tips5, palm, tuple(key))

    def _still_frames(self) -> list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] | None:
        """The window's frames that hold the start pose, or None if too few do.

        A frame holds it when every fingertip lies within START_STILL_MM of the window's
        median; one frame in five may be an outlier (a marker briefly mis-measured), more
        means the hand is moving and the window slides on.
        """
        med = {f: median_point([w[f] for w, _ in self._window]) for f in FINGERS}
        still = [(w, mk) for w, mk in self._window
                 if all(np.linalg.norm(w[f] - med[f]) <= START_STILL_MM for f in FINGERS)]
        allowed = len(self._window) // 5
        return still if len(still) >= len(self._window) - allowed else None

    def _solve(self, pts: dict[str, np.ndarray | None], tips5: np.ndarray, palm: PalmPose | None,
               key: tuple[bool, ...]) -> HandPose:
        """All fingers' joints for the tips ``pts`` (finger -> (3,) mm camera frame or None;
        tips5: the same as (5, 3), NaN rows for None; key: which are not None, FINGERS
        order) under the palm's pose."""
        # The live loop's hot path: the seen tips go to the start pose in one call (none
        # when the palm has not moved), all five fingers are solved in one compiled call,
        # and their joints come back to the palm in one more.
        assert self.bases is not None
        any_seen = any(key)
        method = _METHOD_CODES.get(self.method)
        if any_seen and method is None:
            return self._solve_each(pts, palm, [f for f, p in pts.items() if p is not None])
        mask = self._masks.get(key)
        if mask is None:
            mask = self._masks[key] = np.array(key)
        moved = any_seen and palm is not None and self.palm_mode == "track" and not self._is_start(palm)
        if moved:
            tips5 = np.full((5, 3), math.nan)
            tips5[mask] = palm.to_start(np.array([p for p in pts.values() if p is not None]))
        if self._bases_h[0] is not self.bases:
            self._bases_h = (self.bases, np.array([self.bases[f] for f in FINGERS], dtype=float).reshape(5, 3))
        m = self.model
        if self._args[0] is not m:
            c0, c1, c2 = m.coupling
            self._args = (m, (float(c0), float(c1), float(c2), float(m.dift), max(1, int(m.max_iterations))))
        c0, c1, c2, dift, max_iter = self._args[1]
        joints = np.empty((5, 4, 3))  # fresh each frame: the pose's joints are views of it
        info = self._info  # only the seen fingers' rows are written, and read
        if any_seen:
            _solve_fingers(tips5, mask, self._bases_h[1], self._u, c0, c1, c2, dift, max_iter,
                           method, joints, info)
        # moved: the seen fingers' (4, 3) joints back at the palm, in FINGERS order.
        rows = iter(palm.apply(joints[mask])) if moved else None
        clamped, iterations, flags, out = {}, {}, {}, {}
        for i, f, seen, (cl, iters, code, finite, tA, tB) in zip(range(5), FINGERS, key, info.tolist()):
            if not seen:
                clamped[f], iterations[f], flags[f], out[f] = False, 0, "not tracked", None
                continue
            clamped[f], iterations[f] = cl != 0.0, int(iters)
            if not code:
                flags[f] = ""
            elif f == "thumb":
                flags[f] = AT_BASE_FLAG
            else:
                flags[f] = _flag_text(int(code), tA, tB, c0, c1, c2, max_iter)
            j = next(rows) if moved else joints[i]
            out[f] = j if finite else None
        return HandPose(True, "ready", out, clamped, iterations, flags, palm)

    def _is_start(self, palm: PalmPose) -> bool:
        """Whether ``palm`` is the start pose itself (R = I, t = 0 exactly): moving to and from
        it changes no bit, so it is skipped (a held palm keeps it frame after frame)."""
        if palm is not self._start_checked[0]:
            self._start_checked = (palm, bool((palm.R == np.eye(3)).all() and not palm.t.any()))
        return self._start_checked[1]

    def _solve_each(self, pts: dict[str, np.ndarray | None], palm: PalmPose | None,
                    seen: list[str]) -> HandPose:
        """:meth:`_solve` one finger at a time, through the public solvers (which flag an
        unknown method)."""
        m = self.model
        pose = HandPose(True, "ready", joints=dict.fromkeys(FINGERS), clamped=dict.fromkeys(FINGERS, False),
                        iterations=dict.fromkeys(FINGERS, 0), flags=dict.fromkeys(FINGERS, "not tracked"),
                        palm=palm)
        moved = palm is not None and self.palm_mode == "track"
        tips = np.array([pts[f] for f in seen])
        if moved:
            tips = palm.to_start(tips)
        flat: list[float] = []  # 12 per seen finger: x, y, z of base, P1, P2, tip in H
        for f, t_h in zip(seen, camera_to_hand(tips).tolist()):
            if f == "thumb":
                joints, clamped, flag, _ = solve_thumb_floats(t_h, self.bases[f], m.phalanx_mm[f])
                iters = 0
            else:
                joints, p = solve_finger_floats(t_h, self.bases[f], m.phalanx_mm[f], m.coupling,
                                                m.dift, m.max_iterations, method=self.method)
                clamped, iters, flag = p.clamped, p.iterations, p.flag
            pose.clamped[f] = clamped
            pose.iterations[f] = iters
            pose.flags[f] = flag
            flat.extend(joints)
        joints_h = np.array(flat).reshape(len(seen), 4, 3)
        finite = np.isfinite(joints_h).all(axis=(1, 2)).tolist()
        joints_cam = hand_to_camera(joints_h)
        if moved:
            joints_cam = palm.apply(joints_cam)
        for i, f in enumerate(seen):
            if finite[i]:
                pose.joints[f] = joints_cam[i]
        return pose


_METHOD_CODES = {"root": 0, "thesis": 1}


@kernel
def _solve_fingers(tips, seen, bases, u, c0, c1, c2, dift, max_iter, method, joints, info) -> None:
    """All fingers of a frame. tips: (5, 3) mm in the left camera frame at the start pose,
    FINGERS order; seen: (5,) bool, the fingers to solve; bases: (5, 3) mm in H; u: (5,)
    mm. Out, for the seen fingers: joints (5, 4, 3) mm in the left camera frame; info (5, 6):
    clamped, iterations, flag code (finger_ik's; the thumb's 1: target at its base), all
    joints finite, and the in-plane target used (a, b) thesis units."""
    flat = np.empty((5, 12))
    no_trace = np.empty((0, 4))
    p1 = seen[0] != seen[0]  # False, as a value: a literal would compile _solve_plane once more
    for i in range(5):
        if not seen[i]:
            continue
        # camera -> H is x, -y, -z (the rotation diag(1, -1, -1)), and back.
        tx, ty, tz = tips[i, 0], -tips[i, 1], -tips[i, 2]
        bx, by, bz = bases[i, 0], bases[i, 1], bases[i, 2]
        if i == 0:
            clamped, at_base = _thumb_joints(flat, i, tx, ty, tz, bx, by, bz, u[i])
            info[i, 0], info[i, 1], info[i, 2] = clamped, 0, at_base
        else:
            p = _solve_plane((tz - bz) / u[i], (ty - by) / u[i], c0, c1, c2, dift, max_iter, method,
                             p1, no_trace)
            _finger_joints(flat, i, bx, by, bz, u[i], p)
            info[i, 0], info[i, 1], info[i, 2], info[i, 4], info[i, 5] = p[6], p[5], p[9], p[3], p[4]
        finite = True
        for j in range(4):
            x, y, z = flat[i, 3 * j], flat[i, 3 * j + 1], flat[i, 3 * j + 2]
            finite = finite and math.isfinite(x) and math.isfinite(y) and math.isfinite(z)
            joints[i, j, 0], joints[i, j, 1], joints[i, j, 2] = x, -y, -z
        info[i, 3] = finite


def warm_up() -> None:
    """Compile, or load from numba's cache, the hand's kernels (a live run should not
    compile during its first frames)."""
    global _warm
    if _warm:
        return
    tips = np.array([[40.0, -60.0, -400.0], [30.0, -100.0, -420.0]] + [[0.0, 0.0, 0.0]] * 3)
    bases = np.array([[35.0, -15.0, 400.0], [30.0, 42.0, 400.0]] + [[0.0, 45.0, 400.0]] * 3)
    for method in _METHOD_CODES.values():
        _solve_fingers(tips, np.array([True, True, False, False, False]), bases, np.full(5, 25.0),
                       0.23, 1.73, 1.5, 0.5, 24, method, np.empty((5, 4, 3)), np.zeros((5, 6)))
    solve_finger_floats((0.0, 60.0, 10.0), (0.0, 0.0, 0.0), 25.0)
    solve_thumb_floats((10.0, 40.0, 5.0), (0.0, 0.0, 0.0), 25.0)
    warm_up_palm()
    _warm = True


_warm = False


_NAN3 = (math.nan, math.nan, math.nan)
_NO_MARKS = np.empty((0, 3))


def _start_markers(frames: list[dict[str, np.ndarray | None]]) -> dict[str, np.ndarray]:
    """Each palm marker's start-pose position: its mean over the start frames, when it was
    measured in at least half of them (else it is not used: its place is unknown)."""
    out = {}
    for n in (frames[0] if frames else {}):
        seen = [mk[n] for mk in frames if mk.get(n) is not None]
        if 2 * len(seen) >= len(frames):
            out[n] = np.mean(seen, axis=0)
    return out


# ----------------------------------------------------------------------------- forward: synthetic hands

def pose_hand(model: HandModel, palm_center_cam: np.ndarray,
              finger_angles: Mapping[str, tuple[float, float, float]] | None = None,
              thumb_params: tuple[float, float, float] | None = None) -> dict[str, np.ndarray]:
    """All joints of a right hand seen palm-on, (4, 3) mm in the left camera frame per finger.

    palm_center_cam: (3,) mm, the palm centre (bases laid out by hand_model.base_layout).
    finger_angles: finger -> (theta1, beta, alpha) rad for index..little; missing = straight.
    thumb_params: (azimuth, elevation, reach mm) as in thumb_ik.thumb_fk; None = the start
    pose (straight, reach 3u along thumb_direction).
    With no angles this is exactly the start pose HandSolver assumes.
    """
    angles = finger_angles or {}
    bases = base_layout(camera_to_hand(np.asarray(palm_center_cam, dtype=float)))
    out: dict[str, np.ndarray] = {}
    for f in FINGERS:
        u = model.phalanx_mm[f]
        if f == "thumb":
            params = thumb_params or thumb_params_from_direction(model.thumb_direction, 3.0 * u)
            j = thumb_fk(bases[f], u, *params)
        else:
            t1, be, al = angles.get(f, (0.0, 0.0, 0.0))
            j = finger_fk(bases[f], u, t1, be, al)
        out[f] = hand_to_camera(j)
    return out


def synthetic_start_tips(model: HandModel, palm_center_cam: np.ndarray) -> dict[str, np.ndarray]:
    """Fingertip positions (3,) mm camera frame of the start pose at ``palm_center_cam``."""
    return {f: j[3].copy() for f, j in pose_hand(model, palm_center_cam).items()}


def random_finger_angles(rng: np.random.Generator, coupling=(0.23, 1.73, 1.5)) -> tuple[float, float, float]:
    """A plausible (theta1, beta, alpha) obeying the coupling: MCP -0.3..1.4, PIP 0..1.5 rad,
    with the tip inside the solution space (so the IK sees it unclamped)."""
    while True:
        t1, be, al = coupled_angles(float(rng.uniform(-0.3, 1.4)), float(rng.uniform(0.0, 1.5)), coupling)
        tip = finger_fk(np.zeros(3), 1.0, t1, be, al)[3]
        if in_solution_space(tip[2], tip[1]):
            return t1, be, al


# ----------------------------------------------------------------------------- benchmark

def bench_ik(n: int = 2000, seed: int = 0, model: HandModel | None = None) -> dict[str, float]:
    """Time the IK of all five fingers per frame over ``n`` random frames, both methods.

    Targets are fingertips of random coupled poses plus 2 mm noise (so they are generic, not
    exact roots). Returns ms per frame (five solves) and the mean iterations per finger of
    each method, plus the ms per frame of the full HandSolver.update (frame conversions).
    """
    m = model or default_hand_model()
    rng = np.random.default_rng(seed)
    bases = base_layout()
    frames = []
    for _ in range(max(1, int(n))):
        fr = {}
        for f in FINGERS:
            u = m.phalanx_mm[f]
            if f == "thumb":
                az, el = rng.uniform(0.3, 2.0), rng.uniform(-0.2, 1.3)
                fr[f] = thumb_fk(bases[f], u, az, el, rng.uniform(1.1, 2.95) * u)[3]
            else:
                fr[f] = finger_fk(bases[f], u, *random_finger_angles(rng, m.coupling))[3]
            fr[f] = fr[f] + rng.normal(0.0, 2.0, 3)
        frames.append(fr)
    out: dict[str, float] = {"frames": float(len(frames))}
    for method in ("root", "thesis"):
        iters = 0
        t0 = time.perf_counter()
        for fr in frames:
            for f in FINGERS:
                if f == "thumb":
                    solve_thumb(fr[f], bases[f], m.phalanx_mm[f])
                else:
                    iters += solve_finger(fr[f], bases[f], m.phalanx_mm[f], m.coupling, m.dift,
                                          m.max_iterations, method=method).iterations
        dt = time.perf_counter() - t0
        out[f"{method}_ms_per_frame"] = 1000.0 * dt / len(frames)
        out[f"{method}_mean_iterations"] = iters / (4.0 * len(frames))
    solver = HandSolver(m)
    solver.bases = bases
    cam_frames = [{f: hand_to_camera(p) for f, p in fr.items()} for fr in frames]
    t0 = time.perf_counter()
    for fr in cam_frames:
        solver.update(fr)
    out["update_ms_per_frame"] = 1000.0 * (time.perf_counter() - t0) / len(frames)
    return out

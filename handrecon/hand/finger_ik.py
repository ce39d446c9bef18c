"""Index-to-little finger articulation: the coupled-angle inverse kinematics (thesis 3.1.4.1).

Geometry (SPEC "Hand model"). A finger has three phalanges of length u and moves in the
(z_H, y_H) plane through its base B, x held at B's x. The thesis draws this plane as its
own (x, y) (Figs 3.3-3.7, 4.9): its y is the finger's straight direction and its x the side
the finger curls to. Here the mapping is

    thesis x  <->  (z_H - z_B) / u      (curling towards the cameras, +z_H)
    thesis y  <->  (y_H - y_B) / u      (the straight finger, up in the image)

so in-plane coordinates ``(a, b) = ((z - z_B)/u, (y - y_B)/u)`` are "thesis units". Angles
are measured from +y_H towards +z_H: theta1 is the first phalanx's angle from y_H, beta the
flexion at P1 and alpha the flexion at P2 (each adds to the direction of the next
phalanx), so the finger points along theta1, theta1+beta, theta1+beta+alpha.

For a target T the poses with the tip on T form a one-parameter family in theta1: P1 is at
angle theta1 on the unit circle and the two remaining phalanges reach T in closed form,
taking the elbow that bends towards +z_H (alpha >= 0). The coupling asks
alpha / beta = q(d) = c0 + c1 d + c2 d^2 with d = |T - B| / (3u). We solve
g(theta1) = alpha - q beta = 0 (continuous, unlike the ratio, which has a pole where beta
crosses zero); any root has beta = alpha / q > 0.

* ``method="root"`` (default): for 1 < |T|/u < 3 the bracket is analytic. At the smallest
  theta1 that still reaches T the last two phalanges are straight (alpha = 0, beta > 0, so
  g < 0); with P1 on the line B-T, beta = -alpha/2 < 0 and g > 0. Closer targets bracket by
  a coarse 12-pose scan of theta1. Illinois regula falsi refines until
  |alpha/beta - q| <= dift (or max_iterations; the closest pose is kept). Targets nearer
  than one phalanx can lie where no pose meets the coupling (e.g. the folded finger's
  alpha/beta is 1 at the base while q(0) = 0.23): the closest pose is kept and flagged.
* ``method="thesis"``: the thesis's search. theta1 starts at half the angle of B-T from y;
  if alpha/beta < q theta1 grows by half, if it is larger theta1 is halved, until within
  DifT or ``max_iterations``, keeping the closest pose. (The thesis's prose, step x a/b,
  has this direction; its two pseudo-code lines compare the other way round, which would
  move away from the solution, so the prose is followed.)

Solution space (thesis Fig. 3.7, 3.1.4.1.3), thesis units, closed curve:
right side (a >= 0): y >= 0 the reach circle a^2 + b^2 = 3^2; y < 0 the ellipse with semi-axes
3 along a and 3/2 along b, a^2 + (2b)^2 = 3^2 (the thesis prints "(3/2)^2"; only semi-axes
3 and 3/2 join the neighbouring curves at (3, 0) and (0, -3/2), so that is the reading).
Left side (a < 0): y >= 1 the circle a^2 + (b-1)^2 = 2^2 (first phalanx straight, the other
two swept back); 0 <= y < 1 the line b = -2a - 3 from (-2, 1) to (-3/2, 0) (the thesis's
"y = 2x - 3" has lost the sign: with a < 0 only this line joins its neighbours);
y < 0 the circle a^2 + b^2 = (3/2)^2. A target outside is moved to the nearest point of this
boundary (the thesis's "projection"), and reported as clamped.

:func:`solve_finger` returns a :class:`FingerSolution`; :func:`solve_finger_floats` is the same
solver handing back plain floats. The solution space (:mod:`handrecon.hand.solution_space`,
its names re-exported here) and the search are compiled kernels (:mod:`handrecon.core.jit`):
:class:`handrecon.hand.solver.HandSolver` solves all five fingers of a frame in one call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from handrecon.core.jit import kernel
from handrecon.core.numeric import floats3
# The solution space lives in its own module; its three public names are this module's too.
from handrecon.hand.solution_space import (clamp_to_solution_space, in_solution_space,  # noqa: F401
                                           solution_space_boundary)

_PI = math.pi
_NAN = math.nan


@dataclass
class FingerSolution:
    """One finger's articulation.

    joints: (4, 3) mm in H: base, P1, P2, tip (NaN when the input was unusable).
    theta1, beta, alpha: radians (see module docstring).
    iterations: candidate poses evaluated by the search (for the root method this includes
        the 12-pose bracketing scan used for targets nearer than one phalanx;
        ``max_iterations`` caps the refinement / the thesis loop).
    clamped: the target lay outside the solution space and was moved onto its boundary.
    converged: |alpha/beta - q(d)| <= dift was reached.
    residual: |alpha/beta - q(d)| of the returned pose (0 for the straight finger).
    flag: "" normally; otherwise a one-line reason (degenerate input, no root, ...).
    target: (3,) mm in H, the target actually used (in the finger plane, after clamping).
    """

    joints: np.ndarray
    theta1: float
    beta: float
    alpha: float
    iterations: int
    clamped: bool
    converged: bool
    residual: float
    flag: str = ""
    target: np.ndarray | None = None

    @property
    def reason(self) -> str:
        return self.flag


class FingerPose(NamedTuple):
    """The solver's answer in plain floats, before it becomes joints (see FingerSolution).

    tip: (a, b) in thesis units, the in-plane target actually used (after clamping), or
    None when the input was unusable (then the angles and residual are NaN).
    """

    theta1: float
    beta: float
    alpha: float
    tip: tuple[float, float] | None
    iterations: int
    clamped: bool
    converged: bool
    residual: float
    flag: str = ""


def _chain(theta1: float, beta: float, alpha: float) -> tuple[float, float, float, float, float, float]:
    """In-plane (a, b) of P1, P2 and the tip, thesis units, from the three angles (rad)."""
    p1a = math.sin(theta1)
    p1b = math.cos(theta1)
    p2a = p1a + math.sin(theta1 + beta)
    p2b = p1b + math.cos(theta1 + beta)
    ta = p2a + math.sin(theta1 + beta + alpha)
    tb = p2b + math.cos(theta1 + beta + alpha)
    return p1a, p1b, p2a, p2b, ta, tb


def finger_fk(base: np.ndarray, u: float, theta1: float, beta: float, alpha: float) -> np.ndarray:
    """Forward kinematics: (4, 3) mm in H (base, P1, P2, tip) from the three angles (rad)."""
    bx, by, bz = (float(c) for c in base)
    p1a, p1b, p2a, p2b, ta, tb = _chain(theta1, beta, alpha)
    return np.array([[bx, by, bz],
                     [bx, by + u * p1b, bz + u * p1a],
                     [bx, by + u * p2b, bz + u * p2a],
                     [bx, by + u * tb, bz + u * ta]])


# ----------------------------------------------------------------------------- the solver
# The search is compiled too; a pose travels as a tuple (theta1, beta, alpha, tA, tB,
# iterations, clamped, converged, residual, flag code, trace rows written), the flag
# turned into its sentence by _flag_text. ``trace`` is an (n, 4) array the evaluated poses
# are written to while rows remain (theta1, alpha, beta, difference); (0, 4) records none.

# Flag codes are floats: an int constant passed between kernels would be typed as its literal
# value and compile the callee once per value.
_OK, _AT_BASE, _Q_NEGATIVE, _NO_ROOT, _NOT_MET, _THESIS_FAILED = 0.0, 1.0, 2.0, 3.0, 4.0, 5.0
_METHODS = ("root", "thesis")


@kernel
def _pose_rel(th: float, D: float) -> tuple[float, float]:
    """(alpha, beta) for first-phalanx angle ``th`` relative to the target direction.

    Frame turned so that the target is at (0, D) (units of u). Returns alpha = NaN when
    the last two phalanges cannot reach the target from P1 (|T - P1| > 2).
    """
    s = math.sin(th)
    va = -s
    vb = D - math.cos(th)
    half = 0.5 * math.sqrt(va * va + vb * vb)
    if half > 1.0:
        if half > 1.0 + 1e-12:
            return math.nan, math.nan
        half = 1.0
    alpha = 2.0 * math.acos(half)
    beta = math.atan2(va, vb) - 0.5 * alpha - th
    return alpha, beta


@kernel
def _scan(D: float, q: float):
    """(12, 4) samples (th, g, alpha, beta) over th in [-pi, 0) for targets closer than one
    phalanx."""
    n = 12
    out = np.empty((n, 4))
    for k in range(n):
        th = -1e-9 - (_PI - 2e-9) * k / (n - 1)
        al, be = _pose_rel(th, D)
        out[k, 0] = th
        out[k, 1] = al - q * be
        out[k, 2] = al
        out[k, 3] = be
    return out


@kernel
def _closest_by_scan(tA, tB, theta_t, D, q, clamped, flag):
    if D <= 1.0:
        samples = _scan(D, q)
    else:
        samples = np.zeros((24, 4))
        # Up to the largest |th| (relative to the target direction) from which P1 still reaches T.
        c = (D * D - 3.0) / (2.0 * D)
        w = -(_PI if c <= -1.0 else math.acos(c if c < 1.0 else 1.0))
        for k in range(24):
            th = w * k / 23.0
            al, be = _pose_rel(th, D)
            samples[k, 0] = th
            samples[k, 2] = al
            samples[k, 3] = be
    # The smallest (residual, |g|), the first of equals (Python's min over tuples).
    best = -1
    rb = gb = 0.0
    for k in range(samples.shape[0]):
        al, be = samples[k, 2], samples[k, 3]
        r = abs(al / be - q) if (be > 0.0 and al == al) else math.inf  # the residual
        g = abs(samples[k, 1])
        if best < 0 or r < rb or (r == rb and g < gb):
            best, rb, gb = k, r, g
    th, al, be = samples[best, 0], samples[best, 2], samples[best, 3]
    r = rb
    return (theta_t + th, be, al, tA, tB, samples.shape[0], clamped, False,
            r if math.isfinite(r) else math.nan, flag, 0)


@kernel
def _solve_root(tA, tB, theta_t, D, q, dift, max_iter, clamped, trace):
    ntr = 0  # trace rows written
    if D > 1.0:
        # The smallest th from which P1 still reaches T.
        c = (D * D - 3.0) / (2.0 * D)
        lo = -(_PI if c <= -1.0 else math.acos(c if c < 1.0 else 1.0))
        al, be = _pose_rel(lo, D)
        if al != al:  # rounding at the reach limit
            al, be = 0.0, math.atan2(math.sin(-lo), D - math.cos(lo)) - lo
        glo = al - q * be
        hi = 0.0
        ahi = 0.5 * (D - 1.0)
        ahi = 2.0 * math.acos(ahi if ahi < 1.0 else 1.0)
        ghi = ahi * (1.0 + 0.5 * q)
        iters = 0
    else:
        samples = _scan(D, q)
        iters = samples.shape[0]
        found = False
        lo = glo = hi = ghi = 0.0
        for k in range(iters - 1):  # from th = 0 downwards: first sign change
            g0, g1 = samples[k, 1], samples[k + 1, 1]
            if g0 == g0 and g1 == g1 and (g0 > 0.0) != (g1 > 0.0):
                lo, glo, hi, ghi = samples[k + 1, 0], g1, samples[k, 0], g0
                found = True
                break
        if not found:
            return _closest_by_scan(tA, tB, theta_t, D, q, clamped, _NO_ROOT)
    # Illinois regula falsi on g = alpha - q beta over [lo, hi]; g(lo), g(hi) of opposite sign.
    have = False
    br = bth = bal = bbe = 0.0
    side = 0
    n = 0
    while n < max_iter:
        th = (lo * ghi - hi * glo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        if not (lo < th < hi or hi < th < lo):
            th = 0.5 * (lo + hi)
        al, be = _pose_rel(th, D)
        n += 1
        g = al - q * be
        r = abs(al / be - q) if (be > 0.0 and al == al) else math.inf
        if ntr < trace.shape[0]:
            trace[ntr, 0], trace[ntr, 1], trace[ntr, 2], trace[ntr, 3] = theta_t + th, al, be, r
            ntr += 1
        if not have or r < br:
            have, br, bth, bal, bbe = True, r, th, al, be
        if r <= dift or g == 0.0 or abs(hi - lo) < 1e-15:
            break
        if (g > 0.0) == (ghi > 0.0):
            hi, ghi = th, g
            if side == 1:
                glo *= 0.5
            side = 1
        else:
            lo, glo = th, g
            if side == -1:
                ghi *= 0.5
            side = -1
    conv = br <= dift
    return (theta_t + bth, bbe, bal, tA, tB, iters + n, clamped, conv, br,
            _OK if conv else _NOT_MET, ntr)


@kernel
def _solve_thesis(tA, tB, theta_t, D, c0, c1, c2, q, dift, max_iter, clamped, d_from_p1, trace):
    """Thesis 3.1.4.1.1 step iii-x: theta1 = theta/2, then halve or grow by half.

    ``iterations`` counts the poses evaluated (the thesis's loop count, Table 1 rows); a
    theta1 from which the last two phalanges cannot reach T is not a pose (the thesis's
    acos would fail there) and only moves theta1 on, within a cap of 4 * max_iter steps.
    """
    theta1 = 0.5 * theta_t
    if theta1 == 0.0:
        theta1 = 1e-3  # a straight-up target: halving/growing zero would never move
    have = False
    br = bth = bal = bbe = 0.0
    n = 0
    ntr = 0
    loops = 0
    while n < max_iter and loops < 4 * max_iter:
        loops += 1
        th = theta1 - theta_t
        al, be = _pose_rel(th, D)
        if al == al:
            n += 1
        if al != al:
            # P1 turned too far to reach T with the other two phalanges: move towards T.
            increase = theta1 < theta_t
        else:
            if d_from_p1:
                d = math.hypot(tA - math.sin(theta1), tB - math.cos(theta1)) / 3.0
                q = c0 + c1 * d + c2 * d * d
            r = abs(al / be - q) if (be > 0.0 and al == al) else math.inf
            if ntr < trace.shape[0]:
                trace[ntr, 0], trace[ntr, 1], trace[ntr, 2], trace[ntr, 3] = theta1, al, be, r
                ntr += 1
            if not have or r < br:
                have, br, bth, bal, bbe = True, r, th, al, be
            if r <= dift:
                break
            # alpha/beta < q: theta1 must grow (thesis step x b). beta <= 0 lies past the
            # pole of the ratio, i.e. "too large" (step x a).
            increase = be > 0.0 and al / be < q
        # The thesis scales theta1 (it assumes theta1 > 0); for a hyperextended first
        # phalanx (theta1 < 0, targets left of the y axis) the same scaling of the magnitude
        # moves the other way, so the factor is chosen by the wanted direction.
        grow = increase == (theta1 > 0.0)
        theta1 = theta1 * 1.5 if grow else theta1 * 0.5
    if not have or not math.isfinite(br):
        q = c0 + c1 * D / 3.0 + c2 * (D / 3.0) ** 2
        fb = _solve_root(tA, tB, theta_t, D, q, dift, max_iter, clamped, np.empty((0, 4)))
        return (fb[0], fb[1], fb[2], fb[3], fb[4], fb[5] + n, fb[6], False, fb[8], _THESIS_FAILED, ntr)
    conv = br <= dift
    return (theta_t + bth, bbe, bal, tA, tB, n, clamped, conv, br, _OK if conv else _NOT_MET, ntr)


@kernel
def _solve_plane(a0: float, b0: float, c0: float, c1: float, c2: float, dift: float,
                 max_iterations: int, method: int, d_from_p1: bool, trace):
    """The finger search for the in-plane target (a0, b0), thesis units (validated input);
    method 0 root, 1 thesis. Returns the pose tuple (see above)."""
    tA, tB, clamped = clamp_to_solution_space(a0, b0)
    D = math.hypot(tA, tB)
    d = D / 3.0
    q = c0 + c1 * d + c2 * d * d
    if D < 1e-9:
        # Every pose with the tip on the base is the same folded triangle (alpha = beta = 2pi/3).
        a = 2.0 * _PI / 3.0
        return (0.0 + 0.0, a, a, tA, tB, 0, clamped, abs(1.0 - q) <= dift, abs(1.0 - q), _AT_BASE, 0)
    theta_t = math.atan2(tA, tB)
    if D >= 3.0 - 1e-12:
        # Full reach: the only pose is the straight finger; alpha = beta = 0 meets the coupling
        # in the limit, so the residual is reported as 0.
        return (theta_t + 0.0, 0.0, 0.0, tA * 3.0 / D, tB * 3.0 / D, 0, clamped, True, 0.0, _OK, 0)
    if q <= 0.0:
        return _closest_by_scan(tA, tB, theta_t, D, q, clamped, _Q_NEGATIVE)
    if method == 1:
        return _solve_thesis(tA, tB, theta_t, D, c0, c1, c2, q, dift, max_iterations,
                             clamped, d_from_p1, trace)
    return _solve_root(tA, tB, theta_t, D, q, dift, max_iterations, clamped, trace)


@kernel
def _finger_joints(out, i: int, bx: float, by: float, bz: float, u: float, pose) -> None:
    """Joints of a solved pose into out[i] (12 floats, mm in H: x, y, z of base, P1, P2,
    tip)."""
    # As _chain, without the tip: it comes out of the chain only within float rounding, so
    # it is pinned to the target exactly.
    theta1, beta = pose[0], pose[1]
    p1a = math.sin(theta1)
    p1b = math.cos(theta1)
    p2a = p1a + math.sin(theta1 + beta)
    p2b = p1b + math.cos(theta1 + beta)
    vals = (bx, by, bz, bx, by + u * p1b, bz + u * p1a, bx, by + u * p2b, bz + u * p2a,
            bx, by + u * pose[4], bz + u * pose[3])
    for k in range(12):
        out[i, k] = vals[k]


_NO_TRACE = np.zeros((0, 4))


def _flag_text(code: int, tA: float, tB: float, c0: float, c1: float, c2: float, max_iter: int) -> str:
    if code == _OK:
        return ""
    if code == _AT_BASE:
        return "target at the finger base: folded pose, coupling not enforced"
    if code == _Q_NEGATIVE:
        d = math.hypot(tA, tB) / 3.0
        q = c0 + c1 * d + c2 * d * d
        return f"coupling gives q(d) = {q:.3g} <= 0 at d = {d:.3f}: no pose can meet it"
    if code == _NO_ROOT:
        return "no pose meets the coupling for this target; closest kept"
    if code == _NOT_MET:
        return f"coupling not met within {max_iter} iterations; closest kept"
    return "thesis search found no valid pose; root solver's pose kept"


def _finger_pose(p: tuple, c0: float, c1: float, c2: float, max_iter: int) -> FingerPose:
    """The kernels' pose tuple as a FingerPose."""
    th1, be, al, tA, tB, iters, clamped, conv, r, code = p[:10]
    return FingerPose(th1, be, al, (tA, tB), int(iters), bool(clamped), bool(conv), r,
                      _flag_text(code, tA, tB, c0, c1, c2, max_iter))


def _flagged(reason: str) -> FingerPose:
    return FingerPose(_NAN, _NAN, _NAN, None, 0, False, False, _NAN, reason)


def _flagged_floats(base) -> list[float]:
    """NaN joints (12 floats) for an unusable input, keeping the base when it is a finite (3,)."""
    out = [_NAN] * 12
    b = np.asarray(base, dtype=float).reshape(-1)[:3]
    if b.shape == (3,) and np.isfinite(b).all():
        out[:3] = b.tolist()
    return out


def solve_finger(target: np.ndarray, base: np.ndarray, u: float,
                 coupling: tuple[float, float, float] | list[float] = (0.23, 1.73, 1.5),
                 dift: float = 0.5, max_iterations: int = 24,
                 method: str = "root", d_from: str = "base",
                 trace: list | None = None) -> FingerSolution:
    """Articulate one of the four fingers so that its tip lies on ``target``.

    target, base: (3,) mm in H; u: phalanx length in mm; coupling: (c0, c1, c2);
    dift: accepted |alpha/beta - q(d)|; max_iterations: cap on evaluated poses;
    method: "root" (bracketing + Illinois) or "thesis" (halve / grow-by-half search).
    d_from: "base" (SPEC: d = |T - B| / 3u) or, for method "thesis" only, "p1": the
    thesis's Table 1 evaluates q at d = |T - P1| / 3u of each candidate (its rows are
    reproduced to 6 digits that way); ``residual``/``converged`` then refer to that q.
    trace: if a list, one (theta1, alpha, beta, difference) tuple per evaluated pose is
    appended (difference = |alpha/beta - q|, inf when beta <= 0).
    Never raises for bad numbers: a flagged result (``flag`` set, NaN joints) instead.
    """
    flat, p = solve_finger_floats(target, base, u, coupling, dift, max_iterations, method, d_from, trace)
    joints = np.array(flat).reshape(4, 3)
    return FingerSolution(joints=joints, theta1=p.theta1, beta=p.beta, alpha=p.alpha,
                          iterations=p.iterations, clamped=p.clamped, converged=p.converged,
                          residual=p.residual, flag=p.flag,
                          target=None if p.tip is None else joints[3].copy())


def solve_finger_floats(target, base, u: float,
                        coupling: tuple[float, float, float] | list[float] = (0.23, 1.73, 1.5),
                        dift: float = 0.5, max_iterations: int = 24,
                        method: str = "root", d_from: str = "base",
                        trace: list | None = None) -> tuple[list[float], FingerPose]:
    """:func:`solve_finger` without the numpy wrapping, for loops over many targets.

    Same arguments and outcome. Returns (joints as 12 floats, mm in H: x, y, z of base, P1,
    P2, tip, NaN when the input is unusable; the pose's angles, counts and flag).
    """
    try:
        tx, ty, tz = floats3(target)
        bx, by, bz = floats3(base)
        u = float(u)
        c0, c1, c2 = floats3(coupling)
    except (TypeError, ValueError):
        return [_NAN] * 12, _flagged("target, base, u or coupling is not numeric")
    isf = math.isfinite
    if not (isf(tx) and isf(ty) and isf(tz)):
        return _flagged_floats(base), _flagged("target is not finite (NaN/inf)")
    if not (isf(bx) and isf(by) and isf(bz) and isf(c0) and isf(c1) and isf(c2)):
        return _flagged_floats(base), _flagged("base or coupling is not finite (NaN/inf)")
    if not (u > 0.0 and isf(u)):
        return _flagged_floats(base), _flagged(f"phalanx length must be positive, got {u}")
    if method not in _METHODS:
        return _flagged_floats(base), _flagged(f"unknown method {method!r} (root or thesis)")
    max_iter = max(1, int(max_iterations))
    buf = np.empty((max_iter + 1, 4)) if trace is not None else _NO_TRACE
    # Into the finger plane (x held at the base's), in units of u: a along z_H, b along y_H.
    p = _solve_plane((tz - bz) / u, (ty - by) / u, c0, c1, c2, float(dift), max_iter,
                     _METHODS.index(method), d_from == "p1", buf)
    if trace is not None:
        trace.extend(tuple(row) for row in buf[:p[10]].tolist())
    out = np.empty((1, 12))
    _finger_joints(out, 0, bx, by, bz, u, p)
    return out[0].tolist(), _finger_pose(p, c0, c1, c2, max_iter)


def coupled_angles(theta1: float, beta: float,
                   coupling: tuple[float, float, float] = (0.23, 1.73, 1.5)) -> tuple[float, float, float]:
    """(theta1, beta, alpha) with alpha chosen so alpha/beta = q(d) of the resulting pose.

    Handy for synthetic motion: pick theta1 and beta, get a pose that satisfies the coupling.
    Bisection on alpha in [0, pi] (d falls as alpha grows, so the fixed point is unique
    enough for rendering). beta <= 0 gives the straight distal joint (alpha = 0).
    """
    if beta <= 0.0:
        return theta1, beta, 0.0
    c0, c1, c2 = coupling

    def f(al: float) -> float:
        pa = 1.0 + math.cos(beta) + math.cos(beta + al)
        pb = math.sin(beta) + math.sin(beta + al)
        d = math.hypot(pa, pb) / 3.0
        return al - (c0 + c1 * d + c2 * d * d) * beta

    lo, hi = 0.0, _PI
    if f(hi) < 0.0:
        return theta1, beta, hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return theta1, beta, 0.5 * (lo + hi)

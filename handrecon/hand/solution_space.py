"""The four fingers' solution space (thesis Fig. 3.7): membership, the nearest boundary point.

In-plane coordinates (a, b) are thesis units from the finger's base (see
:mod:`handrecon.hand.finger_ik`, whose docstring gives the region's curves). Compiled
(:mod:`handrecon.core.jit`): the hand solver clamps every finger's target per frame, and the
palm's estimator and the tracker's reach test the region too. Each function is the
arithmetic of the Python it replaced, operation for operation; compiled ``math.hypot`` and
``x ** 2`` may differ from CPython's in the last bit (about one case in 200), which no
recorded take's points file shows (they agree to the file's 0.001 mm).
"""

from __future__ import annotations

import math

import numpy as np

from handrecon.core.jit import kernel

_PI = math.pi

_E_A, _E_B = 3.0, 1.5  # semi-axes of the lower-right ellipse (along a, along b)


@kernel
def in_solution_space(a: float, b: float) -> bool:
    """True when the in-plane point (a, b) (thesis units) lies in the Fig. 3.7 region."""
    if a >= 0.0:
        if b >= 0.0:
            return a * a + b * b <= 9.0
        return (a / _E_A) ** 2 + (b / _E_B) ** 2 <= 1.0
    if b >= 1.0:
        return a * a + (b - 1.0) ** 2 <= 4.0
    if b >= 0.0:
        return a >= -(b + 3.0) / 2.0
    return a * a + b * b <= 2.25


@kernel
def _nearest_on_piece(a: float, b: float, k: int) -> tuple[float, float]:
    """Nearest point to (a, b) of the boundary's piece k: 0 the reach circle's quarter
    a, b >= 0; 1 the ellipse quarter a >= 0, b <= 0 (semi-axes 3, 1.5); 2 the circle about
    (0, 1), a <= 0, b >= 1; 3 the line from (-2, 1) to (-1.5, 0); 4 the small circle's
    quarter a, b <= 0. An arc's radial projection when it lies on the arc, else its nearer
    end (the first of equals, as Python's min)."""
    if k == 3:
        va, vb = 0.5, -1.0  # (-1.5, 0) - (-2, 1)
        t = ((a - -2.0) * va + (b - 1.0) * vb) / (va * va + vb * vb)
        t = t if t > 0.0 else 0.0
        t = t if t < 1.0 else 1.0
        return -2.0 + t * va, 1.0 + t * vb
    if k == 1 and not (a < 0.0 or b > 0.0):
        # Fixed-point iteration on the parameter angle (stays on the ellipse; converges
        # fast for points outside it, which is the only use here).
        px, py = abs(a), abs(b)
        tx = ty = 0.70710678118654752
        ea, eb = _E_A, _E_B
        for _ in range(6):
            x, y = ea * tx, eb * ty
            ex = (ea * ea - eb * eb) * tx ** 3 / ea
            ey = (eb * eb - ea * ea) * ty ** 3 / eb
            rx, ry = x - ex, y - ey
            qx, qy = px - ex, py - ey
            r, q = math.hypot(rx, ry), math.hypot(qx, qy)
            tx = (qx * r / q + ex) / ea
            tx = tx if tx > 0.0 else 0.0  # Python's min(1, max(0, .))
            tx = tx if tx < 1.0 else 1.0
            ty = (qy * r / q + ey) / eb
            ty = ty if ty > 0.0 else 0.0
            ty = ty if ty < 1.0 else 1.0
            t = math.hypot(tx, ty)
            tx, ty = tx / t, ty / t
        return ea * tx, -eb * ty
    if k == 1:
        e0a, e0b, e1a, e1b = _E_A, 0.0, 0.0, -_E_B
    else:
        if k == 0:
            ca, cb, r, e0a, e0b, e1a, e1b = 0.0, 0.0, 3.0, 3.0, 0.0, 0.0, 3.0
        elif k == 2:
            ca, cb, r, e0a, e0b, e1a, e1b = 0.0, 1.0, 2.0, 0.0, 3.0, -2.0, 1.0
        else:
            ca, cb, r, e0a, e0b, e1a, e1b = 0.0, 0.0, 1.5, -1.5, 0.0, 0.0, -1.5
        da, db = a - ca, b - cb
        n = math.hypot(da, db)
        if n > 0.0:
            pa, pb = ca + r * da / n, cb + r * db / n
            if k == 0:
                ok = pa >= 0.0 and pb >= 0.0
            elif k == 2:
                ok = pa <= 0.0 and pb >= 1.0
            else:
                ok = pa <= 0.0 and pb <= 0.0
            if ok:
                return pa, pb
    d0 = (e0a - a) ** 2 + (e0b - b) ** 2
    d1 = (e1a - a) ** 2 + (e1b - b) ** 2
    return (e1a, e1b) if d1 < d0 else (e0a, e0b)


@kernel
def clamp_to_solution_space(a: float, b: float) -> tuple[float, float, bool]:
    """Move (a, b) (thesis units) onto the Fig. 3.7 boundary if outside; (a', b', clamped)."""
    if in_solution_space(a, b):
        return a, b, False
    # The nearest of the five pieces' nearest points, the first of equals.
    pa = pb = best = 0.0
    for k in range(5):
        qa, qb = _nearest_on_piece(a, b, k)
        d = (qa - a) ** 2 + (qb - b) ** 2
        if k == 0 or d < best:
            pa, pb, best = qa, qb, d
    return pa, pb, True


def solution_space_boundary(n: int = 60) -> np.ndarray:
    """(M, 2) points (a, b) in thesis units tracing the closed Fig. 3.7 boundary."""
    pts: list[tuple[float, float]] = []
    for t in np.linspace(_PI / 2, 0.0, n):           # reach circle, top to right
        pts.append((3 * math.cos(t), 3 * math.sin(t)))
    for t in np.linspace(0.0, -_PI / 2, n):          # ellipse, right to bottom
        pts.append((_E_A * math.cos(t), _E_B * math.sin(t)))
    for t in np.linspace(-_PI / 2, -_PI, n):         # small circle, bottom to left
        pts.append((1.5 * math.cos(t), 1.5 * math.sin(t)))
    pts.append((-2.0, 1.0))                          # line b = -2a - 3
    for t in np.linspace(_PI, _PI / 2, n):           # circle about (0, 1), left to top
        pts.append((2 * math.cos(t), 1.0 + 2 * math.sin(t)))
    return np.array(pts)

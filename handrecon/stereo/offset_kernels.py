"""Compiled inner loops of :class:`handrecon.stereo.offset_estimate.OffsetEstimator`'s
refresh: the motion check, the consistency check of the right observations, their cubic
pieces, the right rows read off those, the grid's truncated costs, and one Gauss-Newton
step's residuals, weights and Jacobian.

Each does the floating-point operations of the numpy code it replaced, in the same order
(elementwise arithmetic, medians as middle values, sums in numpy's order), so the
estimate is bit-identical to it; the matrix products and the solve stay numpy's (BLAS,
whose summation order a loop cannot reproduce). What goes is numpy's per-call cost: a
refresh made some 500 calls on arrays of a few hundred values. Plain loops throughout
(no array expressions, no np.sort): they compile in a fraction of the time.
Medians are selections, not sorts (the same values, in linear time).

Arrays: ``rt`` (R,) the right observations' times on the series-shifted axis (series k
at +100 k s, increasing), ``ok`` (R,) bool and ``coef`` (7, R) their cubic pieces
(``OffsetEstimator._pieces``); ``lt``, ``ly``, ``lid`` (N,) the left rows' local times s,
rows px and series.
"""

from __future__ import annotations

import math

import numpy as np

from handrecon.core.jit import kernel


@kernel
def _piece(rt: np.ndarray, xg: float) -> int:
    """``clip(searchsorted(rt, xg, side="right") - 1, 0, len(rt) - 1)``."""
    lo, hi = 0, rt.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if rt[mid] <= xg:
            lo = mid + 1
        else:
            hi = mid
    return min(max(lo - 1, 0), rt.shape[0] - 1)


@kernel
def _value(coef: np.ndarray, j: int, xg: float) -> float:
    a, b, c = xg - coef[0, j], xg - coef[1, j], xg - coef[2, j]
    return coef[3, j] + coef[4, j] * a + coef[5, j] * a * b + coef[6, j] * a * b * c


@kernel
def _derivative(coef: np.ndarray, j: int, xg: float) -> float:
    a, b, c = xg - coef[0, j], xg - coef[1, j], xg - coef[2, j]
    return coef[4, j] + coef[5, j] * (a + b) + coef[6, j] * (b * c + a * c + a * b)


@kernel
def interp(rt: np.ndarray, ok: np.ndarray, coef: np.ndarray, x: np.ndarray, sid: np.ndarray,
           val: np.ndarray, der: np.ndarray, valid: np.ndarray) -> None:
    """Right rows at local times ``x`` (N,) s of series ``sid`` (N,): value px, derivative
    px/s and valid, into ``val``, ``der``, ``valid`` (N,)."""
    for i in range(x.shape[0]):
        xg = x[i] + 100.0 * sid[i]
        j = _piece(rt, xg)
        valid[i] = ok[j]
        val[i] = _value(coef, j, xg)
        der[i] = _derivative(coef, j, xg)


@kernel
def _select(a: np.ndarray, n: int, k: int) -> float:
    """The ``k``-th smallest (0-based) of ``a[:n]``, reordering ``a[:n]`` so that every
    value before index ``k`` is at most it (Hoare's selection: linear time on average,
    where a sort is n log n; the medians of a refresh were most of its time)."""
    lo, hi = 0, n - 1
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while pivot < a[j]:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:  # between the two parts: equal to the pivot
            break
    return a[k]


@kernel
def _median(a: np.ndarray, n: int) -> float:
    """Median of ``a[:n]`` (n > 0, reordered in place), as numpy's: the middle value, or
    the mean of the two middle ones (the same values whatever the order they are found
    in: the data here are finite)."""
    m = n // 2
    hi = _select(a, n, m)
    if n % 2:
        return hi
    lo = a[0]  # the largest before the middle: the lower middle value
    for i in range(1, m):
        if a[i] > lo:
            lo = a[i]
    return (lo + hi) / 2.0


@kernel
def grid_cost(rt: np.ndarray, ok: np.ndarray, coef: np.ndarray, lt: np.ndarray, ly: np.ndarray,
              lid: np.ndarray, grid: np.ndarray, n_series: int, cost: np.ndarray) -> int:
    """Each hypothesis ``grid`` (G,) s: the sum over the left rows valid at every
    hypothesis of their squared disagreements less their series' median, truncated at 9
    px^2, into ``cost`` (G,). Returns how many rows were used."""
    G, N = grid.shape[0], lt.shape[0]
    val = np.empty((G, N))
    use = np.ones(N, np.bool_)
    for g in range(G):
        for i in range(N):
            xg = (lt[i] - grid[g]) + 100.0 * lid[i]
            j = _piece(rt, xg)
            if not ok[j]:
                use[i] = False
            val[g, i] = _value(coef, j, xg)
    used = 0
    for i in range(N):
        if use[i]:
            used += 1
    cost[:] = 0.0
    members = np.empty(N, np.int64)
    row = np.empty(N)
    tmp = np.empty(N)
    for k in range(n_series):
        m = 0
        for i in range(N):
            if use[i] and lid[i] == k:
                members[m] = i
                m += 1
        if m == 0:
            continue
        for g in range(G):
            for q in range(m):
                row[q] = ly[members[q]] - val[g, members[q]]
                tmp[q] = row[q]
            med = _median(tmp, m)  # tmp reordered; row keeps numpy's order for the sum
            total = 0.0  # in order: numpy sums these rows (strided) so
            for q in range(m):
                r = row[q] - med
                total += min(r * r, 9.0)
            cost[g] += total
    return used


@kernel
def _group_median(values: np.ndarray, lid: np.ndarray, mask: np.ndarray, n: int, out: np.ndarray,
                  buf: np.ndarray) -> None:
    """(n,) median of ``values[mask]`` per series (NaN for an empty one) into ``out``;
    ``buf``: (N,) scratch."""
    for k in range(n):
        c = 0
        for i in range(values.shape[0]):
            if mask[i] and lid[i] == k:
                buf[c] = values[i]
                c += 1
        out[k] = _median(buf, c) if c else np.nan


@kernel
def gn_terms(rt: np.ndarray, ok: np.ndarray, coef: np.ndarray, lt: np.ndarray, ly: np.ndarray,
             lid: np.ndarray, theta: np.ndarray, it: int, keep: np.ndarray, scale: float,
             noise_px: float, min_informative: int, J: np.ndarray, JW: np.ndarray, w: np.ndarray,
             r: np.ndarray) -> tuple[int, float]:
    """One Gauss-Newton step's terms at ``theta`` (c0, c1, a row bias per series): fills
    the Jacobian ``J`` (N, p), its rows times their Tukey weights ``JW`` (N, p), the
    weights ``w`` (N,) and the residuals ``r`` (N,) px (0 where the right rows cannot say). At step 0 sets the biases (theta[2:]) and
    which series to ``keep`` (n,) bool; at steps 0 and 1 the robust scale px. Returns (the
    valid residuals, the scale); with fewer than ``min_informative`` valid, nothing else."""
    n_series = keep.shape[0]
    N = lt.shape[0]
    val = np.empty(N)
    der = np.empty(N)
    valid = np.empty(N, np.bool_)
    x = np.empty(N)
    for i in range(N):
        x[i] = lt[i] - theta[0] - theta[1] * lt[i]
    interp(rt, ok, coef, x, lid, val, der, valid)
    n_valid = 0
    for i in range(N):
        if valid[i]:
            n_valid += 1
    if n_valid < min_informative:
        return n_valid, scale
    for i in range(N):
        r[i] = ly[i] - val[i]
    med = np.empty(n_series)
    buf = np.empty(N)
    if it == 0:  # each series' row bias, from where we start
        _group_median(r, lid, valid, n_series, med, buf)
        for k in range(n_series):
            theta[2 + k] = 0.0 if math.isnan(med[k]) else med[k]
    absr = np.empty(N)
    for i in range(N):
        r[i] = r[i] - theta[2 + lid[i]]
        absr[i] = abs(r[i])
    if it < 2:  # the median |r| of the series kept, else of all valid
        c = 0
        for i in range(N):
            if valid[i] and keep[lid[i]]:
                buf[c] = absr[i]
                c += 1
        if c == 0:
            for i in range(N):
                if valid[i]:
                    buf[c] = absr[i]
                    c += 1
        s = 1.4826 * _median(buf, c)
        scale = s if s > noise_px else noise_px
    if it == 0:  # a wrong pair disagrees at every instant
        _group_median(absr, lid, valid, n_series, med, buf)
        for k in range(n_series):
            keep[k] = med[k] <= 4.0 * scale
    tukey = 4.685 * scale
    for i in range(N):
        u = r[i] / tukey
        if valid[i] and keep[lid[i]] and abs(u) < 1.0:
            t = 1.0 - u * u
            w[i] = t * t
        else:
            w[i] = 0.0
        J[i, 0] = der[i]
        J[i, 1] = der[i] * lt[i]
        for k in range(n_series):
            J[i, 2 + k] = -0.0
        J[i, 2 + lid[i]] = -1.0
        for c in range(2 + n_series):
            JW[i, c] = J[i, c] * w[i]
        if not valid[i]:
            r[i] = 0.0
    return n_valid, scale


@kernel
def motion(rt: np.ndarray, ry: np.ndarray, rid: np.ndarray, min_speed: float) -> tuple[int, float]:
    """(steps between consecutive right observations of one series that moved at least
    ``min_speed`` px/s vertically, their median spacing s or NaN when there is none)."""
    n = rt.shape[0]
    moving = 0
    gaps = np.empty(max(n - 1, 0))
    m = 0
    for i in range(n - 1):
        if rid[i + 1] != rid[i]:
            continue
        gap = rt[i + 1] - rt[i]
        if abs(ry[i + 1] - ry[i]) >= min_speed * gap:
            moving += 1
        if gap > 0:
            gaps[m] = gap
            m += 1
    return moving, (_median(gaps, m) if m else np.nan)


@kernel
def pieces(rt: np.ndarray, ry: np.ndarray, rid: np.ndarray, period: float, ok: np.ndarray,
           coef: np.ndarray) -> None:
    """Per interval j (rt[j] <= x < rt[j+1]): whether the four observations around it
    (j-1 .. j+2) are of one series without a gap over 2.2 ``period`` s, into ``ok`` (R,),
    and the Newton coefficients of their cubic (x0, x1, x2, y0, d01, d012, d0123) into
    ``coef`` (7, R); both zero where it has no four."""
    n = rt.shape[0]
    ok[:] = False
    coef[:, :] = 0.0
    max_gap = 2.2 * period
    for i in range(1, n - 2):
        x0, x1, x2, x3 = rt[i - 1], rt[i], rt[i + 1], rt[i + 2]
        y0, y1, y2, y3 = ry[i - 1], ry[i], ry[i + 1], ry[i + 2]
        e0, e1, e2 = x1 - x0, x2 - x1, x3 - x2
        good = (rid[i - 1] == rid[i + 2] and max(e0, max(e1, e2)) <= max_gap
                and min(e0, min(e1, e2)) > 0)
        if not good:
            e0 = e1 = e2 = 1.0
        d01, d12, d23 = (y1 - y0) / e0, (y2 - y1) / e1, (y3 - y2) / e2
        d012 = (d12 - d01) / (x2 - x0 if good else 1.0)
        d123 = (d23 - d12) / (x3 - x1 if good else 1.0)
        d0123 = (d123 - d012) / (x3 - x0 if good else 1.0)
        ok[i] = good
        coef[0, i], coef[1, i], coef[2, i], coef[3, i] = x0, x1, x2, y0
        coef[4, i], coef[5, i], coef[6, i] = d01, d012, d0123


@kernel
def consistent(rt: np.ndarray, ry: np.ndarray, rid: np.ndarray, noise_px: float,
               keep: np.ndarray) -> None:
    """``keep`` (R,) bool: the right observations that agree with the cubic through their
    four neighbours (two each side, same series) within 6 robust scales (``noise_px`` at
    least), or cannot be checked. Only the worst of a neighbourhood goes (a wrong one
    throws its neighbours' checks too, by less), and a second pass looks again."""
    keep[:] = True
    R = rt.shape[0]
    idx = np.empty(R, np.int64)
    t, y, g = np.empty(R), np.empty(R), np.empty(R, np.int64)
    for _ in range(2):
        n = 0
        for i in range(R):
            if keep[i]:
                idx[n] = i
                t[n], y[n], g[n] = rt[i], ry[i], rid[i]
                n += 1
        if n < 9:
            break
        r = np.zeros(n)
        same = np.zeros(n, np.bool_)
        n_same = 0
        for i in range(2, n - 2):
            same[i] = (g[i - 2] == g[i] and g[i - 1] == g[i] and g[i + 1] == g[i] and g[i + 2] == g[i])
            if same[i]:
                n_same += 1
        if n_same < 8:
            break
        w = np.empty(4)
        nb = np.empty(4, np.int64)
        res = np.empty(n_same)
        q = 0
        for i in range(2, n - 2):
            if not same[i]:
                continue
            nb[0], nb[1], nb[2], nb[3] = i - 2, i - 1, i + 1, i + 2
            x = t[i]
            for a in range(4):  # Lagrange weights of the four neighbours at the middle
                w[a] = 1.0
                for b in range(4):
                    if a != b:
                        w[a] *= (x - t[nb[b]]) / (t[nb[a]] - t[nb[b]])
            fit = w[0] * y[nb[0]] + w[1] * y[nb[1]] + w[2] * y[nb[2]] + w[3] * y[nb[3]]
            r[i] = abs(y[i] - fit)
            res[q] = r[i]
            q += 1
        s = 1.4826 * _median(res, q)
        scale = s if s > noise_px else noise_px
        any_bad = False
        for i in range(2, n - 2):
            if (r[i] >= r[i - 1] and r[i] >= r[i + 1] and r[i] >= r[i - 2] and r[i] >= r[i + 2]
                    and r[i] > 6.0 * scale):
                keep[idx[i]] = False
                any_bad = True
        if not any_bad:
            break


def warm_up() -> None:
    """Compile (or load from the cache) the kernels with the types the estimator passes."""
    rt = np.arange(8, dtype=float) / 30.0
    ok = np.ones(8, bool)
    coef = np.zeros((7, 8))
    coef[:3] = rt[None, :]
    lt = rt[2:6].copy()
    lid = np.zeros(4, np.int64)
    ry = np.sin(rt)
    rid = np.zeros(8, np.int64)
    motion(rt, ry, rid, 30.0)
    pieces(rt, ry, rid, 1 / 30.0, ok, coef)
    consistent(rt, ry, rid, 0.1, np.empty(8, bool))
    grid_cost(rt, ok, coef, lt, lt, lid, np.array([-0.002, 0.0, 0.002]), 1, np.empty(3))
    theta = np.zeros(3)
    gn_terms(rt, ok, coef, lt, lt, lid, theta, 0, np.ones(1, bool), 0.0, 0.1, 1,
             np.empty((4, 3)), np.empty((4, 3)), np.empty(4), np.empty(4))

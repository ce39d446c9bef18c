"""Every right-view track moved between two times in one compiled call: what
:meth:`handrecon.stereo.time_align.ViewTrack.at` computes, twice per marker per pair.

The same model and the same floating-point operations, in the same order, as
:meth:`ViewTrack.at` and its helpers (``_weights``, ``_lagrange3``, ``_anchored_fit``,
``_missed``), so the positions are bit-identical to them; only the Python per-call cost
(ten calls a pair, each a few dozen float operations) goes. One subtlety keeps it so:
CPython's ``x ** 2`` is the C library's ``pow``, which rounds differently from ``x * x``
in about 0.1 % of cases; the kernels call the same ``pow`` with the exponent ``two``
passed in at run time, so the compiler cannot turn it into a multiplication.
"""

from __future__ import annotations

import math

import numpy as np

from handrecon.core.jit import kernel

SAME_T = 1e-9  # seconds: two observations this close are one frame


@kernel
def _lagrange3(x0: float, x1: float, x2: float, s: float, out: np.ndarray) -> None:
    """out[:3] = the weights of the quadratic through (x0, x1, x2) at s."""
    out[0] = (s - x1) * (s - x2) / ((x0 - x1) * (x0 - x2))
    out[1] = (s - x0) * (s - x2) / ((x1 - x0) * (x1 - x2))
    out[2] = (s - x0) * (s - x1) / ((x2 - x0) * (x2 - x1))


@kernel
def _anchored(x: np.ndarray, k: int, s: float, degree: int, out: np.ndarray) -> None:
    """out[:k] = the weights of the anchored least-squares fit of ``degree`` at s."""
    if degree == 1:
        sxx = 0.0
        for i in range(1, k):
            sxx += x[i] * x[i]
        for i in range(1, k):
            out[i] = x[i] * s / sxx
    else:
        a = b = c = 0.0
        for i in range(1, k):
            x2 = x[i] * x[i]
            a += x2
            b += x2 * x[i]
            c += x2 * x2
        det = a * c - b * b
        c0 = (c * s - b * s * s) / det
        c1 = (a * s * s - b * s) / det
        for i in range(1, k):
            out[i] = c0 * x[i] + c1 * x[i] * x[i]
    total = 0.0
    for i in range(1, k):
        total += out[i]
    out[0] = 1.0 - total


@kernel
def _at(ts: np.ndarray, uv: np.ndarray, k: int, period: float, t: float, var: float,
        k_sigma: float, two: float, g: np.ndarray, out: np.ndarray) -> None:
    """One track (``ts`` (k,) s newest first, ``uv`` (k, 2) px) at time ``t``:
    out = (u, v, err_u, err_v) px. ``g``: (3, k) scratch."""
    tn = ts[0]
    x = np.empty(k)
    for i in range(k):
        x[i] = (ts[i] - tn) / period
    s = (t - tn) / period
    nc = 3 if k > 3 else 2
    g[:, :] = 0.0
    _lagrange3(x[0], x[1], x[2], s, g[0])
    if k > 3:
        _anchored(x, k, s, 2, g[1])
    _anchored(x, k, s, 1, g[nc - 1])
    # the reference's miss: the older observations against the quadratic through the newest three
    miss_u = miss_v = 0.0
    if k > 3:
        lw = np.empty(3)
        au = av = 0.0
        for o in range(3, k):
            xo = x[o]
            _lagrange3(x[0], x[1], x[2], xo, lw)
            node_o = (xo - x[0]) * (xo - x[1]) * (xo - x[2])
            au += math.pow((uv[o, 0] - lw[0] * uv[0, 0] - lw[1] * uv[1, 0] - lw[2] * uv[2, 0]) / node_o, two)
            av += math.pow((uv[o, 1] - lw[0] * uv[0, 1] - lw[1] * uv[1, 1] - lw[2] * uv[2, 1]) / node_o, two)
        miss_u, miss_v = math.sqrt(au / (k - 3)), math.sqrt(av / (k - 3))
    node = abs(s * (s - x[1]) * (s - x[2]))
    miss2_u, miss2_v = math.pow(miss_u * node, two), math.pow(miss_v * node, two)
    best_u = best_v = ref_u = ref_v = 0.0
    mse_u = mse_v = 0.0
    for c in range(nc):
        norm = 0.0
        diff = 0.0
        pu = pv = 0.0
        for i in range(k):
            norm += g[c, i] * g[c, i]
            diff += math.pow(g[c, i] - g[0, i], two)
            pu += g[c, i] * uv[i, 0]
            pv += g[c, i] * uv[i, 1]
        if c == 0:
            ref_u, ref_v, best_u, best_v = pu, pv, pu, pv
            mse_u, mse_v = var * norm + miss2_u, var * norm + miss2_v
            continue
        du = math.pow(pu - ref_u, two) - var * diff
        dv = math.pow(pv - ref_v, two) - var * diff
        eu = var * norm + (0.0 if 0.0 > du else du) + miss2_u
        ev = var * norm + (0.0 if 0.0 > dv else dv) + miss2_v
        if eu < mse_u:
            best_u, mse_u = pu, eu
        if ev < mse_v:
            best_v, mse_v = pv, ev
    out[0], out[1] = best_u, best_v
    out[2], out[3] = k_sigma * math.sqrt(mse_u), k_sigma * math.sqrt(mse_v)


@kernel
def shift_tracks(flat: np.ndarray, m: int, history: int, window: int, min_samples: int,
                 max_ahead: float, var: float, k_sigma: float, t_from: float, t_to: float,
                 two: float) -> np.ndarray:
    """Each of ``m`` tracks moved from ``t_from`` to ``t_to`` (s).

    flat: per track, ``2 + 3 history`` values: observations held n, frame period s (0
    when unknown), the n observation times s oldest first (padded to ``history``), their
    positions u0, v0, u1, v1, ... px (padded to 2 ``history``); ``var``: the noise
    variance px^2. Returns (m, 4): per track 1 or 0 (it could say at both times), du, dv
    px, the error bound of v at ``t_to`` px.
    """
    out = np.zeros((m, 4))
    g = np.empty((3, window))
    a0 = np.empty(4)
    a1 = np.empty(4)
    ts = np.empty(window)
    uv = np.empty((window, 2))
    rec = 2 + 3 * history
    for j in range(m):
        base = j * rec
        n = int(flat[base])
        period = flat[base + 1]
        if n < min_samples or not period > 0.0:
            continue
        k = min(n, window)
        for i in range(k):  # newest first
            o = n - 1 - i
            ts[i] = flat[base + 2 + o]
            uv[i, 0] = flat[base + 2 + history + 2 * o]
            uv[i, 1] = flat[base + 3 + history + 2 * o]
        tn, t_old = ts[0], ts[k - 1]
        if (t_from - tn > max_ahead * period or t_to - tn > max_ahead * period
                or t_from < t_old - SAME_T or t_to < t_old - SAME_T):
            continue
        _at(ts[:k], uv[:k], k, period, t_from, var, k_sigma, two, g[:, :k], a0)
        _at(ts[:k], uv[:k], k, period, t_to, var, k_sigma, two, g[:, :k], a1)
        out[j, 0] = 1.0
        out[j, 1], out[j, 2], out[j, 3] = a1[0] - a0[0], a1[1] - a0[1], a1[3]
    return out


def warm_up() -> None:
    """Compile (or load from the cache) :func:`shift_tracks` with the types it is called with."""
    t = [0.0, 0.1, 0.2, 0.3, 0.4]
    uv = [0.0, 0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 2.5, 0.0, 3.5]
    shift_tracks(np.array([5.0, 0.1] + t + uv), 1, 5, 5, 3, 1.5, 0.0225, 2.0, 0.42, 0.45, 2.0)

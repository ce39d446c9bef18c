"""The offset estimator's compiled loops (handrecon.stereo.offset_kernels) against the
numpy code they replaced, written out here as the oracle: bit for bit on random series
(several markers, noise, a wrong observation, a gap), so that the estimate does not move."""

import numpy as np
import pytest

from handrecon.stereo import offset_kernels as K

# ------------------------------------------------------------------ the numpy oracle


def np_motion(rt, ry, rid, min_speed):
    same = np.diff(rid) == 0
    gaps = np.diff(rt)
    moving = same & (np.abs(np.diff(ry)) >= min_speed * gaps)
    gaps = gaps[same & (gaps > 0)]
    return int(moving.sum()), (float(np.median(gaps)) if gaps.size else float("nan"))


def np_consistent(rt, ry, rid, noise_px):
    keep = np.ones(len(rt), bool)
    for _ in range(2):
        idx = np.flatnonzero(keep)
        n = len(idx)
        if n < 9:
            break
        t, y, g = rt[idx], ry[idx], rid[idx]
        i = np.arange(2, n - 2)
        nb = np.stack([i - 2, i - 1, i + 1, i + 2])
        same = (g[nb] == g[i]).all(0)
        if same.sum() < 8:
            break
        xs, ys, x = t[nb], y[nb], t[i]
        w = np.ones((4, len(i)))
        for a in range(4):
            for b in range(4):
                if a != b:
                    w[a] *= (x - xs[b]) / np.where(same, xs[a] - xs[b], 1.0)
        r = np.zeros(n)
        r[i] = np.where(same, np.abs(y[i] - (w * ys).sum(0)), 0.0)
        scale = max(noise_px, 1.4826 * float(np.median(r[i][same])))
        peak = np.zeros(n, bool)
        peak[2:-2] = ((r[2:-2] >= r[1:-3]) & (r[2:-2] >= r[3:-1])
                      & (r[2:-2] >= r[:-4]) & (r[2:-2] >= r[4:]))
        bad = peak & (r > 6.0 * scale)
        if not bad.any():
            break
        keep[idx[bad]] = False
    return keep


def np_pieces(rt, ry, rid, period):
    n = len(rt)
    ok, coef = np.zeros(n, bool), np.zeros((7, n))
    i = np.arange(1, n - 2)
    xs = np.stack([rt[i - 1], rt[i], rt[i + 1], rt[i + 2]])
    ys = np.stack([ry[i - 1], ry[i], ry[i + 1], ry[i + 2]])
    d = np.diff(xs, axis=0)
    good = (rid[i - 1] == rid[i + 2]) & (d.max(0) <= 2.2 * period) & (d.min(0) > 0)
    d = np.where(good, d, 1.0)
    x0, x1, x2, x3 = xs
    d01, d12, d23 = (ys[1] - ys[0]) / d[0], (ys[2] - ys[1]) / d[1], (ys[3] - ys[2]) / d[2]
    d012 = (d12 - d01) / np.where(good, x2 - x0, 1.0)
    d123 = (d23 - d12) / np.where(good, x3 - x1, 1.0)
    d0123 = (d123 - d012) / np.where(good, x3 - x0, 1.0)
    ok[i] = good
    coef[:, i] = np.stack([x0, x1, x2, ys[0], d01, d012, d0123])
    return ok, coef


def np_interp(rt, ok, coef, x, sid):
    xg = x + 100.0 * sid
    j = np.clip(np.searchsorted(rt, xg, side="right") - 1, 0, len(rt) - 1)
    x0, x1, x2, y0, d01, d012, d0123 = coef[:, j]
    a, b, c = xg - x0, xg - x1, xg - x2
    val = y0 + d01 * a + d012 * a * b + d0123 * a * b * c
    der = d01 + d012 * (a + b) + d0123 * (b * c + a * c + a * b)
    return val, der, ok[j]


def np_grid_cost(R, lt, ly, lid, grid, n_series):
    val, _, valid = np_interp(*R, lt[None, :] - grid[:, None], lid)
    use = valid.all(0)
    res = ly[None, use] - val[:, use]
    sid = lid[use]
    cost = np.zeros(len(grid))
    for k in range(n_series):
        m = sid == k
        if m.any():
            r = res[:, m] - np.median(res[:, m], axis=1, keepdims=True)
            cost += np.minimum(r ** 2, 9.0).sum(1)
    return cost, int(use.sum())


def np_group_median(values, groups, n, mask):
    v, g = values[mask], groups[mask]
    v = v[np.lexsort((v, g))]
    counts = np.bincount(g, minlength=n)
    starts = np.cumsum(counts) - counts
    lo = np.clip(starts + (counts - 1) // 2, 0, max(len(v) - 1, 0))
    hi = np.clip(starts + counts // 2, 0, max(len(v) - 1, 0))
    return np.where(counts > 0, 0.5 * (v[lo] + v[hi]), np.nan)


def np_gn_terms(R, lt, ly, lid, n_series, theta, it, keep, scale, noise_px):
    """theta and keep updated in place like the kernel's; returns (J, J.T * w, w, r, scale)."""
    x = lt - theta[0] - theta[1] * lt
    val, der, valid = np_interp(*R, x, lid)
    r = ly - val
    if it == 0:
        theta[2:] = np.nan_to_num(np_group_median(r, lid, n_series, valid))
    r = r - theta[2:][lid]
    if it < 2:
        m = valid & keep[lid]
        scale = max(noise_px, 1.4826 * float(np.median(np.abs(r[m if m.any() else valid]))))
    if it == 0:
        keep[:] = np_group_median(np.abs(r), lid, n_series, valid) <= 4.0 * scale
    u = r / (4.685 * scale)
    w = np.where(valid & keep[lid] & (np.abs(u) < 1.0), (1.0 - u ** 2) ** 2, 0.0)
    onehot = np.zeros((len(lt), n_series))
    onehot[np.arange(len(lt)), lid] = 1.0
    J = np.empty((len(lt), 2 + n_series))
    J[:, 0], J[:, 1], J[:, 2:] = der, der * lt, -onehot
    return J, J.T * w, w, np.where(valid, r, 0.0), scale


# ------------------------------------------------------------------ random series


def _series(seed):
    """Right observations and left rows of a few markers over ~3 s: sinusoid rows,
    jittered frame times, noise, one wrong observation, one series with a gap."""
    rng = np.random.default_rng(seed)
    n_series = int(rng.integers(1, 6))
    rt, ry, rid, lt, ly, lid = [], [], [], [], [], []
    offset = rng.uniform(-0.015, 0.015)
    for k in range(n_series):
        amp, hz, ph = rng.uniform(5, 80), rng.uniform(0.3, 3), rng.uniform(0, 6)
        n = int(rng.integers(6, 90))
        t = -3.0 + np.cumsum(rng.uniform(0.8, 1.2, n) / 30.0)
        if k == 1 and n > 20:
            t[n // 2:] += 0.2  # a gap: no cubic across it
        y = amp * np.sin(2 * np.pi * hz * t + ph) + rng.normal(0, 0.15, n)
        if n > 10:
            y[n // 3] += rng.choice([-1, 1]) * rng.uniform(3, 20)
        rt.append(t + 100.0 * k)
        ry.append(y)
        rid.append(np.full(n, k))
        tl = t[1:-1] + rng.uniform(-0.01, 0.01, n - 2)
        lt.append(tl)
        ly.append(amp * np.sin(2 * np.pi * hz * (tl + offset) + ph) + rng.normal(0, 0.15, n - 2) + 0.3 * k)
        lid.append(np.full(n - 2, k))
    cat = np.concatenate
    return cat(rt), cat(ry), cat(rid), cat(lt), cat(ly), cat(lid), n_series


SEEDS = range(40)


def _same(a, b):
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


@pytest.mark.parametrize("seed", SEEDS)
def test_motion_consistency_and_pieces_equal_numpy(seed):
    rt, ry, rid, *_ = _series(seed)
    moving, period = K.motion(rt, ry, rid, 30.0)
    want = np_motion(rt, ry, rid, 30.0)
    assert moving == want[0] and _same(period, want[1])
    keep = np.empty(len(rt), bool)
    K.consistent(rt, ry, rid, 0.1, keep)
    assert _same(keep, np_consistent(rt, ry, rid, 0.1))
    ok, coef = np.empty(len(rt), bool), np.empty((7, len(rt)))
    K.pieces(rt, ry, rid, period, ok, coef)
    ok0, coef0 = np_pieces(rt, ry, rid, period)
    assert _same(ok, ok0) and _same(coef, coef0)


@pytest.mark.parametrize("seed", SEEDS)
def test_grid_cost_and_gauss_newton_terms_equal_numpy(seed):
    rt, ry, rid, lt, ly, lid, n_series = _series(seed)
    R = (rt,) + np_pieces(rt, ry, rid, 1 / 30.0)
    grid = np.arange(-0.05, 0.05 + 1e-9, 2e-3)
    cost = np.empty(len(grid))
    used = K.grid_cost(*R, lt, ly, lid, grid, n_series, cost)
    cost0, used0 = np_grid_cost(R, lt, ly, lid, grid, n_series)
    assert used == used0 and _same(cost, cost0)

    p = 2 + n_series
    theta, theta0 = np.zeros(p), np.zeros(p)
    theta[0] = theta0[0] = 0.004
    keep, keep0 = np.ones(n_series, bool), np.ones(n_series, bool)
    scale = scale0 = 0.0
    J, JW, w, r = np.empty((len(lt), p)), np.empty((len(lt), p)), np.empty(len(lt)), np.empty(len(lt))
    for it in range(3):
        n_valid, scale = K.gn_terms(*R, lt, ly, lid, theta, it, keep, scale, 0.1, 0, J, JW, w, r)
        J0, JW0, w0, r0, scale0 = np_gn_terms(R, lt, ly, lid, n_series, theta0, it, keep0, scale0, 0.1)
        assert n_valid == int(np_interp(*R, lt - theta0[0] - theta0[1] * lt, lid)[2].sum())
        assert _same(theta, theta0) and _same(keep, keep0) and scale == scale0
        assert _same(J, J0) and _same(JW.T, JW0) and _same(w, w0) and _same(r, r0)
        theta[0] -= 0.001  # another start for the next step
        theta0[0] -= 0.001


def test_gauss_newton_terms_stop_short_without_enough_valid_rows():
    rt, ry, rid, lt, ly, lid, n_series = _series(3)
    R = (rt,) + np_pieces(rt, ry, rid, 1 / 30.0)
    p = 2 + n_series
    n = len(lt)
    n_valid, scale = K.gn_terms(*R, lt, ly, lid, np.zeros(p), 0, np.ones(n_series, bool), 0.25, 0.1,
                                n + 1, np.empty((n, p)), np.empty((n, p)), np.empty(n), np.empty(n))
    assert n_valid <= n and scale == 0.25


def test_the_median_is_numpys_on_any_order_and_with_ties():
    # The selection the kernels take medians with, against np.median: odd and even
    # counts, ties (rounded values), sorted and reversed input, the prefix a[:n] only.
    rng = np.random.default_rng(17)
    for trial in range(3000):
        n = int(rng.integers(1, 400))
        a = rng.normal(0, 3, n + 5)
        if trial % 3 == 0:
            a = np.round(a, 1)  # many equal values
        if trial % 7 == 1:
            a[:n] = np.sort(a[:n])[::-1] if trial % 2 else np.sort(a[:n])
        want = float(np.median(a[:n]))
        work = a.copy()
        assert K._median(work, n) == want
        assert np.array_equal(np.sort(work[:n]), np.sort(a[:n]))  # only reordered

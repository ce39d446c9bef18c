"""The kernels' CPython-exact float math: compared bit for bit with CPython itself."""

import math

import numba
import numpy as np

from handrecon.hand.pymath import py_hypot, py_pow


@numba.njit
def _hypots(x, y, out):
    for i in range(x.size):
        out[i] = py_hypot(x[i], y[i])


@numba.njit
def _pows(x, y, out):
    for i in range(x.size):
        out[i] = py_pow(x[i], y[i])


def test_hypot_is_cpythons_to_the_last_bit():
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.normal(0, s, 20000) for s in (1e-3, 1.0, 3.0, 500.0)])
    y = np.concatenate([rng.normal(0, s, 20000) for s in (1e-3, 1e-4, 3.0, 500.0)])
    special = [(0.0, 0.0), (-0.0, 3.0), (3.0, 4.0), (1e-310, 2e-310), (5e-324, 0.0), (1e308, 1e308),
               (math.inf, math.nan), (math.nan, 1.0), (-math.inf, 2.0)]
    x = np.concatenate([x, [a for a, _ in special]])
    y = np.concatenate([y, [b for _, b in special]])
    out = np.empty_like(x)
    _hypots(x, y, out)
    want = np.array([math.hypot(a, b) for a, b in zip(x.tolist(), y.tolist())])
    # glibc's hypot (what a compiled math.hypot calls) differs from CPython's in ~1 pair in 200
    assert np.array_equal(out, want, equal_nan=True)


def test_pow_is_pythons_float_power():
    rng = np.random.default_rng(8)
    x = rng.normal(0, 2, 30000)
    y = rng.choice([2.0, 3.0, 0.5, -1.0, 2.5], x.size)
    x[y == 0.5] = np.abs(x[y == 0.5])
    x[y == 2.5] = np.abs(x[y == 2.5])
    out = np.empty_like(x)
    _pows(x, y, out)
    want = np.array([a ** b for a, b in zip(x.tolist(), y.tolist())])
    # x ** 2.0 is glibc's pow(x, 2), not always the correctly rounded x * x
    assert np.array_equal(out, want)

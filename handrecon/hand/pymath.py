"""CPython's own float math, for compiled kernels that must give the bits Python gives.

Why: the hand's IK and the palm's residuals moved from Python floats to compiled loops
(:mod:`handrecon.core.jit`) must return exactly what the Python code returned (the points
files of recorded takes stay the same). Two of Python's operations are not what a compiled
``math`` call gives:

* ``math.hypot(x, y)``: CPython does not call the C library's ``hypot``; it scales by a power
  of two, squares exactly and sums in doubled precision, then corrects the square root once
  (``vector_norm`` in CPython's mathmodule.c). glibc's ``hypot`` differs from it in the last
  bit for about one pair in 200. :func:`py_hypot` is that algorithm.
* ``x ** y`` on floats: CPython calls the C library's ``pow``, whose ``pow(x, 2.0)`` is not
  always the correctly rounded ``x * x`` (about one in 1,200). A compiled ``x ** 2`` becomes
  ``x * x``, and LLVM rewrites a call of ``pow`` with a constant exponent the same way, so
  :func:`py_pow` calls glibc's ``pow`` under its other name, ``powf64``, which LLVM does not
  know and leaves alone.

Everything else the kernels use (``+ - * /``, ``sqrt``, ``sin``, ``cos``, ``atan2``, ``acos``)
gives the same bits compiled as in Python: the same IEEE operations or the same libm calls.
"""

from __future__ import annotations

import math

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from handrecon.core.jit import kernel

_VELTKAMP = 134217729.0  # 2**27 + 1: splits a double into two halves of 26 bits
_DBL_MIN = 2.2250738585072014e-308


@intrinsic
def py_pow(typingctx, x, y):
    """``x ** y`` for floats exactly as CPython computes it: the C library's pow."""
    sig = types.float64(types.float64, types.float64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType(), ir.DoubleType()])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "powf64")
        return builder.call(fn, args)

    return sig, codegen


@kernel
def _square_exact(x: float) -> tuple[float, float]:
    """(hi, lo) with hi = fl(x * x) and hi + lo = x * x exactly (Dekker's product)."""
    z = x * x
    t = x * _VELTKAMP
    hi = t - (t - x)
    lo = x - hi
    return z, (((hi * hi - z) + hi * lo) + lo * hi) + lo * lo


@kernel
def _norm2(ax: float, ay: float, m: float) -> float:
    """CPython's vector_norm of (ax, ay) >= 0 with m = max(ax, ay) > 0, both normal."""
    scale = math.ldexp(1.0, -math.frexp(m)[1])  # lossless: m * scale in [0.5, 1)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for v in (ax * scale, ay * scale):
        hi, lo = _square_exact(v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _square_exact(h)
    hi, lo = -hi, -lo  # the product -h * h
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)  # the square root's differential correction
    return h / scale


@kernel
def py_hypot(x: float, y: float) -> float:
    """``math.hypot(x, y)`` exactly as CPython 3.8-3.12 computes it (see the module docstring)."""
    ax = abs(x)
    ay = abs(y)
    m = 0.0
    if ax > m:
        m = ax
    if ay > m:
        m = ay
    if math.isinf(m):
        return m
    if math.isnan(ax) or math.isnan(ay):
        return math.nan
    if m == 0.0:
        return m
    if math.frexp(m)[1] < -1023:
        # Subnormal: ldexp(1, -e) would overflow; scale up first, as CPython does.
        return _DBL_MIN * _norm2(ax / _DBL_MIN, ay / _DBL_MIN, m / _DBL_MIN)
    return _norm2(ax, ay, m)


@kernel
def py_max(a: float, b: float) -> float:
    """Python's ``max(a, b)``: the first unless the second is strictly greater."""
    return b if b > a else a


@kernel
def py_min(a: float, b: float) -> float:
    """Python's ``min(a, b)``: the first unless the second is strictly smaller."""
    return b if b < a else a

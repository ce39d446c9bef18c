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

Python's ``max(a, b)`` / ``min(a, b)`` keep the first of equals: the kernels write them as
``b if b > a else a`` / ``b if b < a else a``. Everything else the kernels use (``+ - * /``,
``sqrt``, ``sin``, ``cos``, ``atan2``, ``acos``) gives the same bits compiled as in Python: the
same IEEE operations or the same libm calls.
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
def py_hypot(x: float, y: float) -> float:
    """``math.hypot(x, y)`` exactly as CPython 3.8-3.12 computes it (``vector_norm``): scaled
    by a power of two, squared exactly (Dekker's product, the hi + lo pairs below), summed
    in doubled precision, the square root corrected once."""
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
    post = 1.0
    if math.frexp(m)[1] < -1023:
        # Subnormal: ldexp(1, -e) would overflow; scaled up first, as CPython does.
        ax, ay, m, post = ax / _DBL_MIN, ay / _DBL_MIN, m / _DBL_MIN, _DBL_MIN
    scale = math.ldexp(1.0, -math.frexp(m)[1])  # lossless: m * scale in [0.5, 1)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for v in (ax * scale, ay * scale):
        hi = v * v
        t = v * _VELTKAMP
        vh = t - (t - v)
        vl = v - vh
        lo = (((vh * vh - hi) + vh * vl) + vl * vh) + vl * vl
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi = h * h  # the product -h * h, exactly: -(hi + lo)
    t = h * _VELTKAMP
    vh = t - (t - h)
    vl = h - vh
    lo = (((vh * vh - hi) + vh * vl) + vl * vh) + vl * vl
    s = csum - hi
    frac2 += (csum - s) - hi
    csum = s
    frac1 -= lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)  # the square root's differential correction
    return post * (h / scale)

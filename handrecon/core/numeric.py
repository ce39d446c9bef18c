"""Small numeric helpers the per-frame code calls many times."""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np


def median(values: Iterable[float]) -> float:
    """Median of a handful of floats in plain Python: ``np.median`` costs ~30-50 us a call
    (and its first call imports ``numpy.ma``, ~17 ms), which per-frame code pays many
    times. Raises ValueError on no values."""
    o = sorted(map(float, values))  # map: a generator costs ~1 us more on a handful
    if not o:
        raise ValueError("median of no values")
    m = len(o) // 2
    return o[m] if len(o) % 2 else 0.5 * (o[m - 1] + o[m])


def median_point(points: Sequence) -> np.ndarray:
    """Per-coordinate median of a few (D,) points, as ``np.median(points, axis=0)``
    without numpy's per-call cost."""
    rows = [np.asarray(p, float).tolist() for p in points]
    return np.array([median(r[k] for r in rows) for k in range(len(rows[0]))])


def floats3(v) -> tuple[float, float, float]:
    """(x, y, z) as Python floats from any 3-vector (array, list, tuple); raises TypeError or
    ValueError when ``v`` is not one, exactly as unpacking ``float(c) for c in v`` would."""
    if type(v) is np.ndarray and v.ndim == 1 and v.dtype.kind in "fi":
        v = v.tolist()  # Python floats: much cheaper to unpack than numpy scalars
    x, y, z = v
    return float(x), float(y), float(z)

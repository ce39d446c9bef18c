"""Candidate pairs of one marker across the two views, and their 3D points.

A ball seen in both rectified views lies on one row in both; its disparity puts it in
front of the rig; the disparity through Q gives its 3D point (:mod:`.reproject`). Every
left candidate is paired with every right candidate that meets those two facts: which
pair, if any, is the marker is for the hand to judge (:mod:`handrecon.tracking.label`),
not for the pairing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handrecon.stereo.reproject import triangulate_rows


@dataclass(slots=True)
class Pair:
    """One left/right candidate pair: indices ``li``/``ri`` into the candidate lists,
    rectified centres uv_left/uv_right (x, y) px, row_error |y_l - y_r| px, disparity
    x_l - x_r px (signed as the rig gives it), xyz (3,) mm in the left camera frame, and
    depth Z mm in the rectified frame (what the disparity measures)."""

    li: int
    ri: int
    uv_left: tuple[float, float]
    uv_right: tuple[float, float]
    row_error: float
    disparity: float
    xyz: np.ndarray
    depth: float


def pair_candidates(left: np.ndarray, right: np.ndarray, Q: np.ndarray, R1: np.ndarray, row_tol: float,
                    sign: float = 1.0, extra: float = 0.0) -> list[Pair]:
    """All pairs of left (N, 2) and right (M, 2) rectified px whose rows agree within
    ``row_tol`` (+ ``extra``) px and whose disparity has the sign ``sign`` of a point in
    front of the rig, each triangulated (NaN rows never pair)."""
    return pair_groups([(left, right, extra)], Q, R1, row_tol, sign)[0]


def pair_groups(groups: list[tuple], Q: np.ndarray, R1: np.ndarray, row_tol: float,
                sign: float = 1.0) -> list[list[Pair]]:
    """:func:`pair_candidates` for several markers at once (one triangulation for all:
    per call, numpy's overhead exceeds the arithmetic of a handful of points). A group is
    (left, right) or (left, right, extra): left (N, 2) and right (M, 2) rectified px, as
    arrays or as lists of [x, y]; ``extra`` px is added to its row tolerance (the error
    bound of right observations moved in time)."""
    combos: list[tuple[int, int, int, float, float, float, float, float]] = []
    rows: list[float] = []  # x_l, y_l, x_r, y_r of each pair, flat
    for g, group in enumerate(groups):
        tol = row_tol + (group[2] if len(group) > 2 else 0.0)
        R = _rows(group[1])
        for i, (xl, yl) in enumerate(_rows(group[0])):
            for j, (xr, yr) in enumerate(R):
                dy = abs(yl - yr)
                if dy <= tol and (xl - xr) * sign > 0:  # NaN fails both
                    combos.append((g, i, j, xl, yl, xr, yr, dy))
                    rows += (xl, yl, xr, yr)
    out: list[list[Pair]] = [[] for _ in groups]
    if not combos:
        return out
    tri = triangulate_rows(np.fromiter(rows, np.float64, len(rows)), Q, R1)
    xyz = tri[:, :3]
    for k, (g, i, j, xl, yl, xr, yr, dy), (_, _, _, rect_z, ok) in zip(range(len(combos)), combos, tri.tolist()):
        if ok:
            out[g].append(Pair(i, j, (xl, yl), (xr, yr), dy, xl - xr, xyz[k], rect_z))
    return out


def _rows(points) -> list:
    """(N, 2) px as a list of [x, y] Python floats (a list of pairs passes as it is)."""
    if type(points) is list:
        return points
    return np.asarray(points, np.float64).reshape(-1, 2).tolist()


def depth_error(depth: float, focal: float, baseline: float, disparity_px: float = 1.0) -> float:
    """mm of depth that ``disparity_px`` of disparity error makes at ``depth`` mm
    (Z = f b / d, so dZ = Z^2 / (f b) dd): ~5 mm per px at 45 cm for f = 600 px, b = 70 mm."""
    return depth * depth / max(focal * baseline, 1e-9) * disparity_px

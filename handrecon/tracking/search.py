"""Finding a marker its windows did not hold: bounded search regions, and the start-up.

A lost marker is searched for only where it can be: the projection into each view of its
finger's reachable set (:meth:`handrecon.hand.reach.HandReach.region_points`), cut down to
where it can have moved since it was last tracked. Before the start pose gives the bases,
the set is a ball around its prediction, or around the other markers for one never seen.
With no marker held at all (the first frame) the whole image is searched and the start
pose's layout (:mod:`handrecon.markers.layout`) picks the five.
"""

from __future__ import annotations

import numpy as np

from handrecon.core.jit import kernel
from handrecon.core.numeric import median_point
from handrecon.markers.detect import Blob, clip_box
from handrecon.markers.look import warm_up as look_warm_up
from handrecon.markers.search import Candidate
from handrecon.markers.search import warm_up as marker_search_warm_up
from handrecon.stereo.rectify import Rectifier
from handrecon.tracking.projection import RawProjector
from handrecon.tracking.state import MarkerTrack, TrackerConfig

Box = tuple[int, int, int, int]  # x, y, w, h px
_GRID_STEP_MM = 25.0  # about the spacing of the reachable set's grid (hand/reach.py)


def _ball_cells(n: int) -> np.ndarray:
    """(K, 3) indices into an ``n``-point axis of the cells of an n x n x n grid over
    [-1, 1]^3 that lie within the unit ball: the same cells lie within any ball its grid
    spans (the grid scales with the ball; the test's 1e-4 slack outweighs rounding)."""
    g = np.linspace(-1.0, 1.0, n)
    idx = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return idx[(g[idx] ** 2).sum(axis=1) <= 1.0001]


_BALL_CELLS = _ball_cells(5)


_BALL_GRIDS: dict[float, np.ndarray] = {}  # by radius: a lost marker's gate takes a few values


def _ball_grid(radius: float) -> np.ndarray:
    """(K, 3) mm: a 5 x 5 x 5 grid spanning a ball of ``radius`` about the origin."""
    grid = _BALL_GRIDS.get(radius)
    if grid is None:
        if len(_BALL_GRIDS) > 64:
            _BALL_GRIDS.clear()
        grid = _BALL_GRIDS[radius] = np.linspace(-radius, radius, 5)[_BALL_CELLS]
    return grid


def _ball(centre: np.ndarray, radius: float) -> np.ndarray:
    """(K, 3) mm: a 5 x 5 x 5 grid spanning a ball, for projecting a search region."""
    return centre + _ball_grid(radius)


@kernel
def _near_with_ball(reach: np.ndarray, pred: np.ndarray, gate: float,
                    grid: np.ndarray) -> np.ndarray:  # pragma: no cover (compiled)
    """The rows of ``reach`` (N, 3) mm within ``gate`` mm of ``pred`` (3,) (numpy's norm:
    the same squares, sums and square root), then ``pred`` + each row of ``grid`` (K, 3);
    (0, 3) when no row is within it. One pass instead of the norm, mask, vstack and add."""
    n, kb = reach.shape[0], grid.shape[0]
    out = np.empty((n + kb, 3))
    k = 0
    for i in range(n):
        dx, dy, dz = reach[i, 0] - pred[0], reach[i, 1] - pred[1], reach[i, 2] - pred[2]
        if np.sqrt(dx * dx + dy * dy + dz * dz) <= gate:
            out[k, 0], out[k, 1], out[k, 2] = reach[i, 0], reach[i, 1], reach[i, 2]
            k += 1
    if k == 0:
        return out[:0]
    for j in range(kb):
        out[k + j, 0], out[k + j, 1], out[k + j, 2] = pred[0] + grid[j, 0], pred[1] + grid[j, 1], pred[2] + grid[j, 2]
    return out[:k + kb]


def region_points(track: MarkerTrack, reach_points: np.ndarray | None, others: list[np.ndarray],
                  cfg: TrackerConfig) -> np.ndarray | None:
    """(K, 3) mm, left camera frame: where ``track``'s marker can be this frame, or None
    for anywhere. reach_points: its finger's reachable set (None before the start pose);
    others: positions of markers held this frame."""
    pred = track.predicted() if track.seen else None
    if pred is not None:
        gate = cfg.motion_gate(track.since + 1)
        if reach_points is not None:
            # The set's points within the gate of the prediction; a cut-down set thinner
            # than its grid would miss what lies between the grid's points: the
            # prediction's own ball, a grid step across, covers that.
            near = _near_with_ball(np.ascontiguousarray(reach_points, np.float64), np.asarray(pred, np.float64),
                                   float(gate), _ball_grid(min(gate, _GRID_STEP_MM)))
            return near if len(near) else reach_points
        return _ball(pred, gate)
    if reach_points is not None:
        return reach_points
    if len(others) >= 2:
        return _ball(median_point(others), cfg.hand_span_mm)
    return None


def project_region(points: np.ndarray, rect: Rectifier | RawProjector, size: tuple[int, int], pad_px: float
                   ) -> tuple[Box | None, Box | None]:
    """The boxes (x, y, w, h) raw px that ``points`` (K, 3) mm project into, in the left
    and the right view (``rect.project``), grown by ``pad_px`` (a blob around a centre on
    the edge); None for a view where nothing projects inside the image."""
    H, W = size
    out = []
    ext = np.empty(4)
    for uv in rect.project(points):
        if not _extent(uv, ext):
            out.append(None)
            continue
        lo_x, lo_y, hi_x, hi_y = ext.tolist()
        x0, y0, x1, y1 = clip_box(lo_x - pad_px, lo_y - pad_px, hi_x + pad_px + 1, hi_y + pad_px + 1, W, H)
        out.append((x0, y0, x1 - x0, y1 - y0) if x1 - x0 >= 4 and y1 - y0 >= 4 else None)
    return out[0], out[1]


@kernel
def _extent(uv: np.ndarray, out: np.ndarray) -> bool:  # pragma: no cover (compiled)
    """The least and largest x and y of the finite rows of ``uv`` (N, 2) px into ``out``
    (4,); False when no row is finite (the numpy calls it replaces cost ~20 us a view)."""
    any_ = False
    for i in range(uv.shape[0]):
        x, y = uv[i, 0], uv[i, 1]
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        if not any_:
            out[0], out[1], out[2], out[3] = x, y, x, y
            any_ = True
        else:
            out[0], out[1], out[2], out[3] = min(out[0], x), min(out[1], y), max(out[2], x), max(out[3], y)
    return any_


def warm_up() -> None:
    """Compile, or load from the cache, the kernels of a search beyond the windows: the
    region's extent, the one-plane gate (:mod:`handrecon.markers.search`) and the look's
    bound (:mod:`handrecon.markers.look`), with the array types they get."""
    _extent(np.zeros((1, 2)), np.empty(4))
    _near_with_ball(np.zeros((2, 3)), np.zeros(3), 1.0, np.zeros((2, 3)))
    marker_search_warm_up()
    look_warm_up()


def rectified(cands: list[Candidate], rect_fn) -> np.ndarray:
    """(N, 2) rectified px of the candidates' centroids (one call for all of them)."""
    if not cands:
        return np.zeros((0, 2))
    return rect_fn(np.array([c.uv for c in cands], float))


def row_bands(left_rect: np.ndarray, box: Box, rect: Rectifier, size: tuple[int, int], pad_px: float,
              row_tol: float) -> Box | None:
    """The part of the right view's search box ``box`` (x, y, w, h) raw px that holds the
    epipolar rows of the left candidates (rectified (N, 2) px) within ``row_tol``: a ball
    seen in the left view is on its row in the right; None when that part is empty."""
    x, y, w, h = box
    if len(left_rect) == 0:
        return None
    ys = left_rect[:, 1]
    lo, hi = float(ys.min()) - row_tol, float(ys.max()) + row_tol
    # The rows' band mapped to raw px at the box's left and right edges (the lens bends it).
    xr = rect.right(np.array([[x, y], [x + w, y], [x, y + h], [x + w, y + h]], float))[:, 0]
    corners = np.array([[xr.min(), lo], [xr.max(), lo], [xr.min(), hi], [xr.max(), hi]])
    raw = rect.raw_right(corners)
    H, W = size
    y0 = max(y, int(raw[:, 1].min() - pad_px))
    y1 = min(y + h, int(np.ceil(raw[:, 1].max() + pad_px)) + 1)
    if y1 - y0 < 4:
        return None
    return (x, y0, w, y1 - y0)


def as_blob(c: Candidate) -> Blob:
    """A search candidate as a blob: its centroid, and the radius of its area."""
    uv = np.asarray(c.uv, float)
    return Blob(uv, (float(uv[0]), float(uv[1])), float(c.area), c.radius, tuple(int(v) for v in c.bbox),
                found_by="search")

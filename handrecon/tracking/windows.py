"""Where to look in each view this frame: the thesis's rectangles and each marker's window.

Per view (thesis 3.1.2.2, 4.1.3): the *inner rectangle* spans the predicted centres of the
markers that have a position; the *outer rectangle* is the inner one grown by 0-50 %
(more when markers move fast) plus a few marker radii, and bounds every window. Each
marker's window is a square of a few of its radii around its predicted centre: its own
image motion where the view measured it last frame, else the projection of its 3D
prediction (a marker coming back into one view reappears where the other view and its
depth put it).
"""

from __future__ import annotations

import math

from handrecon.markers.detect import ViewMarker, Window, clip_box
from handrecon.tracking.state import MarkerTrack, TrackerConfig, camera_distances


def _motion(tracks: list[MarkerTrack], view: int) -> list[tuple[ViewMarker, float, float, float, float]]:
    """Per marker with a position in ``view``: (its view marker, where the view expects it
    this frame (x, y) raw px, its speed px per frame, its radius px), in plain floats
    (numpy scalars cost ~10x)."""
    out = []
    for t in tracks:
        vm = t.views[view]
        uv = vm.uv
        if uv is not None:
            (ux, uy), (vx, vy) = uv.tolist(), vm.vel
            out.append((vm, ux + vx, uy + vy, math.hypot(vx, vy), vm.radius))
    return out


def outer_rectangle(act: list[tuple], size: tuple[int, int], cfg: TrackerConfig
                    ) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) raw px: the inner rectangle over the predicted centres of the
    markers' :func:`_motion` ``act`` grown by 0-``outer_max`` with speed plus a margin;
    None when no marker has a position."""
    if not act:
        return None
    H, W = size
    # One pass for the bounds, the top speed and radius (min and max as the builtins
    # pick them: the first of equal values).
    vm, x0, y0, speed, rmax = act[0]
    x1, y1, miss = x0, y0, vm.missing
    for vm, px, py, s, r in act[1:]:
        if px < x0:
            x0 = px
        elif px > x1:
            x1 = px
        if py < y0:
            y0 = py
        elif py > y1:
            y1 = py
        if s > speed:
            speed = s
        if r > rmax:
            rmax = r
        if vm.missing > miss:
            miss = vm.missing
    extent = max(x1 - x0, y1 - y0, 4 * rmax)
    grow = min(cfg.outer_max, 2.0 * speed / extent)
    gx, gy = 0.5 * grow * (x1 - x0), 0.5 * grow * (y1 - y0)
    m = cfg.search_scale * rmax + speed + 2 + (miss if miss < 4 else 4) * rmax
    return clip_box(x0 - gx - m, y0 - gy - m, x1 + gx + m + 1, y1 + gy + m + 1, W, H)


def view_windows(tracks: list[MarkerTrack], view: int, size: tuple[int, int], cfg: TrackerConfig) -> list[Window]:
    """Each marker's window in one view, for the markers with a position there."""
    act = _motion(tracks, view)
    outer = outer_rectangle(act, size, cfg)
    if outer is None:
        return []
    ox0, oy0, ox1, oy1 = outer
    out = []
    scale = cfg.search_scale
    for vm, px, py, speed, radius in act:
        half = (scale + (vm.missing if vm.missing < 2 else 2)) * radius + 0.25 * speed + 3
        # The square clipped to the outer rectangle (conditionals: ints, as max/min give).
        x0, y0, x1, y1 = int(px - half), int(py - half), int(px + half) + 2, int(py + half) + 2
        x0, y0 = (x0 if x0 > ox0 else ox0), (y0 if y0 > oy0 else oy0)
        x1, y1 = (x1 if x1 < ox1 else ox1), (y1 if y1 < oy1 else oy1)
        box = (x0, y0, x1, y1) if x1 - x0 >= 2 and y1 - y0 >= 2 else None
        out.append(Window(vm, box, (px, py)))
    return out


def expect_areas(tracks: list[MarkerTrack], focal: tuple[float, float], right_centre: tuple[float, float, float]
                 ) -> None:
    """Each view's expected disc area px of each marker at its predicted position, from
    its learnt size (what a blob is judged merged against; 0 where either is unknown).
    ``focal``: px per view; ``right_centre``: the right camera's centre, mm in the left
    camera frame."""
    pi = math.pi
    for t in tracks:
        left, right = t.views
        R0, R1 = t.radius_mm(0), t.radius_mm(1)
        pred = t.predicted_floats() if (R0 is not None or R1 is not None) and t.seen and t.state != "lost" else None
        if pred is None:
            left.expect_area = right.expect_area = 0.0
            continue
        d0, d1 = camera_distances(pred, right_centre)
        for vm, R, f, d in ((left, R0, focal[0], d0), (right, R1, focal[1], d1)):
            if R is None:
                vm.expect_area = 0.0
            else:
                r = f * R / max(d, 1.0)
                vm.expect_area = pi * r * r

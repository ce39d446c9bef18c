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
from handrecon.tracking.state import MarkerTrack, TrackerConfig


def _motion(vms: list[ViewMarker]) -> list[tuple[ViewMarker, float, float, float, float]]:
    """Per marker with a position: (its view marker, where the view expects it this
    frame (x, y) raw px, its speed px per frame, its radius px), in plain floats (numpy
    scalars cost ~10x)."""
    out = []
    for vm in vms:
        if vm.uv is None:
            continue
        (ux, uy), (vx, vy) = vm.uv.tolist(), vm.vel.tolist()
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
    xs = [a[1] for a in act]
    ys = [a[2] for a in act]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    speed = max(a[3] for a in act)
    rmax = max(a[4] for a in act)
    extent = max(x1 - x0, y1 - y0, 4 * rmax)
    grow = min(cfg.outer_max, 2.0 * speed / extent)
    gx, gy = 0.5 * grow * (x1 - x0), 0.5 * grow * (y1 - y0)
    m = cfg.search_scale * rmax + speed + 2 + max(min(a[0].missing, 4) for a in act) * rmax
    return clip_box(x0 - gx - m, y0 - gy - m, x1 + gx + m + 1, y1 + gy + m + 1, W, H)


def view_windows(tracks: list[MarkerTrack], view: int, size: tuple[int, int], cfg: TrackerConfig) -> list[Window]:
    """Each marker's window in one view, for the markers with a position there."""
    act = _motion([t.views[view] for t in tracks])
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

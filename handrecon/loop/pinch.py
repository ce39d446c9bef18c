"""Pinch events: the thumb's marker against each other fingertip's, with hysteresis.

The gap between two markers is the distance of their centres minus two marker radii (the
balls' surfaces; with the markers on the fingertips this is about the gap between the
finger pads). A pinch starts when the gap falls under ``start_mm`` and ends only when it
rises over ``end_mm``, so a gap hovering at one threshold does not flicker. Where either
marker is lost the state is held (a pinching thumb often hides the other marker) for at
most ``hold_s``, then the pinch ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from handrecon import FINGERS
from handrecon.core.errors import HandreconError
from handrecon.core.numeric import floats3

PINCH_FINGERS = tuple(f for f in FINGERS if f != "thumb")


@dataclass(frozen=True)
class PinchConfig:
    """start_mm / end_mm: gap thresholds (start < end); marker_radius_mm: the balls' radius;
    hold_s: how long a pinch outlasts a lost marker."""

    start_mm: float = 15.0
    end_mm: float = 25.0
    marker_radius_mm: float = 7.0
    hold_s: float = 0.5

    def __post_init__(self) -> None:
        vals = (self.start_mm, self.end_mm, self.marker_radius_mm, self.hold_s)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            raise HandreconError(f"pinch settings must be numbers, got {vals}")
        if not 0 <= self.start_mm < self.end_mm:
            raise HandreconError(f"pinch thresholds must be 0 <= start < end mm, got "
                                 f"{self.start_mm:g},{self.end_mm:g}")
        if self.marker_radius_mm < 0 or self.hold_s < 0:
            raise HandreconError("pinch marker radius and hold time must be >= 0")


def parse_pinch(text: str, marker_radius_mm: float = 7.0) -> PinchConfig | None:
    """``"START,END"`` (mm) -> PinchConfig; ``"off"`` -> None. One clear error otherwise."""
    if text.strip().lower() == "off":
        return None
    parts = text.split(",")
    try:
        start, end = (float(p) for p in parts)
    except ValueError:
        raise HandreconError(f"--pinch must be START,END in mm (e.g. 15,25) or off, got {text!r}") from None
    return PinchConfig(start_mm=start, end_mm=end, marker_radius_mm=marker_radius_mm)


@dataclass
class PinchState:
    """active: finger -> pinching; gap_mm: finger -> surface gap to the thumb (None when a
    marker is lost); started / ended: fingers whose pinch began / finished this frame."""

    active: dict[str, bool]
    gap_mm: dict[str, float | None]
    started: list[str] = field(default_factory=list)
    ended: list[str] = field(default_factory=list)


class PinchDetector:
    """Per-frame pinch state of index..little against the thumb.

    ``update(xyz, t)``: xyz finger -> (3,) mm marker centre or None; t seconds.
    """

    def __init__(self, config: PinchConfig | None = None) -> None:
        self.config = config or PinchConfig()
        self.active = dict.fromkeys(PINCH_FINGERS, False)
        self._unseen_since: dict[str, float | None] = dict.fromkeys(PINCH_FINGERS, None)

    def update(self, xyz: Mapping[str, np.ndarray | None], t: float) -> PinchState:
        c = self.config
        thumb = xyz.get("thumb")
        pts = [xyz.get(f) for f in PINCH_FINGERS]
        # Each gap's length is ``np.linalg.norm``'s own: the square root of the offset's dot
        # product with itself as numpy takes it (BLAS's dot, whose rounding a sum of squares
        # in Python would not repeat). The offsets are Python float differences (IEEE's, as
        # numpy's subtraction), made into one array: the fewest numpy calls a frame, which
        # is what a frame's pinch costs once the tracker's work has left the caches cold.
        lengths = None
        if thumb is not None:
            tx, ty, tz = floats3(thumb)
            offsets = []
            for p in pts:
                if p is not None:
                    x, y, z = floats3(p)
                    offsets.append((x - tx, y - ty, z - tz))
            if offsets:
                lengths = iter([d.dot(d) for d in np.array(offsets)])
        active, gaps, started, ended = {}, {}, [], []
        unseen = self._unseen_since
        for f, p in zip(PINCH_FINGERS, pts):
            was = self.active[f]
            if lengths is None or p is None:
                gaps[f] = None
                since = unseen[f]
                if since is None:
                    unseen[f] = since = t
                now = was and (t - since) <= c.hold_s
            else:
                unseen[f] = None
                gap = math.sqrt(next(lengths)) - 2.0 * c.marker_radius_mm
                gaps[f] = gap
                now = gap < c.start_mm or (was and gap <= c.end_mm)
            if now and not was:
                started.append(f)
            elif was and not now:
                ended.append(f)
            self.active[f] = now
            active[f] = now
        return PinchState(active, gaps, started, ended)


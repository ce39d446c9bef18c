"""The tracker's records: its settings, each marker's state between frames, and what it
reports per marker each frame."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from handrecon.hand.reach import ReachConfig
from handrecon.markers.detect import DetectConfig, ViewMarker

STATES = ("tracked", "predicted", "lost")


@dataclass
class TrackerConfig:
    """Tracking settings (px, mm and frames as named).

    row_tol: rectified rows of one ball agree within this (px); search_scale: window
    half-size in marker radii; outer_max: the thesis's outer rectangle grows by at most
    this fraction with marker speed; lost_after: frames predicted before ``lost``.
    motion_mm / motion_per_frame_mm: how far (mm) a marker may be from its prediction one
    frame after it was last tracked, and how much more per further frame (a fingertip at
    1 m/s moves 33 mm a frame at 30 fps; a constant-velocity prediction is off by its
    acceleration, a few mm a frame); size_tol: how far (|log|) a ball's limb radius may be
    from the one its learnt size gives at its depth (the limb is measured to ~0.2 px of a
    10 px radius; a ball 10 % nearer looks 10 % larger).
    """

    row_tol: float = 2.5
    search_scale: float = 1.7
    outer_max: float = 0.5
    lost_after: int = 12
    velocity_alpha: float = 0.7
    motion_mm: float = 25.0
    motion_per_frame_mm: float = 20.0
    size_tol: float = 0.12
    # Before the hand model knows the bases: every fingertip lies within this of the
    # median of the others (a spread adult hand is ~200 mm from thumb tip to little tip;
    # Pipeline sets it from the hand model's phalanges).
    hand_span_mm: float = 200.0
    # ... and at about their depth (the thumb's tip leans ~25 mm towards the cameras).
    start_depth_mm: float = 60.0
    # A marker never seen yet, with a seed in the colour model (its pixel in the tuning
    # frame, moved as the markers already found moved), lies within this many of its radii
    # of that place (the start pose's layout; fingers are about three radii apart).
    seed_radii: float = 4.0
    # ... and its image radius is within this factor of the held markers' (the markers are
    # balls of one kind, and the start pose holds them at about one depth).
    same_kind: float = 1.5
    detect: DetectConfig = field(default_factory=DetectConfig)
    reach: ReachConfig = field(default_factory=ReachConfig)

    def motion_gate(self, frames: int) -> float:
        """mm a marker may lie from its prediction ``frames`` frames after it was tracked."""
        return self.motion_mm + self.motion_per_frame_mm * max(0, frames - 1)


@dataclass(slots=True)
class MarkerTrack:
    """One marker between frames: its 3D state (mm, left camera frame), each view's window
    following (:class:`handrecon.markers.detect.ViewMarker`) and its learnt size.

    xyz: last position (measured, or predicted while not tracked); vel: mm per frame, three
    floats (its views' ``ViewMarker.vel``, px per frame, are two floats likewise);
    since: frames since it was last tracked (0 this frame); seen: it was ever tracked;
    size: per view, recent r_px * distance / f samples (its radius in mm as each camera
    measures it: one ball has one size at one depth).
    """

    name: str
    views: tuple[ViewMarker, ViewMarker]
    state: str = "lost"
    xyz: np.ndarray | None = None
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    since: int = 10**6
    unseen: int = 10**6  # frames since either view last measured it
    seen: bool = False
    streak: int = 0  # frames tracked in a row
    size: tuple[deque, deque] = field(default_factory=lambda: (deque(maxlen=15), deque(maxlen=15)))
    _radius: list = field(default_factory=lambda: [None, None])  # radius_mm per view, kept until a new sample

    def learn_radius(self, view: int, radius_mm: float) -> None:
        """One more sample of its radius in mm as ``view`` measures it."""
        self.size[view].append(radius_mm)
        s = self.size[view]
        self._radius[view] = sorted(s)[len(s) // 2] if len(s) >= 5 else None

    def predicted(self) -> np.ndarray | None:
        """(3,) mm: where it should be this frame (constant velocity, damped while hidden:
        a long gap must not fling it away)."""
        if self.xyz is None:
            return None
        return self.xyz + self.vel

    def predicted_floats(self) -> tuple[float, float, float] | None:
        """:meth:`predicted` as three floats (the same sums: for the per-candidate tests,
        where numpy's per-call cost on a 3-vector is ~10x the arithmetic)."""
        if self.xyz is None:
            return None
        (x, y, z), (vx, vy, vz) = self.xyz.tolist(), self.vel
        return x + vx, y + vy, z + vz

    def radius_mm(self, view: int) -> float | None:
        """Its radius in mm as ``view`` measures it (median of recent samples), or None
        before five samples."""
        return self._radius[view]


@dataclass(slots=True)
class ViewReport:
    """One marker in one view this frame: raw centre (x, y) px or None, its state in that
    view, the window searched (x, y, w, h) px."""

    uv: tuple[float, float] | None
    state: str
    window: tuple[int, int, int, int]


@dataclass(slots=True)
class StereoMarker:
    """One marker in a frame pair, as the tracker reports it.

    state: tracked (both views measured it and the hand allows the pair) / predicted (a
    value from one view, or the motion) / lost; uv_left/uv_right: rectified px or None;
    xyz: (3,) mm, left camera frame, or None; row_error: |y_l - y_r| px of the pair;
    left/right: per-view reports; dt_right: s the right observation was moved in time.
    """

    state: str
    left: ViewReport
    right: ViewReport
    uv_left: tuple[float, float] | None = None
    uv_right: tuple[float, float] | None = None
    xyz: np.ndarray | None = None
    row_error: float | None = None
    unaligned: bool = False
    # How this frame's value came: "window", "look", "search" (a pair), "one view" (one
    # view's ray at the predicted depth), "motion" (the prediction alone), "" (lost).
    source: str = ""

    @property
    def epipolar_ok(self) -> bool:
        return self.state == "tracked"


def damped(vel: tuple[float, float, float]) -> tuple[float, float, float]:
    """A hidden marker's velocity (three floats, mm per frame) damped for one frame."""
    vx, vy, vz = vel
    return 0.8 * vx, 0.8 * vy, 0.8 * vz


def view_report(vm: ViewMarker) -> ViewReport:
    """One view's state of a marker this frame (after the tracker moved it on)."""
    uv = vm.uv
    if uv is None:
        return ViewReport(None, "lost" if vm.missing else "tracked", vm.window)
    return ViewReport(tuple(uv.tolist()), "predicted" if vm.missing else "tracked", vm.window)


def camera_distances(X: tuple[float, float, float], right_centre: tuple[float, float, float]
                     ) -> tuple[float, float]:
    """mm from the left and the right camera's centre to ``X`` (three floats, mm, left
    camera frame; ``right_centre`` likewise): the same sums as
    :func:`handrecon.tracking.label.distance_to_camera`, for both views at once."""
    x, y, z = X
    cx, cy, cz = right_centre
    u, v, w = x - cx, y - cy, z - cz
    return math.sqrt(x * x + y * y + z * z), math.sqrt(u * u + v * v + w * w)


def lookup_radius(area: float) -> float:
    """Radius px of a disc of ``area`` px."""
    return math.sqrt(max(area, 0.0) / math.pi)

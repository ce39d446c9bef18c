"""One frame pair through the fixed loop: markers -> 3D -> finger articulation.

Rendering and writing are the caller's (``run_cmd``); this module only computes, so it
is what the benchmark times and what tests drive with synthetic pairs.
"""

from __future__ import annotations

import colorsys
import time
from dataclasses import dataclass, field, replace

import numpy as np

from handrecon import FINGERS
from handrecon.calib.calib_io import StereoCalibration
from handrecon.markers.colors import ColorModel
from handrecon.capture.frames import StereoFrame
from handrecon.hand.model import HandModel
from handrecon.hand.solver import HandPose, HandSolver
from handrecon.loop.pinch import PinchConfig, PinchDetector, PinchState
from handrecon.loop.smoothing import MarkerSmoother, OneEuroConfig
from handrecon.stereo.rectify import Rectifier
from handrecon.stereo.time_align import OffsetEstimator, TimeSync
from handrecon.hand.reach import HandReach
from handrecon.hand.model import hand_to_camera
from handrecon.tracking.state import StereoMarker, TrackerConfig
from handrecon.tracking.tracker import StereoTracker, warm_up

STAGES = ("markers", "3d", "ik")


@dataclass
class MarkerResult:
    """One marker this frame. uv_*: rectified px (None when lost); xyz: (3,) mm, left camera."""

    state: str
    uv_left: tuple[float, float] | None = None
    uv_right: tuple[float, float] | None = None
    xyz: np.ndarray | None = None
    raw_left: tuple[float, float] | None = None
    window_left: tuple[int, int, int, int] | None = None

    def as_record(self) -> dict:
        return {"uv_left": self.uv_left, "uv_right": self.uv_right, "xyz": self.xyz,
                "state": self.state}


@dataclass
class FrameResult:
    index: int
    t: float
    markers: dict[str, MarkerResult]
    pose: HandPose
    timings: dict[str, float] = field(default_factory=dict)  # stage -> seconds
    broken: bool = False
    raw_xyz: dict[str, np.ndarray | None] | None = None  # before smoothing (when it is on)
    pinch: PinchState | None = None  # when pinch detection is on
    # Palm markers (hand.yaml's palm_markers) the tracker reported, by name; the palm's
    # pose is pose.palm.
    palm_markers: dict[str, MarkerResult] = field(default_factory=dict)
    # s: the right frame's capture time minus the left's, as the pair was aligned (None:
    # unknown, the views taken as one instant).
    dt_right: float | None = None

    @property
    def tracked(self) -> int:
        return sum(m.state == "tracked" for m in self.markers.values())


def _result(o: StereoMarker | None) -> MarkerResult:
    """The tracker's report of one marker as the frame's result (lost without a point)."""
    if o is None or o.state == "lost" or o.xyz is None:
        return MarkerResult("lost")
    return MarkerResult(o.state, o.uv_left, o.uv_right, o.xyz, o.left.uv, o.left.window)


def marker_bgr(model: ColorModel) -> dict[str, tuple[int, int, int]]:
    """A display colour per marker (BGR 0-255): the centre hue of its selected bins."""
    out = {}
    for name in FINGERS:
        try:
            m = model[name]
        except KeyError:
            continue
        ranges = m.hue_ranges()
        # Hue is an angle: red's bins sit at both ends of 0-180, so average on the circle.
        ang = [np.pi * (a + b) / 180.0 for a, b in ranges] or [0.0]
        hue = (np.degrees(np.arctan2(np.mean(np.sin(ang)), np.mean(np.cos(ang)))) / 2.0) % 180.0
        r, g, b = colorsys.hsv_to_rgb(float(hue) / 180.0, 0.85, 0.95)
        out[name] = (int(b * 255), int(g * 255), int(r * 255))
    return out


class Pipeline:
    """Stateful per-pair processing for one take.

    calib: the validated stereo calibration; colors: the marker colour model; hand: the
    hand model. ``process`` returns every marker's state, rectified centres and 3D point,
    and the hand's joints (None before the start pose is complete). ``smoothing``: the
    markers' 3D centres go through a 1 euro filter before the IK (the raw ones stay in
    ``FrameResult.raw_xyz``); ``pinch``: thumb-to-finger pinch states from those centres.
    """

    def __init__(self, calib: StereoCalibration, colors: ColorModel, hand: HandModel,
                 tracker_config: TrackerConfig | None = None, ik_method: str = "root",
                 smoothing: OneEuroConfig | None = None, pinch: PinchConfig | None = None,
                 sync: TimeSync | None = None) -> None:
        self.calib = calib
        # How the two views are aligned in time (the cameras' offset: set by hand, from
        # capture times, or estimated from the motion): shared with the caller's status line.
        self.sync = sync if sync is not None else TimeSync(None, OffsetEstimator())
        self.rectifier = Rectifier.from_calibration(calib)
        cfg = tracker_config or TrackerConfig()
        if tracker_config is None:
            # A fingertip lies within two fingers' lengths and a palm of the others.
            u = sorted(hand.phalanx_mm.values())
            cfg = replace(cfg, hand_span_mm=3.0 * (u[-1] + u[len(u) // 2]) + 50.0)
        self.tracker = StereoTracker(colors, self.rectifier, cfg)
        self.solver = HandSolver(hand, method=ik_method)
        self.hand = hand
        self._reach: HandReach | None = None
        self._reach_pose = None  # the palm pose self._reach was made for
        self._last_markers: dict[str, MarkerResult] = {}
        self.smoother = MarkerSmoother(smoothing) if smoothing is not None else None
        self.pinch = PinchDetector(pinch) if pinch is not None else None
        self._last_raw: dict[str, np.ndarray | None] | None = None
        warm_up()  # the compiled kernels, before the first frame rather than during it

    def process(self, pair: StereoFrame, t: float) -> FrameResult:
        timings: dict[str, float] = {}
        if pair.broken:
            # Nothing new was seen: markers keep their last values, flagged as predicted.
            markers = {f: (MarkerResult("predicted", m.uv_left, m.uv_right, m.xyz, m.raw_left,
                                        m.window_left)
                           if (m := self._last_markers.get(f)) is not None and m.state != "lost"
                           else MarkerResult("lost"))
                       for f in FINGERS}
            t0 = time.perf_counter()
            pose, xyz = self._articulate(markers, {}, t)
            timings["ik"] = time.perf_counter() - t0
            return self._finish(FrameResult(pair.index, t, markers, pose, timings, broken=True,
                                            raw_xyz=self._last_raw), xyz)

        t0 = time.perf_counter()
        timing = self.sync.pair(pair.left.timestamp, pair.right.timestamp, pair.timed)
        obs = self.tracker.update(pair.left.image, pair.right.image, self._hand_reach(), timing)
        self.sync.observe(self.tracker.offset_rows)
        t1 = time.perf_counter()
        markers, palm = self._results(obs)
        raw = self._smooth(markers, t)
        t2 = time.perf_counter()
        pose, xyz = self._articulate(markers, palm, t)
        t3 = time.perf_counter()
        timings["markers"], timings["3d"], timings["ik"] = t1 - t0, t2 - t1, t3 - t2
        self._last_markers = markers
        return self._finish(FrameResult(pair.index, t, markers, pose, timings, raw_xyz=raw,
                                        palm_markers=palm, dt_right=timing.dt_right), xyz)

    def _smooth(self, markers: dict[str, MarkerResult], t: float) -> dict[str, np.ndarray | None] | None:
        """Replace the markers' xyz by the filtered ones (in place); the raw ones, or None."""
        if self.smoother is None:
            return None
        raw = {f: (m.xyz if m.state != "lost" else None) for f, m in markers.items()}
        for f, p in self.smoother.apply(raw, t).items():
            if p is not None:
                markers[f].xyz = p
        self._last_raw = raw
        return raw

    def _finish(self, res: FrameResult, xyz: dict[str, np.ndarray | None]) -> FrameResult:
        """The pinch states from ``xyz`` (finger -> (3,) mm, None where lost)."""
        if self.pinch is not None:
            res.pinch = self.pinch.update(xyz, res.t)
        return res

    def _hand_reach(self) -> HandReach | None:
        """The hand's reachable sets where the palm is (its pose after the last frame: the
        reach's margin covers a frame of palm motion), once the start pose gave the bases;
        the palm's uncertainty widens them. Made again only when the pose changed (a still
        hand keeps one)."""
        if not self.solver.initialised:
            return None
        palm = self.solver.palm
        pose = palm.pose if palm.initialised else None
        if self._reach is not None and pose is self._reach_pose:
            return self._reach
        if pose is None:
            bases = self.solver.bases_camera()
            self._reach = HandReach(self.hand, bases, hand_to_camera(np.eye(3)).T, self.tracker.cfg.reach)
        else:
            self._reach = HandReach(self.hand, palm.bases(pose), palm.axes(pose), self.tracker.cfg.reach,
                                    slack_mm=min(pose.sigma_mm, self.tracker.cfg.reach.margin_mm),
                                    fixed=palm.palm_markers(pose) or {})
        self._reach_pose = pose
        return self._reach

    def _results(self, obs: dict[str, StereoMarker]) -> tuple[dict[str, MarkerResult], dict[str, MarkerResult]]:
        """Every finger's marker; each palm marker the tracker reported (hand.yaml's order)."""
        palm = {n: _result(obs[n]) for n in self.solver.model.palm_markers if n in obs}
        return {f: _result(obs.get(f)) for f in FINGERS}, palm

    def _articulate(self, markers: dict[str, MarkerResult], palm: dict[str, MarkerResult],
                    t: float) -> tuple[HandPose, dict[str, np.ndarray | None]]:
        """The hand's pose, and every finger's marker centre (3,) mm, None where lost."""
        # The start pose must come from measurements, not from predictions; after it a
        # predicted marker is posed. Only measured markers move the palm (``measured``):
        # predicted ones are posed, not believed.
        posed = self.solver.initialised
        xyz: dict[str, np.ndarray | None] = {}
        tips = xyz if posed else {}
        measured = []
        for f, m in markers.items():
            state = m.state
            if state == "tracked":
                xyz[f] = m.xyz
                measured.append(f)
            else:
                xyz[f] = m.xyz if state != "lost" else None
            if not posed:
                tips[f] = m.xyz if state == "tracked" else None
        palm_xyz = {n: m.xyz for n, m in palm.items() if m.state == "tracked"}
        return self.solver.update(tips, palm_xyz, t=t, measured=measured), xyz

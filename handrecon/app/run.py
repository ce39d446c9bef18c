"""`handrecon run`: the loop over frame pairs, with points file, rendering and a status line."""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from handrecon import FINGERS
from handrecon.calib.calib_io import load_calibration
from handrecon.markers.colors import load_colors
from handrecon.core.display import x_display_reachable
from handrecon.core.errors import ConfigError, EndOfStream, HandreconError, Interrupted, SourceError
from handrecon.core.paths import check_output_dir, check_output_file
from handrecon.hand.model import load_hand_model_or_builtin, resolve_hand_path
from handrecon.core.jit import compiled_before
from handrecon.loop.pipeline import FrameResult, Pipeline, marker_bgr
from handrecon.loop.pinch import parse_pinch
from handrecon.loop.points_file import PointsWriter, result_record, with_dt_right
from handrecon.loop.smoothing import OneEuroConfig
from handrecon.output.hub import OutputOptions, Outputs
from handrecon.core.progress import Progress
from handrecon.capture.read_ahead import ReadAhead
from handrecon.capture.checks import check_same_rate
from handrecon.capture.sources import open_stereo
from handrecon.loop.offset_probe import probe_offset
from handrecon.stereo.time_align import OffsetEstimator, TimeSync

RENDER_SIZE = (640, 480)


class _LastFrame:
    """A sink that keeps the newest rendered image (for the demo's PNG)."""

    def __init__(self) -> None:
        self.image: np.ndarray | None = None

    def write(self, image: np.ndarray, frame_index: int | None = None) -> None:
        self.image = image.copy()

    def close(self) -> None:
        pass


@dataclass
class RunResult:
    frames: int = 0
    seconds: float = 0.0
    stage_ms: dict[str, float] = field(default_factory=dict)
    tracked_fraction: dict[str, float] = field(default_factory=dict)
    initialised_at: int | None = None
    rendered: int = 0
    dropped: int = 0
    last_render: np.ndarray | None = None
    stopped_by: str = "end of input"
    outputs: list[str] = field(default_factory=list)  # a line per stream / mocap file
    time_sync: str | None = None  # the right camera's offset, one line (TimeSync.summary)
    live: bool = False


class _StopFlag:
    """SIGTERM (and SIGINT) end the loop between pairs, so outputs close cleanly."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self._old: dict[int, object] = {}

    def __enter__(self) -> "_StopFlag":
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def _handler(self, signum, _frame) -> None:
        if self.reason is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # a second Ctrl-C: the user means it
        self.reason = signal.Signals(signum).name

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _make_renderer(video: Path | None, png_dir: Path | None, no_render: bool, side_by_side: bool,
                   fps: float, left_size: tuple[int, int], colors: dict, live: bool):
    """The render worker and the sink holding the last frame, or (None, None)."""
    if no_render:
        return None, None
    from handrecon.view.render import HandScene, RenderWorker, display_available, opengl_available
    from handrecon.view.video_sink import PngDirSink, VideoSink, side_by_side_size

    wanted_files = video is not None or png_dir is not None
    if not wanted_files and not display_available():
        return None, None  # nothing would see the render
    ok, why = opengl_available()
    if not ok:
        if wanted_files:
            raise HandreconError(f"cannot render: {why}; use --no-render for points only")
        print(f"warning: no 3D view ({why})", file=sys.stderr)
        return None, None
    last = _LastFrame()
    sinks: list = [last]
    size = side_by_side_size(RENDER_SIZE, left_size) if side_by_side else RENDER_SIZE
    if video is not None:
        sinks.append(VideoSink(video, fps, size))
    if png_dir is not None:
        sinks.append(PngDirSink(png_dir))
    offscreen = None if not wanted_files else (not display_available())
    worker = RenderWorker(lambda: HandScene(*RENDER_SIZE, marker_colors=colors, offscreen=offscreen),
                          sinks, drop_frames=live)
    return worker, last


def _status(res: FrameResult, fps: float, offset: str | None = None) -> str:
    tracked = res.tracked
    return (f"{fps:5.1f} fps, markers {tracked}/5 tracked, "
            f"{'hand ready' if res.pose.initialised else res.pose.status}"
            + (f", {offset}" if offset else ""))


def offset_seconds(offset_ms: float | None) -> float | None:
    """``--offset-ms`` checked and in seconds (the right camera's lag behind the left)."""
    if offset_ms is None:
        return None
    if not (abs(offset_ms) < 500.0):  # also NaN
        raise HandreconError(f"--offset-ms must be between -500 and 500 (ms), got {offset_ms:g}")
    return offset_ms / 1000.0


def check_run_request(calib: Path, colors: Path, hand: Path | None, points: Path | None,
                      video: Path | None, png_dir: Path | None, max_frames: int | None,
                      no_render: bool, side_by_side: bool, inputs: tuple[str, ...] = ()) -> None:
    """Everything about a run that can be checked before a source is opened, each problem
    one HandreconError line: option combinations that would drop an output, every missing
    input file at once, every output path (see :mod:`handrecon.core.paths`). ``inputs``:
    the SRC strings, which no output may overwrite."""
    if max_frames is not None and max_frames <= 0:
        raise HandreconError(f"--max-frames must be at least 1, got {max_frames}")
    if no_render:
        dropped = [opt for opt, given in (("--video", video), ("--png-dir", png_dir),
                                          ("--side-by-side", side_by_side)) if given]
        if dropped:
            raise HandreconError(f"--no-render skips the rendering, so {' and '.join(dropped)} "
                                 "would not be written: drop --no-render, or drop them")
    missing = [f"{what} {p} ({how})" for what, p, how in (
        ("calibration", calib, "handrecon calibrate makes it"),
        ("colours", colors, "handrecon tune-colors makes it"),
        ("hand model", resolve_hand_path(hand), "handrecon measure-hand makes one; "
                                               "without --hand the built-in model is used"),
    ) if p is not None and not Path(p).exists()]
    if missing:
        raise ConfigError(f"missing input file{'s' if len(missing) > 1 else ''}: {'; '.join(missing)}")
    outputs = []
    if points is not None:
        outputs.append(check_output_file(points, "--points file", stream_ok=True))
    if video is not None:
        outputs.append(check_output_file(video, "--video file", suffixes=(".mp4", ".avi")))
    if png_dir is not None:
        outputs.append(check_output_dir(png_dir, "--png-dir folder"))
    read = [Path(p) for p in (calib, colors, resolve_hand_path(hand), *inputs) if p is not None]
    for out in outputs:
        for src in read:
            if src.exists() and out.exists() and src.resolve() == out.resolve():
                raise HandreconError(f"output {out} is also an input of this run: it would be overwritten")


def check_seeds(colour_model, colors: Path, size: tuple[int, int]) -> None:
    """A marker's ``seed_uv`` (where tune-colors saw it) outside the left image means the
    colours were tuned on another camera or resolution: its first search would start off
    the image. ConfigError naming the marker."""
    w, h = size
    for name in colour_model.names():
        seed = colour_model[name].seed_uv
        if seed is not None and not (0 <= seed[0] < w and 0 <= seed[1] < h):
            raise ConfigError(f"colours file {colors}: {name}'s seed_uv ({seed[0]:g}, {seed[1]:g}) lies "
                              f"outside the {w}x{h} left image: tuned on another camera or "
                              "resolution? run tune-colors on this camera")


def _read_offset_ahead(left: str, right: str, calibration, colour_model, hand_model,
                       sync: TimeSync) -> None:
    """A recording without capture times: its offset read from the motion of its first
    seconds (:mod:`handrecon.loop.offset_probe`), so the run aligns the views from its first
    moving pair instead of after a second of motion; said in one line."""
    probe = open_stereo(left, right)

    def read():
        try:
            return probe.read()
        except (EndOfStream, SourceError):
            return None

    try:
        found = probe_offset(read, calibration, colour_model, hand_model, ik_method=hand_model.method)
    finally:
        probe.close()
    if found is not None and sync.estimator is not None:
        sync.estimator.seed(found.correction, found.stderr)
        sync.read_ahead = (found.seconds, found.correction)


def run_loop(left: str, right: str, calib: Path, colors: Path, hand: Path | None,
             points: Path | None = None, video: Path | None = None, png_dir: Path | None = None,
             max_frames: int | None = None, no_render: bool = False, side_by_side: bool = False,
             outputs: OutputOptions | None = None, smoothing: OneEuroConfig | None = None,
             pinch: str = "15,25", offset_ms: float | None = None) -> RunResult:
    """Run the whole loop; returns what happened. Raises HandreconError for bad input, after
    closing every output (the points file then ends at the last processed pair).
    outputs: streams and mocap files for other programs; smoothing: the 1 euro filter on
    the marker centres (None: off); pinch: "START,END" mm thresholds or "off";
    offset_ms: the right camera's capture time minus the left's, set by hand. ``hand``
    None: configs/hand.yaml when it exists, else the built-in model (said in one line)."""
    check_run_request(calib, colors, hand, points, video, png_dir, max_frames, no_render,
                      side_by_side, inputs=(left, right))
    sync = TimeSync(offset_seconds(offset_ms), OffsetEstimator())
    colour_model = load_colors(colors)
    hand_model, note = load_hand_model_or_builtin(hand)
    pinch_config = parse_pinch(pinch, hand_model.marker_radius_mm)
    # The per-marker work is on windows of a few dozen pixels, where OpenCV's thread pool
    # costs more than it saves (3-10 % slower with 2 threads); the second core is left to
    # the decoder and the render thread.
    cv2.setNumThreads(1)
    result = RunResult()
    stereo = open_stereo(left, right)
    try:
        check_same_rate(stereo)
        check_seeds(colour_model, colors, stereo.left.size)
    except BaseException:
        stereo.close()
        raise
    result.live = stereo.is_live
    if not stereo.is_live:
        stereo = ReadAhead(stereo)
    worker = last = writer = hub = None
    problem: HandreconError | None = None
    try:
        calibration = load_calibration(calib)
        calibration.check_size(stereo.left.size, f"the left source {stereo.left.name}")
        if outputs is not None and outputs.any:
            hub = Outputs(outputs, stereo.is_live, stereo.left.fps or 30.0, hand_model,
                          abs(calibration.P2[0, 3] / calibration.P2[0, 0]), taken=(points, video))
        # Notes only once every input is known good: an error stays the one line.
        if note:
            print(f"handrecon: {note}", file=sys.stderr)
        if (points is None and video is None and png_dir is None and hub is None
                and (no_render or not x_display_reachable())):
            print("warning: nothing will be shown or written (no display, and no --points, "
                  "--video, --png-dir or stream): only the summary at the end", file=sys.stderr)
        if not compiled_before("window_gate", "window_blobs", "camshift", "blob_label", "limb", "blob_moments",
                               "look", "search", "search_scan", "projection", "reproject", "undistort",
                               "track_shift", "offset_kernels", "finger_ik", "palm_residuals"):
            print("compiling the tracking and IK kernels (the first run of this version only, ~55 s)",
                  file=sys.stderr)
        if not stereo.is_live and offset_ms is None:
            _read_offset_ahead(left, right, calibration, colour_model, hand_model, sync)
        pipeline = Pipeline(calibration, colour_model, hand_model, ik_method=hand_model.method,
                            smoothing=smoothing, pinch=pinch_config, sync=sync)
        colors_bgr = marker_bgr(colour_model)
        fps_in = stereo.left.fps or 30.0
        worker, last = _make_renderer(video, png_dir, no_render, side_by_side, fps_in,
                                      stereo.left.size, colors_bgr, stereo.is_live)
        writer = PointsWriter(points) if points is not None else None
        total = stereo.left.frame_count
        if max_frames is not None:
            total = min(total, max_frames) if total else max_frames
        progress = Progress("run", total=total)
        # "read": waiting for the next pair (its decode, less what the read-ahead overlapped).
        sums = {k: 0.0 for k in ("read", "markers", "3d", "ik", "render")}
        tracked = {f: 0 for f in FINGERS}
        t_first = None
        start = time.monotonic()
        with _StopFlag() as stop:
            while max_frames is None or result.frames < max_frames:
                if stop.reason is not None:
                    result.stopped_by = stop.reason
                    break
                if worker is not None and worker.quit_requested:
                    result.stopped_by = "window closed"
                    break
                t0 = time.perf_counter()
                try:
                    pair = stereo.read()
                except EndOfStream as end:
                    if getattr(end, "early", False):
                        problem = HandreconError(str(end))
                    break
                except SourceError as exc:
                    problem = exc
                    break
                except KeyboardInterrupt:
                    result.stopped_by = "SIGINT"
                    break
                sums["read"] += time.perf_counter() - t0
                if t_first is None:
                    t_first = pair.left.timestamp
                res = pipeline.process(pair, pair.left.timestamp - t_first)
                for k, v in res.timings.items():
                    sums[k] += v
                for f, m in res.markers.items():
                    tracked[f] += m.state == "tracked"
                if res.pose.initialised and result.initialised_at is None:
                    result.initialised_at = res.index
                if writer is not None or hub is not None:
                    record = with_dt_right(result_record(res), res.dt_right)
                    if writer is not None:
                        writer.write(record)
                    if hub is not None:
                        hub.send(record, pair.left.timestamp)
                if worker is not None:
                    t4 = time.perf_counter()
                    extra = None
                    if side_by_side and pair.left.image is not None:
                        from handrecon.view.video_sink import draw_tracking_overlay
                        extra = draw_tracking_overlay(
                            pair.left.image,
                            {f: m.window_left for f, m in res.markers.items()},
                            {f: m.state for f, m in res.markers.items()},
                            {f: m.raw_left for f, m in res.markers.items()}, colors_bgr,
                            height=RENDER_SIZE[1], pinch=res.pinch.active if res.pinch else None)
                    worker.submit(res.index, res.pose.joints, extra)
                    sums["render"] += time.perf_counter() - t4
                result.frames += 1
                elapsed = time.monotonic() - start
                progress.update(result.frames, _status(res, result.frames / max(elapsed, 1e-9),
                                                       sync.status()))
        if max_frames is not None and result.frames >= max_frames and result.stopped_by == "end of input":
            result.stopped_by = f"--max-frames {max_frames}"
        progress.close(f"{result.frames} pairs")
        result.seconds = time.monotonic() - start
        n = max(1, result.frames)
        result.stage_ms = {k: 1000 * v / n for k, v in sums.items()}
        result.tracked_fraction = {f: tracked[f] / n for f in FINGERS}
        result.time_sync = sync.summary()
    finally:
        stereo.close()
        if writer is not None:
            writer.close()
        if hub is not None:
            hub.close()
            result.outputs = hub.summary
        if worker is not None:
            worker.close()
            result.rendered, result.dropped = worker.rendered, worker.dropped
            result.last_render = last.image if last is not None else None
    if problem is not None:
        raise HandreconError(f"{problem} (outputs hold the {result.frames} pairs before it)")
    return result


def untracked_hint(result: RunResult, min_frames: int = 20) -> str | None:
    """What to check when a run of at least ``min_frames`` pairs tracked no marker on more
    than 5 % of them, else None: such a run is nearly always set up wrong, not unlucky."""
    if result.frames < min_frames or not result.tracked_fraction:
        return None
    if max(result.tracked_fraction.values()) > 0.05:
        return None
    return ("no marker was tracked on more than 5 % of the pairs: check that --left and --right "
            "are not swapped or the same camera, that the calibration is this rig's, and that "
            "the colours file matches these markers and light (tune-colors --preview shows its masks)")


STOP_WORDS = {"SIGINT": "Ctrl-C (SIGINT)", "SIGTERM": "SIGTERM"}


def never_tracked(result: RunResult, min_frames: int = 20) -> list[str]:
    """Markers tracked on no pair of a run of at least ``min_frames`` pairs in which some
    other marker was tracked (when none was, :func:`untracked_hint` says what to check)."""
    if result.frames < min_frames or not result.tracked_fraction:
        return []
    if max(result.tracked_fraction.values()) == 0:
        return []
    return [f for f, v in result.tracked_fraction.items() if v == 0]


def print_summary(result: RunResult, out=None) -> None:
    out = out or sys.stdout
    fps = result.frames / result.seconds if result.seconds > 0 else 0.0
    stages = ", ".join(f"{k} {v:.2f}" for k, v in result.stage_ms.items())
    stop = STOP_WORDS.get(result.stopped_by, result.stopped_by)
    print(f"{result.frames} pairs in {result.seconds:.1f} s ({fps:.1f} fps), stopped by {stop}",
          file=out)
    print(f"ms per pair: {stages}", file=out)
    tracked = ", ".join(f"{f} {100 * v:.0f} %" for f, v in result.tracked_fraction.items())
    print(f"tracked: {tracked}", file=out)
    if result.initialised_at is None:
        print("hand not initialised: the start pose needs all five markers tracked and held "
              "still for the hand model's start_frames pairs", file=out)
    else:
        print(f"hand initialised at frame {result.initialised_at}", file=out)
    if result.rendered or result.dropped:
        print(f"rendered {result.rendered} frames, skipped {result.dropped}", file=out)
    if result.time_sync:
        print(result.time_sync, file=out)


def run_command(left: str, right: str, calib: Path, colors: Path, hand: Path | None,
                points: Path | None = None, video: Path | None = None, png_dir: Path | None = None,
                max_frames: int | None = None, no_render: bool = False,
                side_by_side: bool = False, outputs: OutputOptions | None = None,
                smoothing: OneEuroConfig | None = None, pinch: str = "15,25",
                offset_ms: float | None = None) -> None:
    result = run_loop(left, right, calib, colors, hand, points, video, png_dir, max_frames,
                      no_render, side_by_side, outputs, smoothing, pinch, offset_ms)
    print_summary(result)
    hint = untracked_hint(result)
    if hint:
        print(f"warning: {hint}", file=sys.stderr)
    for f in never_tracked(result):
        print(f"warning: marker {f} was never tracked: check its colour (tune-colors --preview "
              f"shows its mask) and that it is in view of both cameras", file=sys.stderr)
    if points is not None:
        print(f"points: {points}")
    if video is not None and result.rendered:
        print(f"video: {video}")
    for line in result.outputs:
        print(line)
    if result.stopped_by in STOP_WORDS and not result.live:
        # A replay stopped before its end: the outputs are valid but hold part of the take,
        # so a script must not go on as if the run had finished.
        err = Interrupted(f"stopped by {STOP_WORDS[result.stopped_by]} after {result.frames} pairs; "
                          "the outputs hold those pairs")
        if result.stopped_by == "SIGTERM":
            err.exit_code = 143  # 128 + SIGTERM, as a shell reports it
        raise err

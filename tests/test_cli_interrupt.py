"""Ctrl-C, sent as a real SIGINT to ``python -m handrecon`` at several phases (issue 14,
item 1): every interrupted command prints one line ``handrecon: interrupted...`` and exits
130, leaving no partial output (files it had written to completion, such as a replay's
points file flushed line by line, stay valid). Ctrl-C that ends a live capture is that
capture's normal end (calibrate, record): it says so and goes on or exits 0.

Each test waits for a stderr line that says which phase the command is in, then sends
the signal, so the phase is known, not guessed from a delay."""

from __future__ import annotations

import re
import signal
import time
from pathlib import Path

import cv2
import pytest
from clitools import Spawned, Tree, problem_lines, run_args
from fakes import read_video_frames

from handrecon.calib.calib_io import load_calibration
from handrecon.loop.points_file import read_points, validate_record
from handrecon.synth.rig import Chessboard, StereoRig, write_board_session

TESTS = Path(__file__).resolve().parent

# A child that plays rendered frames (or counter images) through fake V4L2 devices
# /dev/video0 and /dev/video1 at about 30 fps, then runs the real CLI with its arguments.
# Rendered frames are shown as a person holds a board: each pose for 0.8 s of wall time
# (both views the pose of the moment the left one was grabbed), whatever the machine's load.
FAKE_CAMERAS = r"""
import glob, sys, time
sys.path.insert(0, {tests!r})
import cv2
import fakes
from handrecon.capture import sources
folder = {folder!r}
lefts = [cv2.imread(p) for p in sorted(glob.glob(folder + "/left_*.png"))] if folder else None
rights = [cv2.imread(p) for p in sorted(glob.glob(folder + "/right_*.png"))] if folder else None
t0 = time.monotonic()
pose = {{"k": 0}}


def on_grab(n):
    time.sleep(1 / 30)
    pose["k"] = int((time.monotonic() - t0) / 0.8)


class HeldPoses(fakes.FakeCapture):
    def retrieve(self):
        if not self._grabbed or not self.device.frames:
            return super().retrieve()
        self._grabbed = False
        return True, self.device.frames[pose["k"] % len(self.device.frames)].copy()


class Factory(fakes.FakeCaptureFactory):
    def __call__(self, target, api):
        cap = HeldPoses(self.devices[target], api, self.log)
        self.opened.append(cap)
        return cap


factory = Factory()
factory.add(0, frames=lefts, on_grab=on_grab)
factory.add(1, frames=rights)
sources.check_device = factory.check_device
sources.default_capture_factory = factory
from handrecon.cli import main
sys.exit(main(sys.argv[1:]))
"""


def interrupted(rc: int, err: str) -> str:
    """Exit 130 and exactly one ``handrecon: interrupted`` line as the last word."""
    assert rc == 130, (rc, err)
    assert "Traceback" not in err, err
    lines = problem_lines(err)
    assert lines and lines[-1].startswith("handrecon: interrupted"), lines
    assert sum(l.startswith("handrecon:") for l in lines) == 1, lines
    return lines[-1]


@pytest.fixture(scope="module")
def boards(tmp_path_factory):
    folder = tmp_path_factory.mktemp("boards")
    write_board_session(folder, StereoRig.make(seed=3), Chessboard(9, 6, 25.0), n_pairs=12, seed=3)
    return folder


@pytest.fixture(scope="module")
def long_take(take_session, tmp_path_factory):
    """The take four times over (300 pairs), so a signal lands mid-run."""
    folder = tmp_path_factory.mktemp("long")
    for side in ("left", "right"):
        frames = read_video_frames(take_session / f"{side}.avi")
        w = cv2.VideoWriter(str(folder / f"{side}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
        for k in range(300):
            w.write(frames[k % len(frames)])
        w.release()
    return take_session, folder


def _run_args(take: Path, long: Path, out: Path, *extra) -> list:
    return run_args(take, *extra, videos=long, points=out / "p.jsonl")


def _wait_lines(path: Path, n: int, child: Spawned, timeout: float = 120.0) -> None:
    """Until ``path`` holds ``n`` lines (the run is mid-way), while the child lives."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and child.proc.poll() is None:
        if path.exists() and len(path.read_text().splitlines()) >= n:
            return
        time.sleep(0.02)
    raise AssertionError(f"{path} never reached {n} lines")


# --------------------------------------------------------------------------- run


def test_run_interrupted_while_the_kernels_compile(long_take, tmp_path):
    """Start-up: a fresh kernel cache makes the compilation (seconds) the phase hit; an
    older points file at --points is left as it was."""
    take, long = long_take
    out = tmp_path / "out"
    out.mkdir()
    (out / "p.jsonl").write_text("an older take\n")
    tree = Tree(out)
    child = Spawned(_run_args(take, long, out, "--no-render"),
                    env={"NUMBA_CACHE_DIR": str(tmp_path / "numba")})
    child.wait_for(r"compiling the tracking and IK kernels")
    child.sigint()
    rc, _, err = child.finish()
    assert interrupted(rc, err) == "handrecon: interrupted"
    tree.assert_unchanged()


def test_a_replay_stopped_by_ctrl_c_keeps_valid_outputs_and_exits_130(long_take, tmp_path):
    take, long = long_take
    child = Spawned(_run_args(take, long, tmp_path, "--video", tmp_path / "v.avi"))
    child.wait_for(r"^run ")
    _wait_lines(tmp_path / "p.jsonl", 10, child)
    child.sigint()
    rc, out, err = child.finish()
    line = interrupted(rc, err)
    n = len(read_points(tmp_path / "p.jsonl"))
    assert f"after {n} pairs" in line and "Ctrl-C" in line
    assert 10 <= n < 300 and all(validate_record(r) == [] for r in read_points(tmp_path / "p.jsonl"))
    assert "stopped by Ctrl-C (SIGINT)" in out  # the summary still says what was done
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_replay_stopped_by_sigterm_exits_143(long_take, tmp_path):
    take, long = long_take
    child = Spawned(_run_args(take, long, tmp_path, "--no-render"))
    child.wait_for(r"^run ")
    _wait_lines(tmp_path / "p.jsonl", 10, child)
    child.send(signal.SIGTERM)
    rc, out, err = child.finish()
    assert rc == 143, err
    assert problem_lines(err)[-1].startswith("handrecon: interrupted: stopped by SIGTERM")
    assert all(validate_record(r) == [] for r in read_points(tmp_path / "p.jsonl"))


def test_a_second_ctrl_c_ends_the_run_at_once(long_take, tmp_path):
    take, long = long_take
    child = Spawned(_run_args(take, long, tmp_path, "--video", tmp_path / "v.avi"))
    child.wait_for(r"^run ")
    _wait_lines(tmp_path / "p.jsonl", 10, child)
    child.sigint()
    child.sigint()
    rc, _, err = child.finish()
    interrupted(rc, err)
    records = read_points(tmp_path / "p.jsonl")
    assert records and all(validate_record(r) == [] for r in records)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary video


# --------------------------------------------------------------------------- calibrate


def test_calibrate_from_files_interrupted_writes_nothing(boards, tmp_path):
    many = tmp_path / "many"
    many.mkdir()
    for k in range(60):  # long enough a detection for the signal to land in it
        for side in ("left", "right"):
            (many / f"{side}_{k:03d}.png").write_bytes((boards / f"{side}_{k % 12:02d}.png").read_bytes())
    out = tmp_path / "calib"
    out.mkdir()
    (out / "stereo.yaml").write_text("%YAML:1.0\n---\nrms: 0.1\n")  # an older file
    tree = Tree(tmp_path)
    child = Spawned(["calibrate", "--left", many / "left_*.png", "--right", many / "right_*.png",
                     "--board", "9x6", "--square", "25", "--out", out / "stereo.yaml",
                     "--preview", tmp_path / "preview"])
    child.wait_for(r"^detecting corners")
    child.sigint()
    rc, stdout, err = child.finish()
    interrupted(rc, err)
    assert "wrote" not in stdout
    tree.assert_unchanged()  # the older file as it was; no preview, no staging folder


def test_calibrate_live_ctrl_c_ends_the_collection_and_calibrates(boards, tmp_path):
    out = tmp_path / "stereo.yaml"
    child = Spawned(["calibrate", "--left", "/dev/video0", "--right", "/dev/video1", "--board", "9x6",
                     "--square", "25", "--out", out, "--min-pairs", "6"],
                    python_code=FAKE_CAMERAS.format(tests=str(TESTS), folder=str(boards)))
    child.wait_for(r"live: board pairs collected \[[#-]+\] 7/40")
    child.sigint()
    rc, stdout, err = child.finish()
    assert rc == 0, err
    said = [l for l in problem_lines(err) if l.startswith("Ctrl-C")]
    assert len(said) == 1 and "calibrating from them" in said[0], err
    n = int(re.search(r"collection ended with (\d+) pair", said[0]).group(1))
    assert n >= 7 and load_calibration(out).pairs_used == n and f"wrote {out}" in stdout


# --------------------------------------------------------------------------- other commands


def test_tune_colors_interrupted_writes_nothing(take_session, tmp_path):
    out = tmp_path / "colors.yaml"
    out.write_text("markers: {}\n")
    tree = Tree(tmp_path)
    child = Spawned(["tune-colors", "--left", take_session / "left.avi", "--auto", "--out", out,
                     "--preview", tmp_path / "preview.png"])
    child.wait_for(r"^--auto: looking for the five markers")
    child.sigint()
    rc, _, err = child.finish()
    interrupted(rc, err)
    tree.assert_unchanged()


def test_record_from_cameras_ends_cleanly_on_ctrl_c(tmp_path):
    """Ctrl-C is how a recording is ended: exit 0, both files the same length."""
    out = tmp_path / "take"
    child = Spawned(["record", "--left", "/dev/video0", "--right", "/dev/video1", "--out-dir", out,
                     "--seconds", "60"], python_code=FAKE_CAMERAS.format(tests=str(TESTS), folder=""))
    child.wait_for(r"^recording pairs: \d+")
    child.sigint()
    rc, stdout, err = child.finish()
    assert rc == 0, err
    assert "stopped by SIGINT" in stdout
    counts = []
    for side in ("left", "right"):
        cap = cv2.VideoCapture(str(out / f"{side}.avi"))
        n = 0
        while cap.read()[0]:
            n += 1
        counts.append(n)
    assert counts[0] == counts[1] >= 1


@pytest.mark.parametrize("command", ["demo", "bench"])
def test_demo_and_bench_interrupted(tmp_path, command):
    child = Spawned([command, "--out-dir", tmp_path / "out"])
    child.wait_for(r"^rendering boards")
    child.sigint()
    rc, _, err = child.finish()
    interrupted(rc, err)
    produced = {p.name for p in (tmp_path / "out").rglob("*")}
    assert not produced & {"points.jsonl", "hand.mp4", "hand.png", "stereo.yaml", "colors.yaml", "spec.json"}

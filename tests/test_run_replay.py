"""`handrecon run` replays a recorded synthetic pair: accuracy, schema, faults, interruption."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from clitools import run_args

from handrecon.cli.app import main
from handrecon.evaluate.score import score
from handrecon.loop.points_file import read_points, validate_record



@pytest.fixture(scope="module")
def session(take_session):
    return take_session


@pytest.fixture(scope="module")
def replay(session):
    points = session / "points.jsonl"
    video = session / "hand.avi"
    assert main(run_args(session, points=points, video=video)) == 0
    return points, video


def test_replay_accuracy(session, replay):
    """The loop on a rendered take, scored against the truth it was rendered from. Measured
    here: fingertip RMSE 0.75 mm at 42 cm, every visible marker tracked, P1/P2 median 1.07
    mm, hand initialised at frame 9; the bounds leave what issue 13 allows a tracker change
    (0.1 mm, 0.5 % tracked)."""
    points, _ = replay
    s = score(points, session / "truth.jsonl")
    print(s.summary())
    assert s.frames == 75 and s.missing_frames == 0
    assert 400 < s.depth_mm < 450
    assert s.tip_rmse_mm <= 0.85
    assert s.tracked_fraction >= 0.995
    assert s.wrong_locks == 0 and s.reacquire_worst is not None and s.reacquire_worst <= 3
    assert s.initialised_at is not None and s.initialised_at <= 12
    assert s.joint_median_mm <= 1.2


def test_points_file_matches_schema(replay):
    points, _ = replay
    records = read_points(points)
    assert [r["frame"] for r in records] == list(range(75))
    for rec in records:
        assert validate_record(rec) == []
    assert all(b["t"] > a["t"] for a, b in zip(records, records[1:]))


def test_video_written(replay):
    _, video = replay
    cap = cv2.VideoCapture(str(video))
    assert cap.isOpened()
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 75


def _one_error_line(capsys) -> str:
    err = [l for l in capsys.readouterr().err.splitlines() if l.startswith("handrecon:")]
    assert len(err) == 1, err
    return err[0]


def _copy_frames(src: Path, dst: Path, n: int) -> None:
    """The first ``n`` frames of ``src`` into ``dst`` (MJPG), looping the take if needed."""
    frames = []
    cap = cv2.VideoCapture(str(src))
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    w = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    for k in range(n):
        w.write(frames[k % len(frames)])
    w.release()


def test_one_video_shorter(session, tmp_path, capsys):
    short = tmp_path / "right_short.avi"
    _copy_frames(session / "right.avi", short, 30)
    points = tmp_path / "p.jsonl"
    rc = main(run_args(session, "--no-render", right=short, points=points))
    assert rc != 0
    line = _one_error_line(capsys)
    assert "right_short.avi" in line and "30" in line
    records = read_points(points)
    assert len(records) == 30 and all(validate_record(r) == [] for r in records)


def test_corrupt_video(session, tmp_path, capsys):
    bad = tmp_path / "bad.avi"
    bad.write_bytes(os.urandom(20000))
    rc = main(run_args(session, "--no-render", left=bad))
    assert rc != 0 and "bad.avi" in _one_error_line(capsys)


def test_missing_device(session, capsys):
    rc = main(run_args(session, left="/dev/video93", right="/dev/video94"))
    assert rc != 0 and "/dev/video93" in _one_error_line(capsys)


def test_calibration_of_another_size(session, tmp_path, capsys):
    text = (session / "stereo.yaml").read_text().replace("image_width: 640", "image_width: 1280")
    other = tmp_path / "stereo.yaml"
    other.write_text(text)
    points = tmp_path / "p.jsonl"
    rc = main(run_args(session, calib=other, points=points))
    line = _one_error_line(capsys)
    assert rc != 0 and "1280x480" in line and "640x480" in line


def test_sigint_leaves_valid_outputs(session, tmp_path):
    """Interrupt a run half-way: the points file parses to its last line, the video plays."""
    points, video = tmp_path / "p.jsonl", tmp_path / "v.avi"
    # A take four times as long, rendered frame by frame, so the signal lands mid-run.
    long_l, long_r = tmp_path / "l.avi", tmp_path / "r.avi"
    _copy_frames(session / "left.avi", long_l, 300)
    _copy_frames(session / "right.avi", long_r, 300)
    cmd = [sys.executable, "-m", "handrecon"] + run_args(
        session, left=long_l, right=long_r, points=points, video=video)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if points.exists() and len(points.read_text().splitlines()) >= 10:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert "Traceback" not in err
    assert proc.returncode in (0, 130), err
    records = read_points(points)
    assert 10 <= len(records) < 300 and all(validate_record(r) == [] for r in records)
    assert [r["frame"] for r in records] == list(range(len(records)))
    cap = cv2.VideoCapture(str(video))
    assert cap.isOpened()
    n = 0
    while cap.read()[0]:
        n += 1
    assert n >= 1
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_swapped_cameras_end_with_a_hint_not_silence(session, capsys):
    """--left and --right swapped: no marker pairs (the disparity has the wrong sign), and
    the run ends with one warning line saying what to check, not just 0 % tracked."""
    args = run_args(session, "--no-render", "--max-frames", "25",
                    left=session / "right.avi", right=session / "left.avi")
    assert main(args) == 0
    err = [l for l in capsys.readouterr().err.splitlines() if l.startswith("warning: no marker")]
    assert len(err) == 1 and "swapped" in err[0]
    assert main(run_args(session, "--no-render", "--max-frames", "25")) == 0
    assert not [l for l in capsys.readouterr().err.splitlines() if l.startswith("warning: no marker")]

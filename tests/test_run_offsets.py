"""`handrecon run` and the right camera's offset: capture times from a fake live pair with
known driver timestamps reach the points file (``dt_right``, ``t`` the left's), and
``--offset-ms`` sets it by hand."""

from __future__ import annotations

import shutil
import time

import cv2
import pytest

from handrecon.cli.app import main
from handrecon.loop.points_file import read_points, validate_record
from clitools import run_args
from fakes import read_video_frames

GRANT = {cv2.CAP_PROP_FRAME_WIDTH: 640, cv2.CAP_PROP_FRAME_HEIGHT: 480, cv2.CAP_PROP_FPS: 30}


def _stamped_devices(factory, session, offset: float) -> list[float]:
    """Fake /dev/video0 and /dev/video2 serving the take; each left frame is stamped 30 ms
    before its grab returns (on the monotonic clock, as V4L2 does), the right's
    ``offset`` later. Returns the left stamps, filled in as frames are grabbed."""
    left_stamps: list[float] = []

    def left_grab(g: int) -> None:
        left_stamps.append(time.monotonic() - 0.030)

    factory.add(0, grant=GRANT, frames=read_video_frames(session / "left.avi", 25), on_grab=left_grab,
                stamp=lambda g: left_stamps[g])
    factory.add(2, grant=GRANT, frames=read_video_frames(session / "right.avi", 25),
                stamp=lambda g: left_stamps[g] + offset)
    return left_stamps


def _run(session, points, *extra) -> int:
    return main(run_args(session, "--no-render", "--max-frames", "20", *extra,
                         left="/dev/video0", right="/dev/video2", points=points))


def test_driver_timestamps_reach_the_points_file(take_session, fake_capture_factory, tmp_path, capsys):
    stamps = _stamped_devices(fake_capture_factory, take_session, 0.012)
    points = tmp_path / "p.jsonl"
    assert _run(take_session, points) == 0
    out = capsys.readouterr().out
    records = read_points(points)
    assert len(records) == 20 and all(validate_record(r) == [] for r in records)
    assert [r["dt_right"] for r in records] == pytest.approx([0.012] * 20, abs=1e-6)
    # t is the left frame's capture time from the first pair's.
    assert [r["t"] for r in records] == pytest.approx([s - stamps[0] for s in stamps[:20]], abs=1e-4)
    assert "right camera offset from timestamps: +12.0 ms mean" in out


def test_offset_set_by_hand_overrides_the_timestamps(take_session, fake_capture_factory, tmp_path, capsys):
    _stamped_devices(fake_capture_factory, take_session, 0.012)
    points = tmp_path / "p.jsonl"
    assert _run(take_session, points, "--offset-ms", "-7.5") == 0
    assert [r["dt_right"] for r in read_points(points)] == pytest.approx([-0.0075] * 20)
    assert "right camera offset set by hand: -7.5 ms" in capsys.readouterr().out


def test_an_impossible_offset_is_one_line_before_anything_opens(take_session, tmp_path, capsys):
    points = tmp_path / "p.jsonl"
    assert _run(take_session, points, "--offset-ms", "900") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["handrecon: error: --offset-ms must be between -500 and 500 (ms), got 900"]
    assert not points.exists()


def _replay(take, session, points, *extra) -> int:
    return main(run_args(session, "--no-render", *extra, videos=take, points=points))


def test_a_replay_without_capture_times_reads_its_offset_ahead_from_the_motion(take_session, tmp_path, capsys):
    """An in-sync pair of videos with no timestamps.csv: the offset is read from the
    motion of its first seconds before the run, so even a 5-pair run knows it (0 ms)."""
    points = tmp_path / "p.jsonl"
    for side in ("left", "right"):  # copies: no timestamps.csv beside them
        shutil.copy(take_session / f"{side}.avi", tmp_path / f"{side}.avi")
    assert _replay(tmp_path, take_session, points, "--max-frames", "5") == 0
    assert "read ahead from the take's first" in capsys.readouterr().out
    records = read_points(points)
    assert len(records) == 5
    assert all(abs(r["dt_right"]) < 1e-3 for r in records[1:])


@pytest.fixture(scope="module")
def late_take(take_session, tmp_path_factory):
    """The shared take rendered again with the right camera half a frame (16.7 ms) late
    and no timestamps.csv: the same rig, so its calibration and colours serve."""
    from handrecon.synth.scene import BackgroundSpec
    from handrecon.synth.session import SessionSpec, write_session
    from handrecon.synth.timing import CameraTiming

    folder = tmp_path_factory.mktemp("late")
    write_session(folder, SessionSpec(n_frames=75, seed=4, board_pairs=1, occlusion=("middle", 45, 8),
                                      background=BackgroundSpec(seed=4),
                                      timing=CameraTiming(offset_frames=0.5, timestamps=False)))
    assert not (folder / "timestamps.csv").exists()
    return folder


def test_a_late_right_camera_without_timestamps_is_aligned_from_the_first_pairs(take_session, late_take,
                                                                                tmp_path, capsys):
    """Half a frame late, no capture times: the offset read ahead is the rendered one
    within 1 ms, every pair after the first carries it, and the tips are tracked as in
    the in-sync take (scored against the truth at the left camera's time)."""
    from handrecon.evaluate.score import score

    points = tmp_path / "late.jsonl"
    assert _replay(late_take, take_session, points) == 0
    out = capsys.readouterr().out
    line = next(l for l in out.splitlines() if "read ahead" in l)
    said = float(line.split("read ahead")[1].split(": ")[1].split(" ms")[0])
    assert abs(said - 1000 * 0.5 / 30) < 1.0, line
    records = read_points(points)
    assert all(abs(r["dt_right"] - 0.5 / 30) < 1e-3 for r in records[1:])
    late = score(points, late_take / "truth.jsonl")
    sync_points = tmp_path / "sync.jsonl"
    assert _replay(take_session, take_session, sync_points) == 0
    sync = score(sync_points, take_session / "truth.jsonl")
    assert late.tracked_fraction >= 0.99
    assert late.tip_rmse_mm <= 1.15 * sync.tip_rmse_mm, (late.tip_rmse_mm, sync.tip_rmse_mm)

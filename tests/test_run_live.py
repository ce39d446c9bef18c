"""`handrecon run` on live devices (fakes serving a rendered take): the same loop, with
degraded frames flagged rather than fatal, and a device that stops ending cleanly."""

from __future__ import annotations

import cv2

from handrecon.cli.app import main
from handrecon.loop.points_file import read_points, validate_record
from fakes import read_video_frames


def test_live_run_with_a_bad_frame_and_a_device_that_stops(take_session, fake_capture_factory,
                                                          tmp_path, capsys):
    grant = {cv2.CAP_PROP_FRAME_WIDTH: 640, cv2.CAP_PROP_FRAME_HEIGHT: 480, cv2.CAP_PROP_FPS: 30}
    fake_capture_factory.add(0, grant=grant, frames=read_video_frames(take_session / "left.avi", 75))
    fake_capture_factory.add(2, grant=grant, frames=read_video_frames(take_session / "right.avi", 75),
                             undecodable={30}, stop_after=40)
    points = tmp_path / "live.jsonl"
    rc = main(["run", "--left", "/dev/video0", "--right", "/dev/video2",
               "--calib", str(take_session / "stereo.yaml"),
               "--colors", str(take_session / "colors.yaml"),
               "--hand", str(take_session / "hand.yaml"), "--points", str(points), "--no-render"])
    err = [l for l in capsys.readouterr().err.splitlines() if l.startswith("handrecon:")]
    assert rc != 0
    assert len(err) == 1 and "/dev/video2" in err[0] and "stopped" in err[0]
    records = read_points(points)
    assert [r["frame"] for r in records] == list(range(40))
    assert all(validate_record(r) == [] for r in records)
    # The unreadable pair keeps its number and is flagged: nothing is "tracked" in it.
    degraded = records[30]["markers"]
    assert all(m["state"] != "tracked" for m in degraded.values())
    # Before and after it, the hand is tracked and posed.
    for k in (29, 31):
        assert sum(m["state"] == "tracked" for m in records[k]["markers"].values()) >= 4
        assert records[k]["joints"]["ring"] is not None

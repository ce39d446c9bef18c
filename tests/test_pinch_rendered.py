"""Pinch events on a rendered take: the thumb's ball meets the index's and parts again,
and `run` reports the pinch where the rendered balls touch and not where they are apart."""

from __future__ import annotations

import pytest
from clitools import run_args

from handrecon.cli.app import main
from handrecon.loop.points_file import read_points
from handrecon.synth.session import load_truth


@pytest.fixture(scope="module")
def pinch_take(take_session, tmp_path_factory):
    """The shared take's rig (its calibration and colours serve), the thumb on the index
    at frames 26-38, easing in and out over 6 frames."""
    from handrecon.synth.scene import BackgroundSpec
    from handrecon.synth.session import SessionSpec, write_session

    folder = tmp_path_factory.mktemp("pinch")
    write_session(folder, SessionSpec(n_frames=52, seed=4, board_pairs=1, occlusion=None,
                                      background=BackgroundSpec(seed=4),
                                      pinch=(("index", 26, 12),), pinch_ramp=6))
    return folder


def test_a_rendered_pinch_is_reported_where_the_balls_touch(take_session, pinch_take, tmp_path):
    points = tmp_path / "p.jsonl"
    assert main(run_args(take_session, "--no-render", videos=pinch_take, hand=pinch_take / "hand.yaml",
                         points=points)) == 0
    truth = {t["frame"]: t["pinch_mm"]["index"] for t in load_truth(pinch_take / "truth.jsonl")}
    records = read_points(points)
    touching = [r for r in records if truth[r["frame"]] < 5.0]
    apart = [r for r in records if truth[r["frame"]] > 35.0]
    assert len(touching) >= 12 and len(apart) >= 20  # the take is what the test is about
    assert all(r["pinch"]["index"] for r in touching)
    assert not any(r["pinch"]["index"] for r in apart)
    # The gap itself, wherever both balls were measured: the stereo error of two centres.
    gaps = [(r["pinch_mm"]["index"], truth[r["frame"]]) for r in records if r["pinch_mm"]["index"] is not None]
    assert len(gaps) >= 0.95 * len(records)
    assert max(abs(g - t) for g, t in gaps) < 3.0

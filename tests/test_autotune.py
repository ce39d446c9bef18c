"""--auto: the five markers found and named on start-pose frames of different marker
colours, rigs and backgrounds; its model tracks as well as hand-picked values."""

from __future__ import annotations

import numpy as np
import pytest

from handrecon.autotune import TuneError, auto_markers, model_from_picks, name_by_geometry
from handrecon.rig import StereoRig
from handrecon.synth_scene import FINGERS, BackgroundSpec, SequenceSpec, render_sequence
from handrecon.track import evaluate_tracking


def _start_frames(seed: int, palette: str, n: int, width: int = 640, **bg):
    rig = StereoRig.make(seed=seed, width=width, height=width * 3 // 4)
    spec = SequenceSpec(n_frames=n, seed=seed, start_frames=3, speed=1.2)
    return rig, list(render_sequence(rig, spec, palette, BackgroundSpec(seed=seed + 31, **bg)))


@pytest.mark.parametrize("seed, palette", [(1, "classic"), (2, "warm"), (3, "alt"), (8, "warm")])
def test_auto_finds_and_names_all_five(seed: int, palette: str) -> None:
    _, frames = _start_frames(seed, palette, 1, marker_colored=4, skin_colored=4)
    _, left, _, truth, _ = frames[0]
    model, blobs = auto_markers(left)
    for f in FINGERS:
        assert np.linalg.norm(np.subtract(model[f].seed_uv, truth[f]["left"]["uv"])) < 2.0, f
    assert model.overlaps() == []


def test_naming_rule_is_the_hand_geometry() -> None:
    pts = {"thumb": (250, 170), "index": (200, 90), "middle": (180, 80), "ring": (160, 90), "little": (140, 108)}
    order = [3, 0, 4, 1, 2]
    P = np.array([list(pts.values())[i] for i in order], float)
    names = name_by_geometry(P)
    assert names == [list(pts)[i] for i in order]
    # Rotated 25 degrees in the image: same names.
    c, s = np.cos(0.44), np.sin(0.44)
    Pr = (P - P.mean(0)) @ np.array([[c, -s], [s, c]]).T + 200
    assert name_by_geometry(Pr) == names


def test_auto_refuses_a_frame_without_markers() -> None:
    img = np.full((240, 320, 3), 128, np.uint8)
    with pytest.raises(TuneError, match="--auto found only 0"):
        auto_markers(img)


def test_auto_model_tracks_as_well_as_hand_picked() -> None:
    rig, frames = _start_frames(5, "classic", 24, marker_colored=3)
    _, left, _, truth, _ = frames[0]
    auto, _ = auto_markers(left)
    picked = model_from_picks(left, {f: truth[f]["left"]["uv"] for f in FINGERS})
    ra = evaluate_tracking(rig, frames, auto)
    rp = evaluate_tracking(rig, frames, picked)
    assert ra["tracked_fraction"] >= rp["tracked_fraction"] - 0.02
    assert ra["median_error_px"] <= rp["median_error_px"] + 0.05
    assert ra["median_error_px"] < 0.4  # px from the ball centre (0.37 here)

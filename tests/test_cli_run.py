"""`handrecon run` as a new user meets it (issue 14, items 3-6): outputs that would be
dropped, inputs that cannot be right, output paths that cannot be written are each one
stderr line and a non-zero exit before any work, with nothing created or changed; the
hand model's ``method`` takes effect; the summary says how the run ended."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from clitools import PROGRESS, Tree, cli, one_line, problem_lines, run_args

from handrecon import FINGERS
from handrecon.hand.model import load_hand_model
from handrecon.hand.solver import HandSolver
from handrecon.loop.points_file import read_points


@pytest.fixture(scope="module")
def take(take_session):
    return take_session



def refused(args: list[str], folder: Path, *words: str) -> str:
    """Run ``args``; it must fail with one line holding ``words``, before any work (no
    progress line, no compilation notice), leaving ``folder`` as it was."""
    tree = Tree(folder)
    rc, out, err = cli(args)
    assert rc == 2, (rc, err)
    line = one_line(err, *words)
    assert not any(PROGRESS.match(l) for l in err.splitlines()), err
    assert out == ""
    tree.assert_unchanged()
    return line


# --------------------------------------------------------------------------- options


@pytest.mark.parametrize("output", [["--video", "v.avi"], ["--png-dir", "pngs"], ["--side-by-side"]])
def test_no_render_with_a_rendered_output_is_refused(take, tmp_path, output):
    args = run_args(take, "--no-render", *[str(tmp_path / o) if not o.startswith("--") else o for o in output],
                    points=tmp_path / "p.jsonl")
    refused(args, tmp_path, "--no-render", output[0])


@pytest.mark.parametrize("n", ["0", "-3"])
def test_max_frames_must_be_positive(take, tmp_path, n):
    refused(run_args(take, "--max-frames", n, points=tmp_path / "p.jsonl"), tmp_path, "--max-frames", n)


def test_no_display_and_no_output_is_said_at_the_start(take, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    rc, out, err = cli(run_args(take, "--max-frames", "3"))
    assert rc == 0, err
    lines = problem_lines(err)
    assert lines[0].startswith("warning: nothing will be shown or written"), lines
    assert "--points" in lines[0]
    # Said before the work: ahead of every progress line.
    first_progress = next(i for i, l in enumerate(err.splitlines()) if PROGRESS.match(l))
    assert err.splitlines().index(lines[0]) < first_progress


def test_max_frames_end_is_named_and_an_uninitialised_hand_reads_as_english(take, tmp_path):
    rc, out, err = cli(run_args(take, "--no-render", "--max-frames", "5", points=tmp_path / "p.jsonl"))
    assert rc == 0, err
    assert "stopped by --max-frames 5" in out and "end of input" not in out
    assert "initialised at never" not in out
    assert "hand not initialised: the start pose needs all five markers" in out
    assert len(read_points(tmp_path / "p.jsonl")) == 5


def test_every_missing_input_is_named_at_once(take, tmp_path):
    line = refused(run_args(take, calib=tmp_path / "no.yaml", colors=tmp_path / "nocol.yaml",
                            hand=tmp_path / "nohand.yaml", points=tmp_path / "p.jsonl"),
                   tmp_path, "missing input files")
    for name in ("no.yaml", "nocol.yaml", "nohand.yaml", "calibrate", "tune-colors", "measure-hand"):
        assert name in line


def test_a_png_renamed_to_avi_is_not_a_video(take, tmp_path):
    fake = tmp_path / "left.avi"
    cap = cv2.VideoCapture(str(take / "left.avi"))
    ok, img = cap.read()
    cap.release()
    assert ok
    cv2.imwrite(str(tmp_path / "frame.png"), img)
    (tmp_path / "frame.png").rename(fake)
    refused(run_args(take, left=fake, points=tmp_path / "p.jsonl"), tmp_path, "left.avi", "PNG image, not a video")


def _copy_video(src: Path, dst: Path, fps: float) -> None:
    cap = cv2.VideoCapture(str(src))
    w = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"MJPG"), fps, (640, 480))
    while True:
        ok, img = cap.read()
        if not ok:
            break
        w.write(img)
    w.release()
    cap.release()


def test_videos_of_different_frame_rates_are_refused(take, tmp_path):
    right25 = tmp_path / "right25.avi"
    _copy_video(take / "right.avi", right25, 25.0)
    assert cv2.VideoCapture(str(right25)).get(cv2.CAP_PROP_FPS) == 25.0  # what OpenCV reads back
    out = tmp_path / "out"
    out.mkdir()
    refused(run_args(take, right=right25, points=out / "p.jsonl"), out, "30 fps", "25 fps", "right25.avi")


def test_a_seed_outside_the_image_is_refused(take, tmp_path):
    data = yaml.safe_load((take / "colors.yaml").read_text())
    data["markers"]["ring"]["seed_uv"] = [900.0, 120.0]  # the take is 640x480
    colors = tmp_path / "colors.yaml"
    colors.write_text(yaml.safe_dump(data))
    refused(run_args(take, colors=colors, points=tmp_path / "p.jsonl"), tmp_path,
            "ring", "seed_uv", "outside the 640x480")


def test_a_marker_never_found_is_warned_about_by_name(take, tmp_path):
    data = yaml.safe_load((take / "colors.yaml").read_text())
    # No pixel has a saturation range this narrow at this hue: the ring is never found.
    data["markers"]["ring"]["sat_range"] = [255, 255]
    data["markers"]["ring"]["selected_bins"] = [7]
    colors = tmp_path / "colors.yaml"
    colors.write_text(yaml.safe_dump(data))
    rc, out, err = cli(run_args(take, "--no-render", colors=colors, points=tmp_path / "p.jsonl"))
    assert rc == 0, err
    records = read_points(tmp_path / "p.jsonl")
    assert all(r["markers"]["ring"]["state"] != "tracked" for r in records)  # the premise
    warned = [l for l in problem_lines(err) if "never tracked" in l]
    assert warned == ["warning: marker ring was never tracked: check its colour (tune-colors "
                      "--preview shows its mask) and that it is in view of both cameras"]


# --------------------------------------------------------------------------- hand model


def _hand_with(take: Path, tmp_path: Path, **keys) -> Path:
    data = yaml.safe_load((take / "hand.yaml").read_text())
    data.update(keys)
    p = tmp_path / "hand.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_an_unknown_hand_key_is_an_error_naming_it(take, tmp_path):
    hand = _hand_with(take, tmp_path, start_frame=10)
    refused(run_args(take, hand=hand, points=tmp_path / "p.jsonl"), tmp_path, "unknown key 'start_frame'")


def test_an_unknown_ik_method_is_an_error(take, tmp_path):
    hand = _hand_with(take, tmp_path, method="newton")
    refused(run_args(take, hand=hand, points=tmp_path / "p.jsonl"), tmp_path, "'method'", "root", "thesis")


def test_method_thesis_takes_effect(take, tmp_path):
    """The same take with ``method: root`` and ``method: thesis``: the finger joints differ,
    and each run's joints are what that solver gives for the tips the run tracked."""
    runs = {}
    for method in ("root", "thesis"):
        (tmp_path / method).mkdir()
        hand = _hand_with(take, tmp_path / method, method=method)
        points = tmp_path / f"{method}.jsonl"
        rc, _, err = cli(run_args(take, "--no-render", hand=hand, points=points))
        assert rc == 0, err
        runs[method] = read_points(points)
    root, thesis = runs["root"], runs["thesis"]
    assert [r["markers"] for r in root] == [r["markers"] for r in thesis]  # same tracking
    diffs = [np.max(np.abs(np.subtract(a["joints"][f], b["joints"][f])))
             for a, b in zip(root, thesis) for f in FINGERS[1:]
             if a["joints"][f] is not None and b["joints"][f] is not None]
    assert diffs and max(diffs) > 1.0, max(diffs)  # mm: the solvers pose P1/P2 differently
    # Oracle: HandSolver with each method, fed the tips the run wrote. Where the two solvers
    # disagree, each run's joints are those of its own method. (The file rounds the tips to
    # 1 um and the thesis's halving search may stop one step apart on such a change, so the
    # comparison is "nearer", not "equal".)
    model = load_hand_model(take / "hand.yaml")
    solvers = {m: HandSolver(model, method=m) for m in ("root", "thesis")}
    decided = {"root": [], "thesis": []}
    for a in root:
        init = solvers["root"].initialised
        tips = {f: (np.array(m["xyz"]) if m["xyz"] is not None and (m["state"] == "tracked" or init
                                                                     and m["state"] != "lost") else None)
                for f, m in a["markers"].items()}
        poses = {m: s.update(tips) for m, s in solvers.items()}
        k = root.index(a)
        for f in FINGERS[1:]:
            oracle = {m: p.joints[f] for m, p in poses.items()}
            if any(v is None for v in oracle.values()):
                continue
            if np.max(np.abs(oracle["root"] - oracle["thesis"])) < 0.5:
                continue
            for method, records in runs.items():
                got = np.array(records[k]["joints"][f])
                own, other = (oracle[method], oracle["thesis" if method == "root" else "root"])
                decided[method].append(np.max(np.abs(got - own)) < np.max(np.abs(got - other)))
    for method, wins in decided.items():
        assert len(wins) > 50 and all(wins), (method, len(wins), sum(wins))


def test_without_hand_yaml_the_built_in_model_is_used_and_said(take, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no configs/hand.yaml here
    args = [a for a in run_args(take, "--no-render", "--max-frames", "3", points=tmp_path / "p.jsonl")]
    i = args.index("--hand")
    del args[i:i + 2]
    rc, out, err = cli(args)
    assert rc == 0, err
    notes = [l for l in problem_lines(err) if "built-in" in l]
    assert len(notes) == 1 and "configs/hand.yaml" in notes[0] and "measure-hand" in notes[0]


# --------------------------------------------------------------------------- output paths


def test_output_paths_are_checked_before_the_work(take, tmp_path):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    cases = [
        ({"points": tmp_path / "adir"}, ["adir", "is a folder"]),
        ({"points": tmp_path / "afile" / "p.jsonl"}, ["afile is a file, not a folder"]),
        ({"points": Path("/proc/p.jsonl")}, ["/proc/p.jsonl", "does not accept new files"]),
        ({"points": Path("/sys/p.jsonl")}, ["/sys/p.jsonl", "permission denied"]),
        ({"video": tmp_path / "adir"}, ["--video", "is a folder"]),
        ({"video": tmp_path / "v.mkv"}, ["--video", ".mp4 or .avi"]),
        ({"video": tmp_path / "afile" / "v.avi"}, ["afile is a file"]),
        ({"png_dir": tmp_path / "afile"}, ["--png-dir", "is a file, not a folder"]),
        ({"points": take / "left.avi"}, ["left.avi", "is also an input"]),
    ]
    take_tree = Tree(take)
    for over, words in cases:
        refused(run_args(take, **over), tmp_path, *words)
    take_tree.assert_unchanged()


def test_a_write_failure_during_the_run_is_one_line_naming_the_path_and_reason(take):
    rc, out, err = cli(run_args(take, "--no-render", "--max-frames", "5", points="/dev/full"))
    assert rc == 2, err
    line = one_line(err, "/dev/full", "No space left on device")
    assert ".tmp" not in line and "internal error" not in line


def test_a_failed_atomic_write_names_the_file_not_its_temporary(tmp_path):
    """Every atomic writer (calibration, colours, hand model, previews) goes through
    atomic_path: an OS error inside it names the target and the reason, and leaves nothing."""
    import errno

    from handrecon.core.errors import OutputError
    from handrecon.core.fileio import atomic_path

    target = tmp_path / "stereo.yaml"
    with pytest.raises(OutputError) as info:
        with atomic_path(target) as tmp:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp))
    assert str(info.value) == f"cannot write {target}: No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_outputs_follow_the_umask(take, tmp_path):
    """Points file, rendered video, calibration: mode 0666 less the umask, like any file."""
    from handrecon.view.render import opengl_available

    extra = {"points": tmp_path / "p.jsonl"}
    if opengl_available()[0]:
        extra["video"] = tmp_path / "v.avi"
    old = os.umask(0o027)
    try:
        rc, _, err = cli(run_args(take, "--max-frames", "3", **extra))
        rc_cal, _, err_cal = cli(["calibrate", "--left", take / "boards" / "left_*.png", "--right",
                                  take / "boards" / "right_*.png", "--board", "9x6", "--square", "25",
                                  "--out", tmp_path / "stereo.yaml"])
    finally:
        os.umask(old)
    assert rc == 0 and rc_cal == 0, err + err_cal
    for p in [*extra.values(), tmp_path / "stereo.yaml"]:
        assert (p.stat().st_mode & 0o777) == 0o640, (p, oct(p.stat().st_mode))


def test_synthetic_videos_follow_the_umask(tmp_path):
    """The synthetic sessions' AVIs are written by VideoSink, like `run --video`."""
    from handrecon.view.video_sink import VideoSink

    old = os.umask(0o022)
    try:
        with VideoSink(tmp_path / "left.avi", 30.0, (64, 48)) as sink:
            sink.write(np.zeros((48, 64, 3), np.uint8))
    finally:
        os.umask(old)
    assert ((tmp_path / "left.avi").stat().st_mode & 0o777) == 0o644

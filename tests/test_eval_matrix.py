"""The evaluation harness's own judgements: autotune verdicts and goal checks (no rendering)."""

from __future__ import annotations

import json

import numpy as np
import yaml

from handrecon import FINGERS
from handrecon.evaluate.matrix import _ranges, autotune_check, misses, scenarios

TRUE_UV = {"thumb": (500.0, 220.0), "index": (420.0, 114.0), "middle": (388.0, 99.0),
           "ring": (356.0, 113.0), "little": (324.0, 152.0)}


def _session(tmp_path):
    session = tmp_path / "session"
    session.mkdir()
    rec = {"frame": 0, "markers": {f: {"xyz": [0, 0, 450], "uv_left_raw": list(uv), "uv_right_raw": list(uv),
                                       "visible_left": 1.0, "visible_right": 1.0} for f, uv in TRUE_UV.items()},
           "joints": {}}
    (session / "truth.jsonl").write_text(json.dumps(rec) + "\n")
    return session


def _colors(tmp_path, seeds):
    markers = {f: {"hue_bins": [0] * 16, "selected_bins": [0, 15], "sat_range": [120, 255], "val_min": 40,
                   "seed_uv": list(seeds[f])} for f in FINGERS}
    p = tmp_path / "colors.yaml"
    p.write_text(yaml.safe_dump({"markers": markers}))
    return p


def test_autotune_check_accepts_seeds_on_the_right_markers(tmp_path):
    seeds = {f: (u + 1.5, v - 1.0) for f, (u, v) in TRUE_UV.items()}
    r = autotune_check(_colors(tmp_path, seeds), _session(tmp_path), "classic")
    assert r["ok"]
    assert all(v["verdict"] == "ok" for v in r["per"].values())


def test_autotune_check_names_swaps_and_background_blobs(tmp_path):
    seeds = dict(TRUE_UV)
    seeds["index"], seeds["ring"] = TRUE_UV["ring"], TRUE_UV["index"]  # swapped names
    seeds["thumb"] = (170.0, 190.0)  # nowhere near a marker
    r = autotune_check(_colors(tmp_path, seeds), _session(tmp_path), "classic")
    assert not r["ok"]
    assert r["per"]["index"]["verdict"] == "named index but is ring"
    assert r["per"]["ring"]["verdict"] == "named ring but is index"
    assert r["per"]["thumb"]["verdict"].startswith("background blob")
    assert r["per"]["middle"]["verdict"] == "ok"


def test_misses_reports_each_goal():
    per = {f: {"reacquire": [], "wrong": 0, "wrong_frames": "", "phantom": 0, "phantom_frames": ""} for f in FINGERS}
    per["ring"]["reacquire"] = [{"at": 107, "frames": 6}]
    r = {"steps": {"calibrate": {"rc": 0, "s": 1, "err": ""}},
         "score": {"tip_rmse": 2.0, "tracked": 0.9, "init": None}, "per": per}
    text = "\n".join(misses(r))
    assert "tip RMSE 2.00" in text and "tracked 90.0" in text and "never initialised" in text
    assert "ring re-acquired after 6 frames" in text
    r["score"] = {"tip_rmse": 1.0, "tracked": 0.995, "init": 9}
    per["ring"]["reacquire"] = [{"at": 107, "frames": 2}]
    assert misses(r) == []


def test_ranges_and_quick_subset():
    assert _ranges([3, 4, 5, 9, 11, 12]) == "3-5,9,11-12"
    assert _ranges([]) == ""
    names = [s.name for s in scenarios(quick=True)]
    assert len(names) == 6 and "default" in names
    assert {s.group for s in scenarios(quick=True)} == {"base", "realism"}
    assert len({s.name for s in scenarios()}) == len(scenarios())  # folders must not collide


def test_the_original_scenarios_are_unchanged_and_the_realism_ones_complete():
    """The base group renders exactly what it did (names and specs: their figures stay
    comparable); the realism group has what the issues ask, and every reference exists."""
    from handrecon.synth.session import SessionSpec

    base = {s.name: s for s in scenarios(group="base")}
    assert list(base) == ["default", "seed1", "seed2", "seed3", "warm", "alt", "clutter", "moving",
                          "warm_moving", "dim", "fast", "wide", "long", "toe5", "hd720"]
    assert base["default"].spec == SessionSpec()  # the demo's session, options off
    for s in base.values():
        sp = s.spec
        assert (sp.timing, sp.exposure, sp.lookalikes, sp.palm_motion, sp.palm_markers, sp.pinch,
                sp.rigid_palm, sp.background.photo) == (None, None, None, None, 0, (), False, None)
    real = {s.name: s for s in scenarios(group="realism")}
    names = set(real) | set(base)
    assert all(s.reference in names for s in real.values() if s.reference)
    photos = [s for s in real.values() if s.spec.background.photo]
    assert len({s.spec.background.photo for s in photos}) >= 4 and len({s.spec.seed for s in photos}) >= 4
    assert any(s.spec.base_gain < 0.6 for s in photos) and any(s.spec.speed > 2 for s in photos)
    looks = [s.spec for s in real.values() if s.spec.lookalikes]
    assert {(sp.lookalikes.depth, sp.occlusion is None) for sp in looks} >= {
        ("same", True), ("same", False), ("behind", True), ("behind", False)}
    offsets = {(s.spec.timing.offset_frames, s.spec.timing.drift_frames, s.spec.timing.timestamps)
               for s in real.values() if s.spec.timing and s.reference == "sync"}
    assert offsets >= {(0.25, 0.0, True), (0.5, 0.0, True), (-0.3, 0.0, True), (0.0, 0.5, True), (0.0, 0.5, False)}
    assert {s.spec.palm_markers for s in real.values() if s.spec.palm_motion} >= {0, 1, 3}
    assert any(s.spec.exposure for s in real.values()) and any(s.spec.pinch for s in real.values())


def test_the_palm_pose_error_is_the_relative_rotation_and_the_translation_difference():
    """A palm reported turned 3 degrees about Z and 2 mm off from an identity truth."""
    from handrecon.evaluate.matrix import palm_error

    truth, recs = [], {}
    bases = {f: [[0.0, 0.0, 450.0]] * 4 for f in ("thumb", "index", "middle", "ring", "little")}
    bases["index"] = [[20.0, 0.0, 450.0]] * 4
    bases["little"] = [[-20.0, 0.0, 450.0]] * 4  # the four bases' mean: (0, 0, 450)
    for k in range(8):
        truth.append({"frame": k, "palm": {"R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 0]},
                      "joints": bases})
        c, s = np.cos(np.radians(3)), np.sin(np.radians(3))
        recs[k] = {"palm": {"R": [[c, -s, 0], [s, c, 0], [0, 0, 1]], "t": [0, 2.0, 0]}}
    e = palm_error(recs, truth)
    # Turned about the optical axis through the palm: the palm itself is only 2 mm off.
    assert abs(e["rot_deg_median"] - 3.0) < 1e-6 and abs(e["palm_mm_median"] - 2.0) < 1e-9 and e["frames"] == 8
    recs = {k: {"palm": {"R": [[c, 0, s], [0, 1, 0], [-s, 0, c]], "t": [0, 0, 0]}} for k in range(8)}
    e = palm_error(recs, truth)  # about Y through the camera: the palm swings 450 * sin(3 deg) aside
    assert abs(e["palm_mm_median"] - 2 * 450 * np.sin(np.radians(1.5))) < 1e-9


def test_a_render_is_reused_only_by_the_rendering_code_that_made_it(tmp_path):
    """The reuse stamp holds the rendering modules' source hash: an edit to any of them
    renders the scenario again, instead of scoring a session an older renderer made."""
    import shutil
    from pathlib import Path

    import handrecon
    from handrecon.evaluate.matrix import scenarios
    from handrecon.synth.session import _RENDERER, renderer_version

    pkg = Path(handrecon.__file__).parent
    for m in _RENDERER:
        (tmp_path / m).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(pkg / f"{m}.py", tmp_path / f"{m}.py")
    shutil.copytree(pkg / "synth" / "backgrounds", tmp_path / "synth" / "backgrounds")
    before = renderer_version(tmp_path)
    assert before == renderer_version()
    with open(tmp_path / "synth" / "scene.py", "a") as f:
        f.write("\n# a change\n")
    assert renderer_version(tmp_path) != before
    # A changed background photo renders again too.
    shutil.copy(pkg / "synth" / "scene.py", tmp_path / "synth" / "scene.py")
    assert renderer_version(tmp_path) == before
    photo = sorted((tmp_path / "synth" / "backgrounds").glob("*.jpg"))[0]
    photo.write_bytes(photo.read_bytes() + b"\0")
    assert renderer_version(tmp_path) != before
    assert renderer_version() in scenarios(quick=True)[0].stamp()


def test_a_reseeded_scenario_moves_every_seed_and_nothing_else() -> None:
    from dataclasses import replace

    from handrecon.evaluate.matrix_scenarios import realism_scenarios, reseeded

    for s in realism_scenarios():
        r = reseeded(s, 100)
        assert r.name == f"{s.name}_s100" and r.reference is None and r.group == s.group
        assert r.spec.seed == s.spec.seed + 100
        for key in ("background", "lookalikes", "palm_motion"):
            a, b = getattr(s.spec, key), getattr(r.spec, key)
            assert (a is None) == (b is None)
            if a is not None:
                assert b.seed == a.seed + 100 and replace(b, seed=a.seed) == a
        back = {"seed": s.spec.seed, **{k: getattr(s.spec, k) for k in ("background", "lookalikes", "palm_motion")}}
        assert replace(r.spec, **back) == s.spec  # nothing but the seeds moved

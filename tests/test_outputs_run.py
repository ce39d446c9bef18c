"""A replayed take into other programs: an LSL inlet, OSC servers (both schemes) and the
mocap files, each read back by an independent library and compared with the points file.
Streams on loopback only."""

from __future__ import annotations

import csv
import math
import os
import threading
import time
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from handrecon import FINGERS
from handrecon.cli.app import main
from handrecon.loop.points_file import read_points, validate_record
from clitools import run_args
from mocap_oracles import bvh_joint_positions, quat_to_matrix

# liblsl's data connection breaks off on machines without IPv6 unless its config disables
# IPv6; liblsl reads the file named by LSLAPICFG once, at its first use in the process.
_LSL_CFG = Path(__file__).with_name("lsl_api.cfg")
os.environ.setdefault("LSLAPICFG", str(_LSL_CFG))

JOINTS = ("base", "p1", "p2", "tip")
PINCHERS = FINGERS[1:]


def _run_args(folder: Path, *flags: str) -> list[str]:
    return run_args(folder, "--no-render", *flags)


class _Collector:
    """A python-osc UDP server on loopback keeping every packet it receives (with its
    bundle's time tag)."""

    def __init__(self) -> None:
        from pythonosc import osc_bundle, osc_packet, osc_server
        from pythonosc.dispatcher import Dispatcher

        self.packets: list = []
        self.tags: list = []
        outer = self

        class Keep(Dispatcher):
            def call_handlers_for_packet(self, data, client_address):
                outer.packets.append(osc_packet.OscPacket(data))
                outer.tags.append(osc_bundle.OscBundle(data).timestamp)
                return []

        self.server = osc_server.ThreadingOSCUDPServer(("127.0.0.1", 0), Keep())
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        time.sleep(0.3)  # the last datagrams
        self.server.shutdown()
        self.server.server_close()


class _LslReader:
    """Resolves the stream by name, connects, and pulls everything until told to stop."""

    def __init__(self, name: str) -> None:
        self.name, self.samples, self.stamps, self.info, self.error = name, [], [], None, None
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        import pylsl
        try:
            found = pylsl.resolve_byprop("name", self.name, timeout=60)
            inlet = pylsl.StreamInlet(found[0], max_buflen=60)
            self.info = inlet.info(timeout=10)
            inlet.open_stream(timeout=10)
            quiet_since = None
            while True:
                chunk, stamps = inlet.pull_chunk(timeout=0.2)
                self.samples += chunk
                self.stamps += stamps
                if chunk:
                    quiet_since = None
                elif self.done.is_set():
                    quiet_since = quiet_since or time.monotonic()
                    if time.monotonic() - quiet_since > 2.0:
                        break
        except Exception as exc:  # reported by the test
            self.error = exc


@pytest.fixture(scope="module")
def replays(take_session, tmp_path_factory):
    """Run A: LSL + OSC (handrecon scheme) + C3D, CSV, BVH + points. Run B: OSC in the VMC
    scheme, smoothing on, points."""
    out = tmp_path_factory.mktemp("outputs")
    name = f"handrecon-test-{os.getpid()}"
    osc_a, osc_b = _Collector(), _Collector()
    lsl = _LslReader(name)
    files = {k: out / f"take.{k}" for k in ("c3d", "csv", "bvh")}
    try:
        rc_a = main(_run_args(take_session, "--points", str(out / "a.jsonl"), "--lsl", name,
                             "--lsl-wait", "60", "--osc", f"127.0.0.1:{osc_a.port}",
                             "--c3d", str(files["c3d"]), "--csv", str(files["csv"]),
                             "--bvh", str(files["bvh"])))
        rc_b = main(_run_args(take_session, "--points", str(out / "b.jsonl"), "--osc",
                             str(osc_b.port), "--osc-scheme", "vmc", "--smooth", "one-euro"))
    finally:
        lsl.done.set()
        lsl.thread.join(timeout=30)
        osc_a.close()
        osc_b.close()
    assert rc_a == 0 and rc_b == 0
    return {"a": read_points(out / "a.jsonl"), "b": read_points(out / "b.jsonl"), "files": files,
            "lsl": lsl, "osc_a": osc_a.packets, "osc_b": osc_b.packets, "osc_a_tags": osc_a.tags,
            "points_a": out / "a.jsonl",
            "session": take_session}


def _close(got, want, tol):
    """Equal within tol, NaN where the points file has null."""
    if want is None:
        return all(math.isnan(g) for g in got)
    return np.allclose(got, want, atol=tol, rtol=0)


def test_every_record_is_valid_and_carries_pinch(replays):
    recs = replays["a"]
    assert len(recs) == 75 and all(validate_record(r) == [] for r in recs)
    for r in recs:
        assert set(r["pinch"]) == set(PINCHERS) and "raw_xyz" not in r
        for f in PINCHERS:
            gap = r["pinch_mm"][f]
            if gap is not None and (gap < 15 or gap > 25):
                assert r["pinch"][f] == (gap < 15)


# ----------------------------------------------------------------------------- LSL

def test_lsl_inlet_receives_the_points(replays):
    lsl, recs = replays["lsl"], replays["a"]
    assert lsl.error is None, lsl.error
    assert len(lsl.samples) == len(recs)
    info = lsl.info
    assert info.type() == "MoCap" and info.nominal_srate() == pytest.approx(30.0)
    assert info.channel_count() == 5 * 4 + 20 * 3 + 8
    ch = info.desc().child("channels").child("channel")
    first = [(ch.child_value("label"), ch.child_value("marker"), ch.child_value("type"), ch.child_value("unit"))]
    for _ in range(3):
        ch = ch.next_sibling()
        first.append((ch.child_value("label"), ch.child_value("marker"), ch.child_value("type"),
                      ch.child_value("unit")))
    assert first == [("thumb_marker_X", "thumb_marker", "PositionX", "meters"),
                     ("thumb_marker_Y", "thumb_marker", "PositionY", "meters"),
                     ("thumb_marker_Z", "thumb_marker", "PositionZ", "meters"),
                     ("thumb_marker_Confidence", "thumb_marker", "Confidence", "normalized")]
    conf = {"tracked": 1.0, "predicted": 0.5, "lost": 0.0}
    for s, r in zip(lsl.samples, recs):
        s = np.asarray(s, float)
        for i, f in enumerate(FINGERS):
            m = r["markers"][f]
            assert _close(s[4 * i:4 * i + 3] * 1000, m["xyz"], 1e-3)
            assert s[4 * i + 3] == conf[m["state"]]
        joints = s[20:80].reshape(5, 4, 3) * 1000
        for i, f in enumerate(FINGERS):
            assert _close(joints[i].ravel(), None if r["joints"][f] is None else np.ravel(r["joints"][f]), 1e-3)
        assert list(s[80:84]) == [float(r["pinch"][f]) for f in PINCHERS]
    # Time stamps: the stream's start plus each pair's t.
    t = np.array([r["t"] for r in recs])
    np.testing.assert_allclose(np.diff(lsl.stamps), np.diff(t), atol=1e-6)


# ----------------------------------------------------------------------------- OSC

def test_osc_messages_parse_to_the_points(replays):
    packets, recs = replays["osc_a"], replays["a"]
    assert len(packets) == len(recs)
    for pkt, r in zip(packets, recs):
        msgs = {m.message.address: list(m.message.params) for m in pkt.messages}
        assert msgs["/handrecon/frame"][:2] == [r["frame"], pytest.approx(r["t"], abs=1e-6)]
        for f in FINGERS:
            m = r["markers"][f]
            x, y, z, state = msgs[f"/handrecon/tip/{f}"]
            assert _close([x, y, z], m["xyz"], 1e-3)
            assert state == {"tracked": 2, "predicted": 1, "lost": 0}[m["state"]]
            for k, j in enumerate(JOINTS):
                want = None if r["joints"][f] is None else r["joints"][f][k]
                assert _close(msgs[f"/handrecon/joint/{f}/{j}"], want, 1e-3)
        for f in PINCHERS:
            on, gap = msgs[f"/handrecon/pinch/{f}"]
            assert on == int(r["pinch"][f]) and _close([gap], r["pinch_mm"][f], 1e-3)
    # Bundles in frame order, their time tags spaced as the take's t.
    assert [int(p.messages[0].message.params[0]) for p in packets] == [r["frame"] for r in recs]
    t = np.array([r["t"] for r in recs])
    np.testing.assert_allclose(np.diff(replays["osc_a_tags"]), np.diff(t), atol=1e-5)


def _vmc_fk(bones: dict[str, list], finger: str) -> np.ndarray:
    """(4, 3) base, P1, P2, tip of one finger, metres in the hand's Unity frame, by forward
    kinematics of its three VMC bones (position: offset from the parent; rotation: local,
    quaternion x y z w). The tip: the distal bone's own length along its rest direction,
    the phalanges being equal (the distal's offset from P1 is that rest vector)."""
    names = [f"Right{finger.capitalize()}{b}" for b in ("Proximal", "Intermediate", "Distal")]
    R, p, pts = np.eye(3), np.zeros(3), []
    for k, n in enumerate(names):
        args = bones[n]
        p = p + R @ np.array(args[0:3])
        R = R @ quat_to_matrix(args[3:7])
        pts.append(p)
    pts.append(p + R @ np.array(bones[names[2]][0:3]))
    return np.array(pts)


def test_vmc_bones_pose_the_points_file_joints(replays):
    packets, recs = replays["osc_b"], replays["b"]
    assert len(packets) == len(recs)
    # Unity's frame for a right hand in the T-pose, from the hand frame H (SPEC): fingers
    # (y_H) along +x, palm side (z_H) down, thumb side (x_H) forward; H from the camera.
    H_from_cam = np.diag([1.0, -1.0, -1.0])
    unity_from_h = np.array([[0, 1, 0], [0, 0, -1], [1, 0, 0]], float)
    posed = 0
    for pkt, r in zip(packets, recs):
        addrs = [m.message.address for m in pkt.messages]
        assert addrs[:2] == ["/VMC/Ext/OK", "/VMC/Ext/T"]
        bones = {m.message.params[0]: list(m.message.params[1:]) for m in pkt.messages
                 if m.message.address == "/VMC/Ext/Bone/Pos"}
        for f in FINGERS:
            if r["joints"][f] is None or not bones:
                continue
            got = _vmc_fk(bones, f)
            want = (np.asarray(r["joints"][f]) @ H_from_cam.T @ unity_from_h.T) / 1000.0
            # Translation-free: the phalanges as vectors (the palm's origin is the receiver's).
            np.testing.assert_allclose(np.diff(got, axis=0), np.diff(want, axis=0), atol=2e-6)
            posed += 1
    assert posed > 0.8 * 5 * len(recs)


# ----------------------------------------------------------------------------- smoothing

def test_smoothing_keeps_the_raw_points_and_filters_what_is_written(replays):
    """Run B smoothed: its raw_xyz are run A's points (the tracker is deterministic), and its
    xyz are those raw points through the authors' reference 1 euro filter on the take's t."""
    from OneEuroFilter import OneEuroFilter as Reference

    a, b = replays["a"], replays["b"]
    assert all("raw_xyz" in r for r in b)
    for ra, rb in zip(a, b):
        for f in FINGERS:
            assert rb["raw_xyz"][f] == ra["markers"][f]["xyz"]
    for f in FINGERS:
        filters = None
        for rb in b:
            raw = rb["raw_xyz"][f]
            if raw is None:
                filters = None
                assert rb["markers"][f]["xyz"] is None
                continue
            if filters is None:
                filters = [Reference(freq=30.0, mincutoff=1.0, beta=0.05, dcutoff=1.0) for _ in range(3)]
            # The take's own clock (30 fps video; the file rounds t to 0.1 ms), from 1 s:
            # the reference reads a time stamp of 0 as "none".
            want = [flt(v, rb["frame"] / 30.0 + 1.0) for flt, v in zip(filters, raw)]
            np.testing.assert_allclose(rb["markers"][f]["xyz"], want, atol=1e-3)
    moved = max(abs(rb["markers"]["index"]["xyz"][2] - ra["markers"]["index"]["xyz"][2])
                for ra, rb in zip(a, b) if rb["markers"]["index"]["xyz"] and ra["markers"]["index"]["xyz"])
    assert moved > 0.1  # the filter did something


# ----------------------------------------------------------------------------- files

def _baseline_from_yaml(path: Path) -> float:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    T = fs.getNode("T").mat().ravel()
    fs.release()
    return float(np.linalg.norm(T))


def test_c3d_reads_back_with_the_library(replays):
    import c3d

    recs, path = replays["a"], replays["files"]["c3d"]
    B = _baseline_from_yaml(replays["session"] / "stereo.yaml")
    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "No analog data found": there is none
        reader = c3d.Reader(fh)
        labels = [s.strip() for s in reader.point_labels]
        assert labels == [f"{f}_marker" for f in FINGERS] + [f"{f}_{j}" for f in FINGERS for j in JOINTS]
        assert reader.point_rate == pytest.approx(30.0)
        assert reader.get("POINT:UNITS").string_value.strip() == "mm"
        frames = [p for _, p, _ in reader.read_frames()]
    assert len(frames) == len(recs)
    gaps = residuals = 0
    for p, r in zip(frames, recs):
        for i, f in enumerate(FINGERS):
            m = r["markers"][f]
            if m["state"] != "tracked":
                assert p[i, 3] == -1 and not p[i, :3].any()
                gaps += 1
                continue
            np.testing.assert_allclose(p[i, :3], m["xyz"], atol=1e-3)
            (ul, vl), (ur, vr) = m["uv_left"], m["uv_right"]
            assert p[i, 3] == pytest.approx(abs(vl - vr) * B / (ul - ur), abs=0.011)
            assert p[i, 4] == 0b11  # both views saw it
            residuals += p[i, 3] > 0
        for i, f in enumerate(FINGERS):
            for k in range(4):
                row = p[5 + 4 * i + k]
                if r["joints"][f] is None:
                    assert row[3] == -1
                else:
                    np.testing.assert_allclose(row[:3], r["joints"][f][k], atol=1e-3)
                    assert row[3] == 0 and row[4] == 0  # computed, not measured
    assert residuals > 0 and gaps > 0  # the take has an occlusion


def test_csv_rows(replays):
    recs, path = replays["a"], replays["files"]["csv"]
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(recs)
    assert list(rows[0])[:5] == ["frame", "time_s", "thumb_marker_x", "thumb_marker_y", "thumb_marker_z"]
    for row, r in zip(rows, recs):
        assert int(row["frame"]) == r["frame"] and float(row["time_s"]) == pytest.approx(r["t"], abs=1e-4)
        for f in FINGERS:
            m = r["markers"][f]
            cells = [row[f"{f}_marker_{a}"] for a in "xyz"]
            if m["state"] == "tracked":
                assert [float(c) for c in cells] == pytest.approx(m["xyz"], abs=1e-3)
            else:
                assert cells == ["", "", ""]
            assert row[f"{f}_state"] == m["state"]
            for k, j in enumerate(JOINTS):
                cells = [row[f"{f}_{j}_{a}"] for a in "xyz"]
                if r["joints"][f] is None:
                    assert cells == ["", "", ""]
                else:
                    assert [float(c) for c in cells] == pytest.approx(r["joints"][f][k], abs=1e-3)
        for f in PINCHERS:
            assert row[f"pinch_{f}"] == str(int(r["pinch"][f]))


def test_bvh_forward_kinematics_reproduces_the_joints(replays):
    recs, path = replays["a"], replays["files"]["bvh"]
    pos, frame_time = bvh_joint_positions(path)
    assert len(pos) == len(recs) and frame_time == pytest.approx(1 / 30, abs=1e-6)
    checked = 0
    for k, r in enumerate(recs):
        for f in FINGERS:
            if r["joints"][f] is not None:
                np.testing.assert_allclose(pos[k][f], r["joints"][f], atol=0.1)
                checked += 1
    assert checked > 0.8 * 5 * len(recs)


def test_export_of_the_points_file_equals_the_runs_files(replays, tmp_path):
    recs_path = replays["points_a"]
    out = {k: tmp_path / f"e.{k}" for k in ("c3d", "csv", "bvh")}
    s = replays["session"]
    assert main(["export", str(recs_path), "--c3d", str(out["c3d"]), "--csv", str(out["csv"]),
                 "--bvh", str(out["bvh"]), "--calib", str(s / "stereo.yaml"),
                 "--hand", str(s / "hand.yaml")]) == 0
    for k in ("csv", "bvh", "c3d"):
        assert out[k].read_bytes() == replays["files"][k].read_bytes(), k

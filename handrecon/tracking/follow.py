"""Following: every marker's state moves on with the frame's decision (the tracker's step 5).

A marker tracked on a pair takes the pair's 3D point; its velocity is smoothed from the
last frame's; each view's window following moves on with its blob (and renews the view's
look every few clean frames); each view that measured the ball on its limb adds a sample
of the ball's size (r_px * distance / f: one ball has one size at one depth). A marker one
view measured is *predicted* at that view's ray and the predicted depth; one no view
measured moves on its velocity, after two frames with the hand (a finger moves with its
hand), and is *lost* after ``lost_after`` frames. A view that did not measure a marker is
put where its 3D estimate projects, so its window opens there next frame.
"""

from __future__ import annotations

import math

import numpy as np

from handrecon.core.numeric import median_point
from handrecon.markers.detect import Blob
from handrecon.markers.look import cut_template
from handrecon.stereo.rectify import Rectifier
from handrecon.tracking.projection import RawProjector
from handrecon.tracking.state import (MarkerTrack, StereoMarker, TrackerConfig, ViewReport, camera_distances,
                                      damped, view_report)

_LOOK_RENEW = 4  # frames between cuts of a marker's look (it changes slowly)


class Follower:
    """The following of one tracker's markers: its settings, the rectification and the
    compiled projection into both views (raw px), focal px per view and the right
    camera's centre (mm, left camera frame)."""

    def __init__(self, cfg: TrackerConfig, rect: Rectifier, projector: RawProjector,
                 focal: tuple[float, float], right_centre: tuple[float, float, float]) -> None:
        self.cfg, self.rect, self.projector = cfg, rect, projector
        self.focal, self.right_centre = focal, right_centre
        self.frame = 0
        self._shift: dict[str, tuple[float, float, float] | None] = {}

    def commit(self, tracks: dict[str, MarkerTrack], names: list[str], decided: dict[str, tuple], images,
               frame: int, shift: dict[str, tuple[float, float, float] | None]) -> dict[str, StereoMarker]:
        """Move every marker's state on with frame ``frame``'s decisions (name -> the
        tracker's decision: a pair, one view's point, or none), ``images`` the pair's raw
        views; ``shift``: the right view's time shift per marker (None: unaligned). The
        report per marker, in ``names``' order."""
        self.frame, self._shift = frame, shift
        cfg = self.cfg
        out: dict[str, StereoMarker] = {}
        for n in names:
            d = decided.get(n)
            if d is not None and d[0] == "pair":
                out[n] = self._commit_pair(tracks[n], d, images)
        if len(out) == len(names):
            return out  # all tracked (the usual): in the names' order already
        unseen: list[tuple[str, str]] = []
        for n in names:
            if n in out:
                continue
            t = tracks[n]
            d = decided.get(n)
            t.streak = 0
            t.since += 1
            if d is not None:  # one view measured it
                _, v, b, X = d
                t.vel = damped(t.vel)
                t.xyz, t.state, t.unseen = X, "predicted", 0
                self._advance_view(t, v, b, False, images[v])
                t.views[1 - v].missing += 1
            else:
                t.unseen += 1
                for vm in t.views:
                    vm.missing += 1
                if t.xyz is not None and t.state != "lost":
                    # On its own path for a frame or two; beyond that with the hand: a finger
                    # moves with its hand, and its own last velocity (damped) would fling it
                    # off over a long gap.
                    hand = self._hand_velocity([tracks[m] for m in out]) if t.since > 2 else None
                    t.vel = hand if hand is not None else damped(t.vel)
                    t.xyz = t.xyz + t.vel
                    t.state = "predicted"
            if t.state != "lost" and t.unseen > cfg.lost_after:
                t.state = "lost"
                t.vel = (0.0, 0.0, 0.0)
                for vm in t.views:
                    vm.uv, vm.vel = None, (0.0, 0.0)
            unseen.append((n, "one view" if d is not None else "motion"))
        self._place_unseen([(tracks[n], s) for n, s in unseen], out)
        return {n: out[n] for n in names}

    def _commit_pair(self, t: MarkerTrack, d: tuple, images) -> StereoMarker:
        """A marker tracked this frame on pair ``d``: its 3D and per-view state move on."""
        _, bl, br, p, source = d
        X = p.xyz
        # Plain floats: the same arithmetic as numpy's, at a tenth of its cost.
        x, y, z = Xf = X.tolist()
        if t.since == 0 and t.xyz is not None:
            a = self.cfg.velocity_alpha
            c = 1 - a
            (x0, y0, z0), (vx, vy, vz) = t.xyz.tolist(), t.vel
            t.vel = (a * (x - x0) + c * vx, a * (y - y0) + c * vy, a * (z - z0) + c * vz)
        else:
            t.vel = (0.0, 0.0, 0.0)
        t.xyz, t.since, t.unseen, t.seen, t.state = X, 0, 0, True, "tracked"
        t.streak += 1
        search = source == "search"
        self._advance_view(t, 0, bl, search or bl.found_by != "window", images[0])
        self._advance_view(t, 1, br, search or br.found_by != "window", images[1])
        self._learn_size(t, bl, br, Xf)
        rep = self._report(t, p.uv_left, p.uv_right, p.row_error, source)
        rep.unaligned = t.name in self._shift and self._shift[t.name] is None
        return rep

    @staticmethod
    def _hand_velocity(tracked: list[MarkerTrack]) -> tuple[float, float, float] | None:
        """mm per frame (three floats): the median velocity of the markers tracked this
        frame and the one before (how the hand moves), or None with fewer than two."""
        vs = [t.vel for t in tracked if t.streak >= 2]
        return tuple(median_point(vs).tolist()) if len(vs) >= 2 else None

    def _place_unseen(self, tracks: list[tuple[MarkerTrack, str]], out: dict[str, StereoMarker]) -> None:
        """Predicted markers: each view that did not measure the marker is put where its
        3D estimate projects, moving as its 3D velocity does (one projection for all)."""
        live = [(t, s) for t, s in tracks if t.state != "lost" and t.xyz is not None]
        for t, _ in tracks:
            if all(t is not x for x, _ in live):
                out[t.name] = StereoMarker("lost", ViewReport(None, "lost", (0, 0, 0, 0)),
                                           ViewReport(None, "lost", (0, 0, 0, 0)))
        if not live:
            return
        X = np.array([t.xyz for t, _ in live])
        now_r = self.rect.project_rectified(X)
        now = self.projector.project(X)
        nxt = self.projector.project(X + np.array([t.vel for t, _ in live]))
        for k, (t, source) in enumerate(live):
            for v, vm in enumerate(t.views):
                if vm.missing == 0:
                    continue
                p, q = now[v][k], nxt[v][k]
                if np.isfinite(p).all() and np.isfinite(q).all():
                    vm.uv, vm.vel = p.copy(), tuple((q - p).tolist())
            ul, ur = now_r[0][k], now_r[1][k]
            out[t.name] = self._report(t, tuple(ul.tolist()) if np.isfinite(ul).all() else None,
                                       tuple(ur.tolist()) if np.isfinite(ur).all() else None, None, source)

    def _advance_view(self, t: MarkerTrack, v: int, b: Blob, jumped: bool, image: np.ndarray) -> None:
        """One view measured the marker at blob ``b``: its window following moves on
        (velocity from the last frame it measured it; none across a jump to a place found
        by other means than the window), and its look is renewed every few clean frames."""
        vm = t.views[v]
        uv, last = b.uv, vm.uv
        if last is None or jumped:
            vm.vel = (0.0, 0.0)
        else:
            (x, y), (px, py) = uv.tolist(), last.tolist()
            if vm.missing == 0:
                a = self.cfg.velocity_alpha
                c = 1 - a
                vx, vy = vm.vel
                vm.vel = (a * (x - px) + c * vx, a * (y - py) + c * vy)
            else:
                k = vm.missing + 1
                vm.vel = (0.5 * (x - px) / k, 0.5 * (y - py) / k)
        area, new = vm.area, b.area
        jump = new / area if area > 0 else 1.0
        vm.area = area = new if area <= 0 or jumped else 0.7 * area + 0.3 * new
        vm.uv = uv  # not copied: a blob is made anew each frame and its centre never changed in place
        vm.missing = 0
        vm.last_frame = frame = self.frame
        vm.window = b.window
        # Its look from its own clean measurements only: a look cut where a look was found
        # would carry that match's error on.
        if not jumped and 0.8 <= jump <= 1.25 and (vm.look is None or frame - vm.look.frame >= _LOOK_RENEW):
            tpl = cut_template(image, uv, vm.radius, frame)
            if tpl is not None:
                vm.look = tpl
        t.views[1 - v].peer_area = area

    def _learn_size(self, t: MarkerTrack, bl: Blob, br: Blob, X: list[float]) -> None:
        """A view that measured the ball on its limb gives its radius in mm as that camera
        sees it: r_px * distance / f. Taken where the blob fills much of its limb circle (a
        ball partly hidden by its own finger still shows its limb), and, where both views
        measured a limb, where they see about one radius (else one limb fit is off). ``X``:
        (3,) mm as three floats."""
        pi = math.pi
        ok_l = bl.limb and 0.6 <= bl.area / (pi * bl.radius * bl.radius) <= 1.1
        ok_r = br.limb and 0.6 <= br.area / (pi * br.radius * br.radius) <= 1.1
        if ok_l and ok_r and abs(math.log(bl.radius / br.radius)) > 0.5 * self.cfg.size_tol:
            return
        d0, d1 = camera_distances(X, self.right_centre)
        if ok_l:
            t.learn_radius(0, bl.radius * d0 / self.focal[0])
        if ok_r:
            t.learn_radius(1, br.radius * d1 / self.focal[1])

    def _report(self, t: MarkerTrack, uv_l, uv_r, row_error, source: str) -> StereoMarker:
        l, r = t.views
        return StereoMarker(t.state, view_report(l), view_report(r), uv_l, uv_r,
                            None if t.xyz is None else t.xyz.copy(), row_error, source=source)


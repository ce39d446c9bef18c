"""The stereo marker tracker: detect per view, pair, label with the hand, follow.

Every frame pair:

1. **Detect per view** (:mod:`handrecon.markers.detect`): each marker with a position gets
   a window around its prediction in each view (:mod:`.windows`), gated and searched
   with CAMSHIFT; its blob's centre is put on the ball's limb.
2. **Pair** (:mod:`handrecon.stereo.pairing`): each marker's candidate blobs in the left
   view are paired with its candidates in the right view whose rectified row agrees, and
   each pair is triangulated.
3. **Label with the hand** (:mod:`.label`): a pair is the marker only where the hand
   allows it (reach, plane), where the marker can have moved to, and where the ball has
   the size its learnt radius gives at that depth; the best such pair is taken.
4. **Recover and search**: a marker its windows did not give is sought by its look on
   its epipolar row where one view still holds it cleanly (:mod:`.look_recovery`, a
   marker in front of an object of its colour), and otherwise only inside its finger's
   reachable set projected into each view (:mod:`.search`); what the search finds is
   measured by a window at once and judged like any pair.
5. **Follow** (:mod:`.follow`): tracked markers move their 3D and per-view state on; a
   marker one view measures (its ray at the predicted depth) or none does (its motion)
   is *predicted*, and *lost* after ``lost_after`` frames.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from handrecon.core.numeric import median, median_point
from handrecon.hand.reach import HandReach
from handrecon.markers.colors import ColorModel, MarkerColor
from handrecon.markers.detect import Blob, Detector, ViewMarker, Window
from handrecon.markers.layout import choose_layout, plausible, reference_radius, seeds_of, unary_cost
from handrecon.markers.look import cut_template
from handrecon.markers.search import MAX_CANDIDATES, Candidate, find_candidates
from handrecon.markers.segment import channel_luts, hsv_boxes
from handrecon.stereo.pairing import pair_candidates, pair_groups
from handrecon.stereo.reproject import warm_up as triangulation_warm_up
from handrecon.stereo.rectify import Rectifier
from handrecon.stereo.time_align import PairTiming, ViewTrack, shifts
from handrecon.stereo.time_align import warm_up as sync_warm_up
from handrecon.tracking.label import (Scene, best_pair, dist, hand_excess, size_error,
                                      window_candidates)
from handrecon.tracking.follow import Follower
from handrecon.tracking.look_recovery import find_by_look, find_near_prediction, find_on_row, looks_like
from handrecon.tracking.persistence import ColourPersistence
from handrecon.tracking.projection import RawProjector, warm_up as _warm_projection
from handrecon.tracking.search import as_blob, project_region, rectified, region_points, row_bands, warm_up as _warm_search
from handrecon.tracking.shading_search import ball_by_shading
from handrecon.tracking.state import MarkerTrack, StereoMarker, TrackerConfig
from handrecon.tracking.windows import expect_areas, view_windows

_MAX_ALIGN_ERR_PX = 2.0  # the row tolerance grows by at most this for a moved right observation
_OFFSET_ROW_PX = 20.0  # rows further apart than this are two things, not one ball at two times


class StereoTracker:
    """Both views of one take. ``update`` -> {marker: :class:`StereoMarker`}.

    model: the colour model; rect: the stereo rectification (:class:`Rectifier`, with its
    Q matrix).
    """

    def __init__(self, model: ColorModel, rect: Rectifier, config: TrackerConfig | None = None) -> None:
        if rect.Q is None:
            raise ValueError("the rectification needs its Q matrix to triangulate")
        self.model = model
        self.rect = rect
        self.projector = RawProjector(rect)  # 3D -> raw px of both views, compiled
        self.Q = np.asarray(rect.Q, float)
        self.R1 = np.asarray(rect.R1, float)
        self.cfg = config or TrackerConfig()
        # Fingertips, then any palm markers (followed alike; the hand judges both).
        self.names = model.all_names()
        if len(self.names) > 8:
            raise ValueError("at most 8 markers")
        self.lut = channel_luts([model[n] for n in self.names])
        self.detector = Detector({n: hsv_boxes(model[n]) for n in self.names},
                                 {n: float(model[n].sat_range[0]) for n in self.names}, self.cfg.detect)
        self.tracks = {n: MarkerTrack(n, (ViewMarker(n, k), ViewMarker(n, k))) for k, n in enumerate(self.names)}
        self.frame = 0
        self.sign = rect.max_disparity_sign()
        self.focal = (float(rect.K1[0, 0]), float(rect.K2[0, 0]))
        b = -float(rect.P2[0, 3]) / float(rect.P2[0, 0])  # the right camera's x in the rectified frame
        self.right_centre = tuple((np.array([b, 0.0, 0.0]) @ self.R1).tolist())
        self.persistence = ColourPersistence(self.projector, self.focal, self.right_centre, self.lut, self.cfg)
        self.follower = Follower(self.cfg, rect, self.projector, self.focal, self.right_centre)
        self.seeds = seeds_of(model)
        # Each marker's right-view observations over time (rectified px), to move a right
        # observation to the left frame's capture time (free-running cameras).
        self.right_tracks = {n: ViewTrack() for n in self.names}
        self._shift: dict[str, tuple[float, float, float] | None] = {}
        self.timing: PairTiming | None = None
        # (left rectified y, right track) per marker measured in both views this frame:
        # what the offset estimator reads the cameras' offset from.
        self.offset_rows: list[tuple[float, ViewTrack]] = []
        self.searches = 0  # regions searched beyond the windows, both views (a cost figure)
        self.debug = False  # keep a line per marker of what each frame saw (_last_debug)
        self._last_debug: dict[str, str] = {}
        self._size = (0, 0)

    # ------------------------------------------------------------------ one frame

    def update(self, left: np.ndarray, right: np.ndarray, hand: HandReach | None = None,
               timing: PairTiming | None = None) -> dict[str, StereoMarker]:
        """Track every marker in a pair of raw (H, W, 3) uint8 BGR frames. ``hand``: the
        hand's reachable sets at this frame's (predicted) pose, None before the start pose.
        ``timing``: the pair's capture times (:class:`handrecon.stereo.time_align.TimeSync`);
        None: the two views were exposed at one instant."""
        self.frame += 1
        self.timing = timing
        self._shift = self._right_shifts(timing)
        self._size = left.shape[:2]
        images = (left, right)
        tracks = [self.tracks[n] for n in self.names]
        expect_areas(tracks, self.focal, self.right_centre)  # what a blob is judged merged against
        windows = [view_windows(tracks, v, self._size, self.cfg) for v in (0, 1)]
        if windows[0] or windows[1]:
            self.detector.run([(left, windows[0]), (right, windows[1])], self.frame)
        scene = Scene(hand, self.focal, self.right_centre,
                      {n: t.xyz for n, t in self.tracks.items() if t.state == "tracked" and t.xyz is not None})
        by_name: dict[str, list[Window | None]] = {n: [None, None] for n in self.names}
        for v in (0, 1):
            for w in windows[v]:
                by_name[w.vm.name][v] = w
        decided = self._label_windows(by_name, scene)
        for n in self.names:
            if n not in decided:
                d = self._recover(n, by_name[n], images, scene)
                if d is not None:
                    decided[n] = d
        need = [n for n in self.names if n not in decided]
        if need:
            decided.update(self._search(need, images, scene))
        if self.debug:
            self._last_debug = {n: _describe(by_name[n], decided.get(n)) for n in self.names}
        self._record_right(decided, by_name)
        return self._commit(decided, images)

    # ------------------------------------------------------------------ time

    def _right_shifts(self, timing: PairTiming | None) -> dict[str, tuple[float, float, float] | None]:
        """Per marker, how its right-view image moves from the right frame's capture time to
        the left's (du, dv, error bound of dv) px along its own right-view track, or None
        where the track cannot say (the pair is then made unaligned, and flagged); empty
        when the views share one instant (nothing to move)."""
        if timing is not None and timing.dt_right is None:
            return self._unknown_offset_slack()
        if timing is None or abs(timing.target - timing.t_right) < 1e-6:
            return {}
        moved = shifts(list(self.right_tracks.values()), timing.t_right, timing.target)
        return {n: None if s is None else (s[0], s[1], min(s[2], _MAX_ALIGN_ERR_PX))
                for n, s in zip(self.right_tracks, moved)}

    def _unknown_offset_slack(self) -> dict[str, tuple[float, float, float]]:
        """While the cameras' offset is not known yet (no capture times, the motion not yet
        read): the two images of a pair are the nearest frames of two free-running cameras,
        exposed at most half a frame apart, so one ball's rows may differ by its row speed
        times half a frame. Per marker: no move, that much more row tolerance (from its
        last right-view step, at most half the rows that are two things)."""
        out: dict[str, tuple[float, float, float]] = {}
        for n, tr in self.right_tracks.items():
            if len(tr) < 2 or not tr.period:
                continue
            (t0, t1), (p0, p1) = tr.times[-2:], tr.positions[-2:]
            if t1 - t0 <= 0:
                continue
            step = abs(p1[1] - p0[1]) * tr.period / (t1 - t0)
            out[n] = (0.0, 0.0, min(0.5 * step, 0.5 * _OFFSET_ROW_PX))
        return out

    def _to_left_time(self, n: str, rr: np.ndarray) -> tuple[np.ndarray, float]:
        """(M, 2) rectified right px of marker ``n``'s candidates, moved to the left frame's
        capture time (:meth:`_right_shifts`), and the px to add to the row tolerance."""
        s = self._shift.get(n)
        if s is None:
            return rr, 0.0
        return rr + (s[0], s[1]), s[2]

    def _record_right(self, decided: dict[str, tuple], by_name: dict[str, list[Window | None]]) -> None:
        """Each marker's right-view measurement this frame into its right track (measured,
        not moved in time), and the rows of the markers both views measured for the offset
        estimator: a pair whose rows failed because the views were exposed apart is just
        what the offset is read from, so every clean window blob of both views counts."""
        self.offset_rows = offset_rows = []
        if self.timing is None:
            return
        todo: list[tuple[str, Blob | None, Blob, bool]] = []
        for n in self.names:
            d = decided.get(n)
            if d is not None and d[0] == "pair":
                br = d[2]
                todo.append((n, d[1], br, d[4] == "search" or br.found_by != "window"))
                continue
            wl, wr = by_name[n]
            br = wr.blob if wr is not None else None
            if br is None or br.merged or br.doubtful:
                continue
            bl = wl.blob if wl is not None else None
            todo.append((n, None if bl is None or bl.merged or bl.doubtful else bl, br, False))
        if not todo:
            return
        # One mapping per view for all markers, as plain lists (the centres were mapped
        # earlier in the pair: Rectifier remembers them).
        ur = self.rect.right_points([tuple(br.uv.tolist()) for _, _, br, _ in todo])
        rows = [k for k, (_, bl, br, _) in enumerate(todo) if bl is not None and bl.limb and br.limb
                and bl.found_by == br.found_by == "window"]
        yl = [p[1] for p in self.rect.left_points([tuple(todo[k][1].uv.tolist()) for k in rows])]
        t_right, tracks = self.timing.t_right, self.right_tracks
        for (n, _, _, jumped), uv in zip(todo, ur):
            tr = tracks[n]
            if jumped:
                tr.clear()  # found elsewhere than its window: another run of its track
            tr.push(t_right, uv)
        # Rows for the offset from limb-measured window blobs only: a centre found by its
        # look (its highlight elsewhere on the ball) or a mask's centroid carries a bias of
        # its own, which the motion would turn into a false offset.
        for k, y in zip(rows, yl):
            if abs(y - ur[k][1]) < _OFFSET_ROW_PX:
                offset_rows.append((y, tracks[todo[k][0]]))

    # ------------------------------------------------------------------ labelling

    def _label_windows(self, by_name: dict[str, list[Window | None]], scene: Scene) -> dict[str, tuple]:
        """Each marker's best pair among its windows' blobs (the marker's own and the
        other sizeable ones), where the hand allows one."""
        cands: list[tuple[str, list[Blob], list[Blob], list[float], list[float]]] = []
        raw: tuple[list, list] = ([], [])  # all markers' candidate centres per view: one mapping each
        for n, (wl, wr) in by_name.items():
            if wl is None or wr is None:
                continue
            L, pl = window_candidates(wl)
            R, pr = window_candidates(wr)
            if L and R:
                cands.append((n, L, R, pl, pr))
                raw[0].extend([tuple(b.uv.tolist()) for b in L])
                raw[1].extend([tuple(b.uv.tolist()) for b in R])
        if not cands:
            return {}
        rl, rr = self.rect.left_points(raw[0]), self.rect.right_points(raw[1])
        groups = []
        il = ir = 0
        for n, L, R, _, _ in cands:
            right = rr[ir:ir + len(R)]
            s = self._shift.get(n)  # its right-view image moved to the left frame's time
            if s is not None:
                du, dv = float(s[0]), float(s[1])
                right = [[x + du, y + dv] for x, y in right]
            groups.append((rl[il:il + len(L)], right, 0.0 if s is None else s[2]))
            il += len(L)
            ir += len(R)
        out: dict[str, tuple] = {}
        placed = {m: p.tolist() for m, p in scene.others.items()}  # scene.others as floats
        for (n, L, R, pl, pr), pairs in zip(cands, pair_groups(groups, self.Q, self.R1, self.cfg.row_tol, self.sign)):
            best = best_pair(self.tracks[n], pairs, L, R, scene, self.cfg, (pl, pr),
                             [q for m, q in placed.items() if m != n])
            if best is not None:
                p = best[0]
                out[n] = ("pair", L[p.li], R[p.ri], p, "window")
                scene.others[n] = p.xyz
                placed[n] = p.xyz.tolist()
        return out

    def _recover(self, n: str, ws: list[Window | None], images, scene: Scene) -> tuple | None:
        """A marker whose windows gave no pair the hand allows. Where a view's blob ran
        into a look-alike of its colour (or is the wrong size for the ball at the predicted
        depth), the marker is found by its look: on the epipolar row where the other view
        holds it cleanly, or, fouled in both views, near its prediction in each. Else a
        value from the one view that still measures it (its ray at the predicted depth)."""
        t = self.tracks[n]
        pred = t.predicted() if t.seen else None
        if pred is None or t.state == "lost":
            return None
        blobs = [None if w is None else w.blob for w in ws]
        err = [0.0 if b is None or b.merged or b.doubtful else size_error(t, v, b, pred, scene, self.cfg) or 0.0
               for v, b in enumerate(blobs)]
        clean = [v for v in (0, 1) if blobs[v] is not None and not (blobs[v].merged or blobs[v].doubtful)
                 and err[v] <= 1.0]
        fouled = [v for v in (0, 1) if blobs[v] is not None and v not in clean and not blobs[v].doubtful]
        # Both clean yet refused as a pair: one of them is not the ball's centre (a stripe
        # or an object of its colour touching it); the better-sized view is the anchor.
        clean.sort(key=lambda v: err[v])
        for v in clean:
            o = 1 - v
            # Not where the other view simply lost it (hidden there): no look to find.
            if blobs[o] is None and ws[o] is None:
                continue
            hit = find_by_look(t, v, blobs[v], images, self.rect, pred, self.cfg, self.lut, self.frame, self.projector)
            if hit is not None:
                pair = [None, None]
                pair[v], pair[o] = blobs[v], hit
                d = self._judge_one(t, pair[0], pair[1], scene, "look")
                if d is not None:
                    return d
        if len(fouled) == 2:
            guess = self.projector.project(pred[None])
            hits = [find_near_prediction(t, v, images[v], guess[v][0], self.rect, pred, self.cfg, self.frame)
                    for v in (0, 1)]
            if hits[0] is not None and hits[1] is not None:
                d = self._judge_one(t, hits[0], hits[1], scene, "look")
                if d is not None:
                    return d
            # One view's look found it: in the other it lies on that one's epipolar row.
            for v in (0, 1):
                if hits[v] is not None and hits[1 - v] is None:
                    hit = find_by_look(t, v, hits[v], images, self.rect, pred, self.cfg, self.lut, self.frame,
                                       self.projector)
                    if hit is not None:
                        pair = (hits[v], hit) if v == 0 else (hit, hits[v])
                        d = self._judge_one(t, pair[0], pair[1], scene, "look")
                        if d is not None:
                            return d
        # One view alone: the point on its ray at the predicted depth, where that stays
        # near the prediction and inside the hand, and the blob has the ball's size there.
        best = None
        for v in clean:
            b = blobs[v]
            uvr = self.rect.left(b.uv[None])[0] if v == 0 else self._to_left_time(n, self.rect.right(b.uv[None]))[0][0]
            depth = float((pred @ self.R1.T)[2])
            X = self.rect.on_ray(uvr, depth, v == 0)
            d = dist(X, pred)
            # A view that lost the marker and now has a blob again needs it close by.
            gate = self.cfg.motion_gate(t.since + 1) * (1.0 if t.views[v].missing == 0 else 0.5)
            if d > gate or hand_excess(n, X, scene, self.cfg) is None:
                continue
            e = size_error(t, v, b, X, scene, self.cfg)
            if e is not None and e > 1.0:
                continue
            if e is None and t.views[v].area > 0 and not 0.5 <= b.area / t.views[v].area <= 1.5:
                continue  # not the size it had: something else of its colour
            if best is None or d < best[0]:
                best = (d, v, b, X)
        return None if best is None else ("one", *best[1:])

    def _judge_one(self, t: MarkerTrack, bl: Blob, br: Blob, scene: Scene, source: str) -> tuple | None:
        """Pair one left and one right blob of marker ``t`` and judge it: a decision, or
        None when the rows or the hand refuse it."""
        rr, extra = self._to_left_time(t.name, self.rect.right(br.uv[None]))
        pairs = pair_candidates(self.rect.left(bl.uv[None]), rr, self.Q, self.R1, self.cfg.row_tol, self.sign, extra)
        best = best_pair(t, pairs, [bl], [br], scene, self.cfg)
        if best is None:
            return None
        scene.others[t.name] = best[0].xyz
        return ("pair", bl, br, best[0], source)

    # ------------------------------------------------------------------ searching

    def _search(self, names: list[str], images, scene: Scene) -> dict[str, tuple]:
        """Markers neither window gave: searched for where they can be (see
        :mod:`.search`); the start-pose layout chooses when no marker is held."""
        held = [n for n in self.names if n not in names and self.tracks[n].xyz is not None
                and self.tracks[n].state != "lost"]
        if not held and not any(self.tracks[n].seen for n in names):
            return self._start_up(names, images, scene)
        out: dict[str, tuple] = {}
        others = [self.tracks[m].xyz for m in held]
        H, W = self._size
        found: dict[str, tuple[Candidate, Candidate]] = {}
        for n in names:
            t = self.tracks[n]
            reach = scene.hand.region_points(n) if scene.hand is not None else None
            pts = region_points(t, reach, others, self.cfg)
            r_px = max(t.views[0].radius, t.views[1].radius, 6.0)
            boxes = ((0, 0, W, H),) * 2 if pts is None else project_region(pts, self.projector, self._size,
                                                                          2.0 * r_px + 4)
            if boxes[0] is None or boxes[1] is None:
                continue
            rr = self._radius_range(t, held)
            cl = find_candidates(images[0], self.model, [n], self.lut, boxes[0], min_extent=self.cfg.detect.min_extent,
                                 radius=rr[0], skin=False)[n]
            # In the right view only the rows the left candidates can pair on; all of it
            # where the left view has none (the marker may be inside an object of its
            # colour there, and found by its look from the right).
            box_r = boxes[1]
            if cl:
                box_r = row_bands(rectified(cl, self.rect.left), boxes[1], self.rect, self._size, 2.0 * r_px + 4,
                                  self.cfg.row_tol + 1.5 + _MAX_ALIGN_ERR_PX)
            cr = [] if box_r is None else find_candidates(
                images[1], self.model, [n], self.lut, box_r, min_extent=self.cfg.detect.min_extent,
                radius=rr[1], skin=False)[n]
            self.searches += 2
            if not t.seen and held:
                cl, cr = self._sized_like_the_others(0, cl, held), self._sized_like_the_others(1, cr, held)
            if not cl and not cr:
                if not t.seen and n in self.seeds and held:
                    d = self._first_by_shading(t, held, images, scene)
                    if d is not None:
                        out[n] = d
                continue
            L, R = [as_blob(c) for c in cl], [as_blob(c) for c in cr]
            pairs = []
            if cl and cr:  # (a view without candidates pairs nothing)
                rr, extra = self._to_left_time(n, rectified(cr, self.rect.right))
                pairs = pair_candidates(rectified(cl, self.rect.left), rr, self.Q, self.R1, self.cfg.row_tol + 1.5,
                                        self.sign, extra)
            pen = None
            alone = L
            if not t.seen and n in self.seeds and held:
                radii = self._seed_costs(n, cl, held)
                pairs = [p for p in pairs if radii[p.li] <= self.cfg.seed_radii]
                alone = [b for b, r in zip(L, radii) if r <= self.cfg.seed_radii]
                pen = ([0.5 * r for r in radii], [0.0] * len(cr))
            best = best_pair(t, pairs, L, R, scene, self.cfg, pen)
            if best is not None:
                p = best[0]
                found[n] = (cl[p.li], cr[p.ri])
                scene.others[n] = p.xyz
            elif others:
                d = self._one_view_by_look(t, alone, R, images, scene, others)
                if d is not None and pen is not None and self._seed_costs(n, [d[1]], held)[0] > self.cfg.seed_radii:
                    d = None  # its left view is not where the start pose's layout puts it
                if d is None and pen is not None:
                    d = self._first_by_shading(t, held, images, scene)
                if d is not None:
                    out[n] = d
        if found:
            out.update(self._measure_found(found, images, scene))
        return out

    def _one_view_by_look(self, t: MarkerTrack, bl: list[Blob], br: list[Blob], images, scene: Scene,
                          others: list[np.ndarray]) -> tuple | None:
        """A marker a search found in one view only (inside an object of its colour in the
        other, where no blob search can take it out): its look from the view that has it,
        on its epipolar row in the other, over the depths the held markers allow (the
        hand's depth +- its span)."""
        depth = median(float((p @ self.R1.T)[2]) for p in others)
        for v, blobs in ((0, bl), (1, br)):
            for b in blobs[:3]:
                if looks_like(t, v, images[v], b.uv, self.frame) is False:
                    continue  # a piece of something of its colour, not the ball
                hit = find_on_row(t, v, b, images, self.rect, depth, 0.5 * self.cfg.hand_span_mm, self.cfg,
                                  self.lut, self.frame, self.projector)
                if hit is None:
                    continue
                pair = (b, hit) if v == 0 else (hit, b)
                d = self._judge_one(t, pair[0], pair[1], scene, "look")
                if d is not None and self.persistence.elsewhere(t, d[3].xyz, images, scene):
                    scene.others.pop(t.name, None)  # refused: it holds no place
                    continue
                if d is not None:
                    return d
        return None

    def _first_by_shading(self, t: MarkerTrack, held: list[str], images, scene: Scene) -> tuple | None:
        """A marker never seen yet that no blob search took out (in front of an object of
        its colour from the first frame, :mod:`.shading_search`): a ball shaded like the
        held ones where the start pose's layout puts it in the left view, and in the right
        view near the same place moved by the held markers' shift between the views;
        judged like any pair. Its look is cut from where it was found: the only view of
        it there is."""
        ref, r_left = self._seed_ref(t.name, held)
        search = self.cfg.seed_radii * r_left
        if ref is None:
            return None
        balls = []
        for v, guess in ((0, ref), (1, None)):
            views = [(self.tracks[m].views[v].uv, self.tracks[m].views[v].radius) for m in held
                     if self.tracks[m].views[v].uv is not None and self.tracks[m].views[v].area > 0]
            if len(views) < 2:
                return None
            r = median(rv for _, rv in views)
            if v == 1:
                # The right view's place: the left one moved by the held markers' shift
                # between the views (one depth for a hand in the start pose).
                offsets = [self.tracks[m].views[1].uv - self.tracks[m].views[0].uv for m in held
                          if self.tracks[m].views[0].uv is not None and self.tracks[m].views[1].uv is not None]
                if not offsets:
                    return None
                guess = balls[0] + median_point(offsets)
            found = ball_by_shading(images[v], guess, r, search if v == 0 else 2.0 * r, views, self.model[t.name])
            if found is None:
                return None
            balls.append(found)
        blobs = [Blob(b, (float(b[0]), float(b[1])), math.pi * r * r, r,
                      (int(b[0] - r), int(b[1] - r), int(2 * r + 1), int(2 * r + 1)), found_by="look")
                 for b, r in zip(balls, (r_left, median(self.tracks[m].views[1].radius for m in held)))]
        d = self._judge_one(t, blobs[0], blobs[1], scene, "look")
        if d is not None:
            for v, b in enumerate(blobs):
                tpl = cut_template(images[v], b.uv, b.radius, self.frame)
                if tpl is not None:
                    t.views[v].look = tpl
        return d

    def _radius_range(self, t: MarkerTrack, held: list[str]) -> tuple[tuple[float, float] | None, ...]:
        """Per view, the image radii px the marker may have in a search: about its own while
        it was held (the hand may have moved in depth meanwhile: 0.5-2x), or, never seen,
        about the held markers' (balls of one kind)."""
        out = []
        for v in (0, 1):
            vm = t.views[v]
            if vm.area > 0:
                out.append((0.5 * vm.radius, 2.0 * vm.radius))
                continue
            radii = [self.tracks[m].views[v].radius for m in held if self.tracks[m].views[v].area > 0]
            out.append((median(radii) / 2.0, 2.0 * median(radii)) if radii else None)
        return tuple(out)

    def _sized_like_the_others(self, v: int, cands: list[Candidate], held: list[str]) -> list[Candidate]:
        """The candidates of a marker never seen yet whose radius is like the held markers'
        in view ``v``: in the start pose the five balls are at about one depth, and they
        are balls of one kind (within ``cfg.same_kind`` of the median radius)."""
        radii = [self.tracks[m].views[v].radius for m in held if self.tracks[m].views[v].area > 0]
        if not radii:
            return cands
        r = median(radii)
        k = self.cfg.same_kind
        return [c for c in cands if r / k <= c.radius <= r * k]

    def _seed_ref(self, n: str, held: list[str]) -> tuple[np.ndarray | None, float]:
        """Where the tuning frame's layout puts marker ``n`` in the left view (raw px),
        moved with the markers already found (the start pose), and their median radius
        px; (None, r) when none of them has a seed."""
        r = median(self.tracks[m].views[0].radius for m in held)
        shift = [self.tracks[m].views[0].uv - self.seeds[m] for m in held
                 if m in self.seeds and self.tracks[m].views[0].uv is not None]
        if not shift or n not in self.seeds:
            return None, r
        return self.seeds[n] + median_point(shift), r

    def _seed_costs(self, n: str, cands: list, held: list[str]) -> list[float]:
        """Per left candidate: its distance, in marker radii, from where the tuning frame's
        layout puts a marker never seen yet (:meth:`_seed_ref`)."""
        ref, r = self._seed_ref(n, held)
        if ref is None:
            return [0.0] * len(cands)
        return [float(np.linalg.norm(c.uv - ref)) / r for c in cands]

    def _start_up(self, names: list[str], images, scene: Scene) -> dict[str, tuple]:
        """No marker held: the whole of both images, and the start pose's layout (the
        colour model's seeds, the hand's shape in the left view, one depth for the hand)
        picks the pairs."""
        # More candidates than later searches keep: nothing tells their size yet, and a
        # background of a marker's colour may come in many larger pieces.
        cl = find_candidates(images[0], self.model, names, self.lut, None, min_extent=self.cfg.detect.min_extent,
                             max_n=3 * MAX_CANDIDATES)
        cr = find_candidates(images[1], self.model, names, self.lut, None, min_extent=self.cfg.detect.min_extent,
                             max_n=3 * MAX_CANDIDATES)
        self.searches += 2
        options: dict[str, list] = {}
        for n in names:
            if not cl[n] or not cr[n]:
                continue
            pairs = pair_candidates(rectified(cl[n], self.rect.left), rectified(cr[n], self.rect.right),
                                    self.Q, self.R1, self.cfg.row_tol + 1.5, self.sign)
            options[n] = [(cl[n][p.li], (cr[n][p.ri], p.disparity * self.sign, p.xyz)) for p in pairs]
        if not options:
            return {}
        seeds = self.seeds
        r_ref = reference_radius({n: cl.get(n, []) for n in options}, seeds)
        for n in options:  # keep the search small: the most plausible few
            ok = plausible([c for c, _ in options[n]], r_ref)
            options[n] = sorted([o for o in options[n] if any(o[0] is c for c in ok)],
                                key=lambda o: unary_cost(o[0], seeds.get(n), r_ref)
                                + 0.5 * (1.0 - min(1.0, o[1][0].skin / 0.25)))[:3]

        def one_depth(tags, _cands) -> float:
            ds = np.array([tg[1] for tg in tags.values()])
            if len(ds) < 2:
                return 0.0
            return 3.0 * float(np.mean(np.abs(np.log(ds / median(ds)))))

        chosen, tags = choose_layout(options, seeds, one_depth)
        found = {n: (chosen[n], tags[n][0]) for n in options if chosen.get(n) is not None}
        # A hand is several markers in its layout at one depth; a lone blob pair is not
        # evidence of one (swapped cameras pair a marker with whatever lies beside it).
        if len(found) < min(3, len(self.names)):
            return {}
        for n in found:  # each judged against the rest of the hand it was chosen with
            scene.others[n] = tags[n][2]
        return self._measure_found(found, images, scene)

    def _measure_found(self, found: dict[str, tuple[Candidate, Candidate]], images, scene: Scene
                       ) -> dict[str, tuple]:
        """Markers a search found (its left and right candidate): measured by a window
        there the same frame (its blob's centre on the limb, as every tracked frame has
        it; the blob's size from the search, so a stripe touching it is cut off as in any
        window) and judged like any pair."""
        wins: list[list[Window]] = [[], []]
        H, W = self._size
        for n, cands in found.items():
            t = self.tracks[n]
            for v in (0, 1):
                vm, c = t.views[v], cands[v]
                probe = ViewMarker(n, vm.bit, area=float(c.area), r_fit=vm.r_fit, look=vm.look)
                r = 1.5 * max(probe.radius, vm.radius if vm.area > 0 else 0.0) + 6
                x, y = float(c.uv[0]), float(c.uv[1])
                box = (max(0, int(x - r)), max(0, int(y - r)), min(W, int(x + r) + 2), min(H, int(y + r) + 2))
                wins[v].append(Window(probe, box, (x, y)))
        self.detector.run([(images[0], wins[0]), (images[1], wins[1])], self.frame)
        out: dict[str, tuple] = {}
        for wl, wr in zip(*wins):
            n = wl.vm.name
            bl, br = wl.blob, wr.blob
            if bl is None or br is None or bl.doubtful or br.doubtful:
                continue
            rr, extra = self._to_left_time(n, self.rect.right(br.uv[None]))
            pairs = pair_candidates(self.rect.left(bl.uv[None]), rr, self.Q, self.R1, self.cfg.row_tol + 1.5,
                                    self.sign, extra)
            best = best_pair(self.tracks[n], pairs, [bl], [br], scene, self.cfg)
            if best is not None and not self.persistence.elsewhere(self.tracks[n], best[0].xyz, images, scene):
                out[n] = ("pair", bl, br, best[0], "search")
                scene.others[n] = best[0].xyz
            else:
                scene.others.pop(n, None)  # the search's find, not taken: it holds no place
        return out

    # ------------------------------------------------------------------ following

    def _commit(self, decided: dict[str, tuple], images) -> dict[str, StereoMarker]:
        """Move every marker's state on with this frame's decision (:mod:`.follow`); the report."""
        return self.follower.commit(self.tracks, self.names, decided, images, self.frame, self._shift)


def _describe(ws: list[Window | None], d: tuple | None) -> str:
    """One line of what a marker's windows held and what was decided (for debugging)."""
    parts = []
    for v, w in enumerate(ws):
        if w is None:
            parts.append(f"{'LR'[v]}: -")
            continue
        b = w.blob
        s = "none" if b is None else (f"a{b.area:.0f} r{b.radius:.1f}{' limb' if b.limb else ''}"
                                      f"{' M' if b.merged else ''}{' D' if b.doubtful else ''}{' fit' if b.fitted else ''}")
        parts.append(f"{'LR'[v]}: {s} vmA{w.vm.area:.0f} +{len(w.others)}")
    parts.append("-> none" if d is None else f"-> {d[0]} {d[-1] if d[0] == 'pair' else ''}")
    return " | ".join(parts)


def warm_up() -> None:
    """Compile, or load from numba's cache, every compiled kernel tracking runs
    (:mod:`handrecon.core.jit`), on a tiny scene with the array types and layouts tracking
    passes, so that the first frames of a run do not pay for it."""
    from handrecon.markers.blob_moments import saturation_sum, weighted_moments
    from handrecon.markers.segment import forward_neighbour_filter
    from handrecon.markers.window_gate import gate_windows

    bgr = np.full((48, 96, 3), (40, 60, 50), np.uint8)
    for cx in (24, 72):
        cv2.circle(bgr, (cx, 24), 9, (30, 200, 220), -1)  # a yellow ball in each window
    boxes = hsv_boxes(MarkerColor("w", [0.0] * 16, [2, 3], (100, 255), 40))
    for views, k in (([bgr], 0), ([bgr, bgr], 5)):
        gated = gate_windows([(v, [(0, boxes, (2, 2, 46, 46), k), (1, boxes, (50, 2, 94, 46), 0)])
                              for v in views], 2)
    g = gated[0][0]
    blob = np.ascontiguousarray(g.clean)
    # (The limb fit's kernels are the detection pass', compiled by Detector.warm_up.)
    sat = g.hsv[:, :, 1]
    lut = np.arange(256, dtype=np.uint8)
    for b in (blob, g.clean[:, :]):  # a blob is a crop of the mask, or a fresh array
        saturation_sum(b, sat)
        weighted_moments(b, sat, lut)
    forward_neighbour_filter(blob, 3)
    Detector.warm_up()  # the detection pass' own kernels (handrecon.markers.window_blobs)
    _warm_projection()
    sync_warm_up()  # the time alignment's kernels (handrecon.stereo.time_align)
    triangulation_warm_up()  # the pairing's (handrecon.stereo.reproject)
    _warm_search()  # the search's and the look's kernels (handrecon.tracking.search)

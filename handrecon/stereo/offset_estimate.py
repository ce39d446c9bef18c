"""The right-minus-left capture offset of two free-running cameras, found from the
motion itself (:class:`OffsetEstimator`): for takes without timestamps, and for devices
whose clocks disagree with what their images show. Used through
:class:`handrecon.stereo.time_align.TimeSync`; the model is in the class's docstring.

Times are seconds, rows rectified pixels. A refresh every second once it has an
estimate; its inner loops are compiled (:mod:`handrecon.stereo.offset_kernels`, the same
arithmetic as the numpy they replaced), the matrix products and solves are numpy's.
"""

from __future__ import annotations

import bisect
import itertools
import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

from handrecon.stereo.offset_kernels import consistent, gn_terms, grid_cost, motion, pieces

if TYPE_CHECKING:  # only its observations are read: rows_after, segment
    from handrecon.stereo.time_align import ViewTrack


class _Series:
    """One right-view track run (a track between clears) and the left rows paired with it."""

    __slots__ = ("segment", "rt", "ry", "lt", "ly")

    def __init__(self, segment: int) -> None:
        self.segment = segment
        self.rt: list[float] = []  # right observations' times s, increasing
        self.ry: list[float] = []  # their rows px
        self.lt: list[float] = []  # left rows' times s, increasing
        self.ly: list[float] = []  # their rows px

    def prune(self, t_min: float) -> None:
        """Drop what is older than ``t_min`` (both time lists increase)."""
        for ts, ys in ((self.rt, self.ry), (self.lt, self.ly)):
            if ts and ts[0] < t_min:
                k = bisect.bisect_left(ts, t_min)
                del ts[:k], ys[:k]


class OffsetEstimator:
    """The right-minus-left capture offset (s), found from the motion itself.

    Each frame, ``add(t_left, t_right, rows)`` hands over each marker's left rectified row
    paired with the right view's :class:`ViewTrack` of that marker (its observations pushed
    at ``t_right``: the right frame's given time, its capture time where known, else the
    left's). The estimator keeps ``window_s`` of both: per marker the left rows and the
    right track's observations.

    Model: the right camera's true capture times are its given times plus a *correction*
    c(t) = c0 + c1 (t - t_now) (an offset and its drift, the drift with a Gaussian prior of
    ``drift_prior`` s/s). For a hypothesis, every left row y_l(t) is compared with the
    right track moved to the left's instant, y_r(t - c(t)), read off the cubic through
    the four right observations around that instant (the estimator looks back, so it can
    interpolate on both sides, unlike the alignment of the newest frame), less a constant
    row bias per marker (calibration, marker centre). c is the minimiser of the robust sum
    of squares of these disagreements: a grid over +-``max_offset_s`` with truncated
    squares, then Gauss-Newton with Tukey weights (scale: 1.48 MAD). Refreshed every
    ``refresh_frames`` frames (every ``search_frames`` until there is an estimate);
    between refreshes the drift carries the estimate on.

    Only vertical motion informs it: rectified rows are what the two views share, and a
    marker that does not move up or down has the same row at every time. Each residual's
    weight in the offset is its squared vertical speed; frames without vertical motion
    add nothing, and the estimate waits (``offset()`` None) until ``min_informative``
    residuals moved at least ``min_speed_px_s`` and the offset's standard error is under
    ``max_stderr_s``. Wrong pairs (a look-alike's track) disagree by pixels at every
    shift: Tukey's weight is 0 beyond 4.7 scales, and a marker whose median disagreement
    exceeds 4 scales is left out of that refresh altogether.
    """

    def __init__(self, *, window_s: float = 3.0, max_offset_s: float = 0.05,
                 refresh_frames: int = 30, search_frames: int = 8, min_informative: int = 20,
                 min_speed_px_s: float = 30.0, max_stderr_s: float = 5e-4,
                 noise_px: float = 0.1, drift_prior: float = 0.005) -> None:
        self.window_s, self.max_offset_s = float(window_s), float(max_offset_s)
        self.refresh_frames, self.min_informative = int(refresh_frames), int(min_informative)
        self.search_frames = int(search_frames)
        self.min_speed, self.max_stderr = float(min_speed_px_s), float(max_stderr_s)
        self.noise_px, self.drift_prior = float(noise_px), float(drift_prior)
        self._series: dict[int, tuple[ViewTrack, _Series]] = {}
        self._frames = 0
        self._since = 0
        self._refreshes = 0
        self._t_now: float | None = None
        self._dt_given = 0.0
        # accepted estimate: (c0, c1, time it refers to, standard error of c0)
        self._est: tuple[float, float, float, float] | None = None
        self._confirmed = True  # the last refresh confirmed the estimate (or none was tried)
        self.informative = 0   # residuals with vertical motion in the last refresh
        self.scale_px = 0.0    # robust scale of the disagreements in the last refresh

    # --------------------------------------------------------------------------- input

    def add(self, t_left: float, t_right: float, rows: Sequence[tuple[float, ViewTrack]]) -> None:
        """One frame: its left capture time, the right frame's given time, and per marker
        (left rectified y px, right view's track of that marker)."""
        t_left, t_right = float(t_left), float(t_right)
        if self._t_now is not None and t_left <= self._t_now:
            return  # the same frame again, or time running back: nothing new
        self._t_now, self._dt_given = t_left, t_right - t_left
        for y_left, track in rows:
            if not math.isfinite(y_left):
                continue
            key = id(track)
            entry = self._series.get(key)
            if entry is None or entry[0] is not track or entry[1].segment != track.segment:
                entry = (track, _Series(track.segment))
                self._series[key] = entry
            ser = entry[1]
            new = track.rows_after(ser.rt[-1] if ser.rt else -math.inf)
            if new:
                ser.rt.extend(new[0])
                ser.ry.extend(new[1])
            ser.lt.append(t_left)
            ser.ly.append(float(y_left))
        t_min = t_left - self.window_s - 4 * self.max_offset_s
        gone = []
        for key, (_, ser) in self._series.items():
            if (ser.rt and ser.rt[0] < t_min) or (ser.lt and ser.lt[0] < t_min):
                ser.prune(t_min)
                if not ser.lt and not ser.rt:
                    gone.append(key)
        for key in gone:
            del self._series[key]
        self._frames += 1
        self._since += 1
        due = self.refresh_frames if self._est is not None else self.search_frames
        if self._since >= due:
            self._since = 0
            self._refresh()

    def seed(self, correction_s: float, stderr_s: float) -> None:
        """Start from a correction already read from this take's motion (a look ahead in
        a recording, :mod:`handrecon.loop.offset_probe`): used from the first frame,
        refined by the refreshes as they come."""
        self._est = (float(correction_s), 0.0, -math.inf, float(stderr_s))

    # -------------------------------------------------------------------------- output

    def correction(self) -> float | None:
        """Seconds to add to the right frames' given times to get their capture times on
        the left's clock, now; None until enough vertical motion was seen."""
        if self._est is None or self._t_now is None:
            return None
        c0, c1, t_est, _ = self._est
        ahead = min(max(self._t_now - t_est, 0.0), self.window_s)
        return c0 + c1 * ahead

    def offset(self) -> float | None:
        """Right capture time minus left capture time of the newest frame, seconds (its
        given times' difference plus the correction); None until enough motion was seen."""
        c = self.correction()
        return None if c is None else self._dt_given + c

    @property
    def drift(self) -> float | None:
        """The correction's drift, seconds per second (None without an estimate)."""
        return None if self._est is None else self._est[1]

    @property
    def stderr(self) -> float | None:
        """Standard error of the correction at its last refresh, seconds."""
        return None if self._est is None else self._est[3]

    @property
    def confidence(self) -> float:
        """0 without an estimate; else 1 / (1 + (stderr / 0.5 ms)^2): 0.5 at 0.5 ms."""
        if self._est is None:
            return 0.0
        return 1.0 / (1.0 + (self._est[3] / 5e-4) ** 2)

    # ---------------------------------------------------------------------- estimation

    def _arrays(self):
        """Right observations of every series on one axis (series k shifted by 100 k s so
        one sorted array serves all), and the left rows whose instants they bracket."""
        t_now = self._t_now
        used = [ser for _, ser in self._series.values() if len(ser.rt) >= 4 and ser.lt]
        if not used:
            return None
        k = len(used)
        n_r, n_l = [len(ser.rt) for ser in used], [len(ser.lt) for ser in used]
        rid = np.repeat(np.arange(k), n_r)
        lid = np.repeat(np.arange(k), n_l)

        def joined(name: str, count: int) -> np.ndarray:
            # fromiter: no list of the few hundred floats in between (a third of the time)
            return np.fromiter(itertools.chain.from_iterable(getattr(ser, name) for ser in used), float, count)

        R, N = sum(n_r), sum(n_l)
        return (joined("rt", R) - t_now + 100.0 * rid, joined("ry", R), rid, joined("lt", N) - t_now,
                joined("ly", N), lid, k)

    def _consistent(self, rt: np.ndarray, ry: np.ndarray, rid: np.ndarray) -> np.ndarray:
        """(N,) bool: right observations that agree with the cubic through their four
        neighbours (two each side, same series) within 6 robust scales, or cannot be
        checked. One wrong observation would otherwise spoil the four instants its
        interpolation serves. A wrong one also throws its neighbours' checks, by less:
        only the worst of its neighbourhood goes, and a second pass looks again."""
        keep = np.empty(len(rt), bool)
        consistent(rt, ry, rid, self.noise_px, keep)
        return keep

    @staticmethod
    def _pieces(rt: np.ndarray, ry: np.ndarray, rid: np.ndarray, period: float):
        """Per interval j (rt[j] <= x < rt[j+1]) of the right observations: whether the
        four around it (j-1 .. j+2) belong to one series without a gap over 2.2 periods,
        and the Newton coefficients of their cubic (x0, x1, x2, y0, d01, d012, d0123)."""
        ok, coef = np.empty(len(rt), bool), np.empty((7, len(rt)))
        pieces(rt, ry, rid, float(period), ok, coef)
        return ok, coef

    def _refresh(self) -> None:
        self._refreshes += 1
        arr = self._arrays()
        if arr is None:
            return
        rt, ry, rid, lt, ly, lid, n_series = arr
        moving, period = motion(rt, ry, rid, self.min_speed)
        if math.isnan(period) or moving < self.min_informative:
            return  # too little vertical motion to say anything: not worth the search
        keep = self._consistent(rt, ry, rid)
        rt, ry, rid = rt[keep], ry[keep], rid[keep]
        R = (rt,) + self._pieces(rt, ry, rid, period)

        # Hypotheses to start from: the whole range until there is an estimate (and now
        # and then, so a slipped frame is found), else around the current one.
        cur = self.correction()
        c1 = self._est[1] if self._est is not None else 0.0
        # From the current estimate, unless the last refresh failed to confirm it: then
        # the whole range again (a wrong start does not converge back).
        if cur is not None and self._refreshes % 10 and self._confirmed:
            self._fit(R, lt, ly, lid, n_series, cur, c1)
            return
        grid = np.arange(-self.max_offset_s, self.max_offset_s + 1e-9, 2e-3)
        cost = np.empty(len(grid))
        # Per hypothesis: the rows valid at every one, less their series' median (its row
        # bias), squared and truncated (a wrong pair costs a constant), summed.
        if grid_cost(*R, lt, ly, lid, grid, n_series, cost) < self.min_informative:
            return
        b = int(np.argmin(cost))
        c0 = float(grid[b])
        if 0 < b < len(grid) - 1:
            y0, y1, y2 = cost[b - 1], cost[b], cost[b + 1]
            den = y0 - 2 * y1 + y2
            if den > 0:
                c0 += 0.5 * (y0 - y2) / den * float(grid[1] - grid[0])
        self._fit(R, lt, ly, lid, n_series, c0, c1)

    def _fit(self, R, lt, ly, lid, n_series, c0, c1) -> None:
        """Gauss-Newton from (c0, c1); the result becomes the estimate when it is sure."""
        fit = self._gauss_newton(R, lt, ly, lid, n_series, c0, c1)
        if fit is None:
            self._confirmed = False
            return
        c0, c1, se, informative, scale = fit
        self.informative, self.scale_px = informative, scale
        self._confirmed = informative >= self.min_informative and se <= self.max_stderr and abs(c0) <= self.max_offset_s
        if self._confirmed:
            self._est = (c0, c1, self._t_now, se)

    def _gauss_newton(self, R, lt, ly, lid, n_series, c0, c1, iterations: int = 8):
        """Robust fit of (c0, c1, one row bias per series) from (c0, c1); returns (c0, c1,
        stderr of c0, informative residuals, scale px), or None."""
        p = 2 + n_series
        theta = np.zeros(p)
        theta[0], theta[1] = c0, c1
        prior = np.zeros(p)
        keep = np.ones(n_series, bool)  # the series taken for the same marker (not a wrong pair)
        J, JW, w, r = np.empty((len(lt), p)), np.empty((len(lt), p)), np.empty(len(lt)), np.empty(len(lt))
        diag = np.diag_indices(p)
        scale = 0.0
        # Until the rows span most of the window the drift is not measurable (it trades
        # off against the offset within a second of data): held at what it was.
        span = float(lt.max() - lt.min()) if len(lt) else 0.0
        for it in range(iterations):
            # Residuals, Tukey weights (scale: 1.48 MAD; each series' row bias and which
            # series are a wrong pair, from where we start) and the Jacobian, compiled.
            n_valid, scale = gn_terms(*R, lt, ly, lid, theta, it, keep, scale, self.noise_px,
                                      self.min_informative, J, JW, w, r)
            if n_valid < self.min_informative:
                return None
            A = JW.T @ J  # JW: J's rows times their weights (J.T * w, transposed)
            g = JW.T @ r
            # c1's Gaussian prior, in the units of the weighted squares; a tiny ridge
            # keeps the biases of series that lost all weight determined.
            prior[1] = (scale / self.drift_prior) ** 2 if span >= 0.8 * self.window_s else 1e12
            A[diag] += prior + 1e-9
            g += prior * theta
            try:
                step = -np.linalg.solve(A, g)
            except np.linalg.LinAlgError:
                return None
            step[0] = min(max(float(step[0]), -5e-3), 5e-3)
            theta += step
            if abs(step[0]) < 1e-7 and abs(step[1]) < 1e-6:
                break
        der = J[:, 0]
        try:
            var0 = float(np.linalg.inv(A)[0, 0]) * scale ** 2
        except np.linalg.LinAlgError:
            return None
        informative = int(((w > 0) & (np.abs(der) >= self.min_speed)).sum())
        return float(theta[0]), float(theta[1]), math.sqrt(max(var0, 0.0)), informative, scale

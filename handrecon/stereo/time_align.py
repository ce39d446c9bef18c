"""Free-running cameras: each marker's right-view position moved to the left view's
capture time before the row check and triangulation.

Two webcams that are not synchronised expose up to half a frame apart (0-17 ms at 30 fps),
and the offset drifts. A finger moving 250 px/s puts 4 px between the views' rows at 16 ms,
enough to fail the row check; along the baseline the same skew goes into depth. So each
marker's right observations form a :class:`ViewTrack`, and the right position used for a
pair is that track moved to the left frame's time (:meth:`ViewTrack.at`).

Times are seconds, positions rectified pixels. The *offset* of a pair is the right capture
time minus the left capture time. Where it comes from (:class:`TimeSync`): ``--offset-ms``
when given, else the frames' capture times (V4L2 buffer timestamps, a take's
``timestamps.csv``), else :class:`OffsetEstimator`, which finds it from the motion itself;
the estimate also overrides capture times that disagree with the motion.

Per frame, the tracker (after rectifying the centres, before its row check)::

    timing = sync.pair(pair.left.timestamp, pair.right.timestamp, pair.timed)
    tracks[n].push(timing.t_right, uv_right[n])          # markers found in the right view
    a = align(tracks[n], timing.target, uv_right[n])     # Aligned: uv, err_px, flag
    ... row check and triangulation on (uv_left[n], a.uv); a.flag == UNALIGNED: no track yet
    sync.observe([(uv_left[n][1], tracks[n]) for n found in both views])

``tracks[n].clear()`` where the right view lost marker n or took it up somewhere else;
the rows handed to ``observe`` include pairs whose rows disagreed (those are the moving
ones the offset is read from; wrong pairs among them are the estimator's to reject).

Plain Python (a handful of floats per call, where numpy's call overhead would dominate);
per pair, every track is moved between the pair's two times in one compiled call
(:func:`shifts`, :mod:`handrecon.stereo.track_shift`, bit-identical to :meth:`ViewTrack.at`).
The estimator is :mod:`handrecon.stereo.offset_estimate`. Nothing here knows about images
or cameras.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from handrecon.stereo.offset_estimate import OffsetEstimator
from handrecon.stereo.offset_kernels import warm_up as _warm_offset
from handrecon.stereo.track_shift import SAME_T, shift_tracks
from handrecon.stereo.track_shift import warm_up as _warm_shift

__all__ = ["ALIGNED", "UNALIGNED", "Aligned", "ViewTrack", "align", "shifts", "warm_up",
           "OffsetEstimator", "PairTiming", "TimeSync"]

ALIGNED = "aligned"      # moved along its track to the target time
UNALIGNED = "unaligned"  # no track that can say (new marker, gap): the observation as it was



@dataclass
class Aligned:
    """A right-view position moved to another time along its track.

    uv: (2,) rectified px at the target time.
    err_px: the motion model's error bound there (about two standard deviations), px:
      ``hypot(*err_uv)``; ``math.inf`` when ``flag`` is UNALIGNED.
    err_uv: the same bound per axis (u, v) px; the row check needs ``err_uv[1]``.
    flag: ALIGNED, or UNALIGNED when the track could not say and ``uv`` is the observation.
    span: target time minus the newest observation's time, seconds (negative:
      interpolated, positive: extrapolated).
    """

    uv: tuple[float, float]
    err_px: float
    err_uv: tuple[float, float] = (0.0, 0.0)
    flag: str = ALIGNED
    span: float = 0.0


class ViewTrack:
    """The recent 2D history of one marker in one view, and its position at other times.

    Motion model: the newest observation moved by a local polynomial displacement in
    time, fitted to the observations before it (the fit passes through the newest one, so
    a target at the newest time returns that observation unchanged: synchronised cameras
    see no change). Per axis, one of three fits, whichever has the smallest estimated
    squared error at the target time:

    - the quadratic through the newest three (constant acceleration): the reference, the
      least biased and the noisiest (weights 1.56, -0.78, 0.22 on them a third of a frame ahead);
    - a least-squares quadratic over the last ``window`` observations;
    - a least-squares line (constant velocity) over the last ``window``: for slow
      markers, where acceleration is mostly noise.

    The newest observations count most: every fit includes the newest exactly and the
    reference uses nothing older. Error: each fit is a fixed linear combination g of the
    observations, so its noise is ``noise_px`` * |g| (|g| grows with the extrapolation
    span); the reference's bias is what the older observations' residuals against it
    show (their third divided difference, times the span's node product s (s+1) (s+2)
    in frames); another fit's bias is its difference from the reference, less the noise
    that difference carries. ``err`` is ``k_sigma`` times the root of noise^2 + bias^2 of
    the fit taken, about a 95 % bound: rows of sinusoids of 0.4-3 Hz with 0.15 px noise,
    moved a quarter to half a frame either way, fall inside it 85-97 % of the time
    (``tests/test_time_align.py`` asserts at least 80 %).

    ``at`` returns None (the track cannot say) with fewer than ``min_samples``
    observations, when the target lies more than ``max_ahead`` frame periods after the
    newest one (too old) or before the oldest one used; ``push`` starts the track afresh
    after a gap of more than ``max_gap`` periods. The frame period is the median spacing
    of the observations.
    """

    def __init__(self, *, window: int = 5, min_samples: int = 3,
                 max_ahead: float = 1.5, max_gap: float = 2.5, noise_px: float = 0.15,
                 k_sigma: float = 2.0, history: int = 8) -> None:
        if not (3 <= min_samples <= window <= history):
            raise ValueError("need 3 <= min_samples <= window <= history")
        self.window, self.min_samples = int(window), int(min_samples)
        self.max_ahead, self.max_gap = float(max_ahead), float(max_gap)
        self.noise_px, self.k_sigma = float(noise_px), float(k_sigma)
        self._settings = (self.window, self.min_samples, self.max_ahead, self.noise_px, self.k_sigma)
        self._t: deque[float] = deque(maxlen=int(history))
        self._uv: deque[tuple[float, float]] = deque(maxlen=int(history))
        self.segment = 0  # +1 at every clear(): observations before it belong to another run
        self._period: float | None = None
        self._dt: deque[float] = deque(maxlen=int(history) - 1)  # spacings of the observations

    def __len__(self) -> int:
        return len(self._t)

    @property
    def times(self) -> tuple[float, ...]:
        return tuple(self._t)

    @property
    def positions(self) -> tuple[tuple[float, float], ...]:
        return tuple(self._uv)

    @property
    def newest(self) -> tuple[float, tuple[float, float]] | None:
        return (self._t[-1], self._uv[-1]) if self._t else None

    @property
    def period(self) -> float | None:
        """Median spacing of the observations, seconds (None with fewer than two)."""
        return self._period

    def rows_after(self, t: float) -> tuple[list[float], list[float]] | None:
        """The observations newer than ``t`` (s), oldest first: (times s, rows px), or None
        when there are none (the offset estimator takes only what it has not seen)."""
        ts, uv = self._t, self._uv
        k = len(ts)
        if not k or ts[-1] <= t:
            return None
        if k == 1 or ts[-2] <= t:  # the usual: this frame's one observation
            return [ts[-1]], [uv[-1][1]]
        while k and ts[k - 1] > t:
            k -= 1
        return list(itertools.islice(ts, k, None)), [p[1] for p in itertools.islice(uv, k, None)]

    def clear(self) -> None:
        self._t.clear()
        self._uv.clear()
        self._period = None
        self._dt.clear()
        self.segment += 1

    def push(self, t: float, uv: tuple[float, float]) -> None:
        """Add the observation ``uv`` (rectified px) made at time ``t`` (s, increasing).

        A second push for the same time replaces the first (one frame, measured again).
        """
        t = float(t)
        u, v = float(uv[0]), float(uv[1])
        if not (math.isfinite(t) and math.isfinite(u) and math.isfinite(v)):
            raise ValueError(f"non-finite observation t={t}, uv=({u}, {v})")
        if self._t:
            last = self._t[-1]
            if t < last - SAME_T:
                raise ValueError(f"observation at {t:.6f} s is older than the newest ({last:.6f} s)")
            if t - last <= SAME_T:
                self._uv[-1] = (u, v)
                return
            period = self._period
            if period is not None and t - last > self.max_gap * period:
                self.clear()
            else:
                self._dt.append(t - last)
        self._t.append(t)
        self._uv.append((u, v))
        dt = self._dt
        if dt:  # their median (core.numeric.median's arithmetic, without its checks)
            o = sorted(dt)
            m = len(o) // 2
            self._period = o[m] if len(o) % 2 else 0.5 * (o[m - 1] + o[m])
        else:
            self._period = None

    def at(self, t: float) -> Aligned | None:
        """The position at time ``t`` (s) with its error bound, or None (see the class)."""
        # Plain floats: a handful of values per call, where numpy's per-call cost would
        # be most of the time (this runs for every marker of every pair).
        n = len(self._t)
        if n < self.min_samples:
            return None
        period = self._period
        if not period or period <= 0:
            return None
        tn = self._t[-1]
        span = float(t) - tn
        if span > self.max_ahead * period:
            return None
        k = min(n, self.window)
        ts = tuple(itertools.islice(reversed(self._t), k))   # newest first
        if t < ts[-1] - SAME_T:
            return None
        uvs = list(itertools.islice(reversed(self._uv), k))
        gains, norms, diffs, older, node = _weights(ts, float(t), period)
        var = self.noise_px ** 2
        miss_u, miss_v = _missed(older, uvs)
        miss2_u, miss2_v = (miss_u * node) ** 2, (miss_v * node) ** 2
        best_u = best_v = ref_u = ref_v = 0.0
        mse_u = mse_v = 0.0
        for c, g in enumerate(gains):
            pu = pv = 0.0
            for gi, (u, v) in zip(g, uvs):
                pu += gi * u
                pv += gi * v
            if c == 0:
                ref_u, ref_v = best_u, best_v = pu, pv
                mse_u, mse_v = var * norms[0] + miss2_u, var * norms[0] + miss2_v
                continue
            # Its bias: its difference from the reference, less the noise that
            # difference carries, plus what the reference itself misses.
            eu = var * norms[c] + max((pu - ref_u) ** 2 - var * diffs[c], 0.0) + miss2_u
            ev = var * norms[c] + max((pv - ref_v) ** 2 - var * diffs[c], 0.0) + miss2_v
            if eu < mse_u:
                best_u, mse_u = pu, eu
            if ev < mse_v:
                best_v, mse_v = pv, ev
        err_u, err_v = self.k_sigma * math.sqrt(mse_u), self.k_sigma * math.sqrt(mse_v)
        return Aligned(uv=(best_u, best_v), err_px=math.hypot(err_u, err_v),
                       err_uv=(err_u, err_v), flag=ALIGNED, span=span)


@functools.lru_cache(maxsize=16)
def _weights(ts: tuple[float, ...], t: float, period: float):
    """What the fits of observations at times ``ts`` (newest first) give at ``t``, apart
    from the observations themselves; cached, as the tracks of one view share their
    times and a pair's target. Returns (gains per candidate, their squared norms, their
    squared distances from the reference's, the older observations' Lagrange weights
    and node products (see :func:`_missed`), the target's node product)."""
    k = len(ts)
    tn = ts[0]
    x = [(ti - tn) / period for ti in ts]              # frames: 0, ~-1, ~-2, ...
    s = (t - tn) / period
    # Candidates: the newest observation moved by a polynomial displacement fitted to
    # the older ones. The first is the reference: the quadratic through the newest
    # three, least biased; the longer fits are less noisy.
    g_ref = _lagrange3(x, s)
    gains = [g_ref]
    if k > 3:
        gains.append(_anchored_fit(x, s, 2))
    gains.append(_anchored_fit(x, s, 1))
    norms = [sum(gi * gi for gi in g) for g in gains]
    diffs = [sum((gi - gr) ** 2 for gi, gr in zip(g, g_ref)) for g in gains]
    x0, x1, x2 = x[0], x[1], x[2]
    older = [(_lagrange3(x[:3], xo), (xo - x0) * (xo - x1) * (xo - x2)) for xo in x[3:]]
    node = abs(s * (s - x1) * (s - x2))
    return gains, norms, diffs, older, node


def _lagrange3(x: list[float], s: float) -> list[float]:
    """Weights on the observations at ``x`` of the quadratic through the newest three
    (x[0..2]) at ``s``: zero on the older ones."""
    x0, x1, x2 = x[0], x[1], x[2]
    g = [(s - x1) * (s - x2) / ((x0 - x1) * (x0 - x2)),
         (s - x0) * (s - x2) / ((x1 - x0) * (x1 - x2)),
         (s - x0) * (s - x1) / ((x2 - x0) * (x2 - x1))]
    return g + [0.0] * (len(x) - 3)


def _anchored_fit(x: list[float], s: float, degree: int) -> list[float]:
    """Weights on the observations at ``x`` (x[0] = 0 the newest) of the prediction at
    ``s``: the newest observation moved by the least-squares polynomial displacement of
    ``degree`` 1 or 2 (through the newest) fitted to the older ones."""
    old = x[1:]
    if degree == 1:
        sxx = 0.0
        for xi in old:
            sxx += xi * xi
        w = [xi * s / sxx for xi in old]
    else:
        a = b = c = 0.0
        for xi in old:
            x2 = xi * xi
            a += x2
            b += x2 * xi
            c += x2 * x2
        det = a * c - b * b
        c0 = (c * s - b * s * s) / det                   # (N^-1 h) for h = (s, s^2)
        c1 = (a * s * s - b * s) / det
        w = [c0 * xi + c1 * xi * xi for xi in old]
    return [1.0 - sum(w)] + w


def _missed(older, uvs: list[tuple[float, float]]) -> tuple[float, float]:
    """RMS third divided difference per axis (px per frame^3) of the older observations
    (``older``: their weights on the newest three and node products) against the
    quadratic through the newest three: the motion that reference misses (0 with only
    three observations)."""
    if not older:
        return 0.0, 0.0
    (u0, v0), (u1, v1), (u2, v2) = uvs[0], uvs[1], uvs[2]
    au = av = 0.0
    for ((l0, l1, l2), node), (uo, vo) in zip(older, uvs[3:]):
        au += ((uo - l0 * u0 - l1 * u1 - l2 * u2) / node) ** 2
        av += ((vo - l0 * v0 - l1 * v1 - l2 * v2) / node) ** 2
    m = len(older)
    return math.sqrt(au / m), math.sqrt(av / m)


def shifts(tracks: Sequence[ViewTrack], t_from: float, t_to: float
           ) -> list[tuple[float, float, float] | None]:
    """Per track, how it moves from time ``t_from`` to ``t_to`` (s): (du, dv px, the error
    bound of v at ``t_to`` px), ``track.at(t_to)`` minus ``track.at(t_from)`` bit for
    bit, or None where either is None. All tracks in one compiled call
    (:mod:`handrecon.stereo.track_shift`); the tracks must share their settings."""
    if not tracks:
        return []
    first = tracks[0]
    settings, history = first._settings, first._t.maxlen
    pad = [0.0] * (2 * history)
    # One flat list, one array: numpy's per-call cost is most of this, and more so with
    # the caches cold (the frame's decoding and detection ran just before).
    flat: list[float] = []
    for tr in tracks:
        if tr._settings != settings:
            raise ValueError("shifts: the tracks' settings differ")
        n = len(tr._t)
        flat += (n, tr._period or 0.0)
        flat += tr._t
        flat += pad[:history - n]
        flat += itertools.chain.from_iterable(tr._uv)
        flat += pad[:2 * (history - n)]
    w, min_samples, max_ahead, noise_px, k_sigma = settings
    out = shift_tracks(np.fromiter(flat, float, len(flat)), len(tracks), history, w, min_samples,
                       max_ahead, noise_px ** 2, k_sigma, float(t_from), float(t_to), 2.0)
    return [(du, dv, ev) if ok else None for ok, du, dv, ev in out.tolist()]


def warm_up() -> None:
    """Compile, or load from numba's cache, the kernels time alignment runs."""
    _warm_shift()
    _warm_offset()


def align(track: ViewTrack | None, t: float, uv: tuple[float, float]) -> Aligned:
    """``track`` moved to time ``t``; where it cannot say (or there is no track), the
    observation ``uv`` unchanged, flagged UNALIGNED with an unbounded error."""
    a = track.at(t) if track is not None else None
    if a is not None:
        return a
    return Aligned(uv=(float(uv[0]), float(uv[1])), err_px=math.inf, err_uv=(math.inf, math.inf),
                   flag=UNALIGNED, span=0.0)


# ------------------------------------------------------------------------ the take's timing


@dataclass
class PairTiming:
    """How one frame pair is aligned.

    t_left: left capture time (s). t_right: the time to push this pair's right
    observations at (the right frame's capture time when given, else the left's).
    target: the time to read right tracks at: the left capture instant on the right
    tracks' clock (t_left minus the correction in use). dt_right: right capture time minus
    left capture time after that correction, seconds (None: unknown, no alignment).
    source: 'manual' (--offset-ms), 'timestamps', 'estimated' (from the motion), 'none'.
    """

    t_left: float
    t_right: float
    target: float
    dt_right: float | None
    source: str


class TimeSync:
    """One take's offset policy: ``manual_offset`` (s) when given; else the frames' capture
    times; the motion estimate where there are none or where it disagrees with them.

    A correction from the motion is applied only when it is distinguishable from none:
    more than ``k_sigma`` standard errors and ``min_correction_s`` (untimed frames) or
    ``stamp_tolerance_s`` (capture times get the benefit of the doubt) from zero, after
    which it stays in use (it follows the drift). So synchronised takes stay as they were.
    """

    def __init__(self, manual_offset: float | None = None, estimator: OffsetEstimator | None = None,
                 *, min_correction_s: float = 5e-4, stamp_tolerance_s: float = 1e-3,
                 k_sigma: float = 3.0, max_pair_gap_s: float = 0.1) -> None:
        self.max_pair_gap = float(max_pair_gap_s)
        self._clock_mismatch: float | None = None
        if manual_offset is not None and not math.isfinite(manual_offset):
            raise ValueError("manual offset must be finite")
        self.manual = manual_offset
        self.estimator = estimator
        self.min_correction, self.stamp_tolerance, self.k_sigma = min_correction_s, stamp_tolerance_s, k_sigma
        self.last: PairTiming | None = None
        self.fed = False            # observe() was called: the motion is being watched
        self._applied = False       # the motion's correction is in use
        self._disagreed = False     # ... because capture times disagreed with it
        self._dts: list[float] = []
        self._timed = 0
        # (seconds of the take read, correction s) when the offset was read ahead before
        # the run (a recording without capture times): for the summary.
        self.read_ahead: tuple[float, float] | None = None

    def pair(self, t_left: float, t_right: float, timed: bool) -> PairTiming:
        """The timing of the next pair from its two frames' times; ``timed``: both are
        capture times (``StereoFrame.timed``)."""
        t_left, t_right = float(t_left), float(t_right)
        if self.manual is not None:
            # The hand-set offset stands for every pair: the frames' own times are not used.
            timing = PairTiming(t_left, t_left, t_left - self.manual, self.manual, "manual")
        else:
            if timed and abs(t_right - t_left) > self.max_pair_gap:
                # A pair is grabbed together, so its exposures are within about a frame:
                # stamps further apart come from two clocks that disagree (another
                # machine's, a camera's own), and say nothing about the offset.
                self._clock_mismatch = t_right - t_left
                timed = False
            tau = t_right if timed else t_left
            self._timed += bool(timed)
            c = self.estimator.correction() if self.estimator is not None else None
            floor = self.stamp_tolerance if timed else self.min_correction
            se = self.estimator.stderr if self.estimator is not None else None
            if c is not None and not self._applied and abs(c) > max(floor, self.k_sigma * (se or 0.0)):
                self._applied, self._disagreed = True, bool(timed)
            if c is not None and self._applied:
                timing = PairTiming(t_left, tau, t_left - c, tau - t_left + c, "estimated")
            elif timed:
                timing = PairTiming(t_left, tau, t_left, tau - t_left, "timestamps")
            elif c is not None:  # watched, and in sync as far as the motion can tell
                timing = PairTiming(t_left, tau, t_left, 0.0, "estimated")
            else:
                timing = PairTiming(t_left, tau, t_left, None, "none")
        self.last = timing
        if timing.dt_right is not None:
            self._dts.append(timing.dt_right)
        return timing

    def observe(self, rows: Sequence[tuple[float, ViewTrack]]) -> None:
        """This pair's rows for the estimator (see :meth:`OffsetEstimator.add`)."""
        if self.estimator is None or self.last is None:
            return
        self.fed = True
        self.estimator.add(self.last.t_left, self.last.t_right, rows)

    def status(self) -> str | None:
        """A few words for the status line: the offset in use, or None when unknown."""
        t = self.last
        if t is None or t.dt_right is None:
            return None
        tag = {"manual": "set", "timestamps": "stamped", "estimated": "est."}[t.source]
        return f"right {t.dt_right * 1e3:+.1f} ms {tag}"

    def summary(self) -> str | None:
        """One line for the end of a run, or None when there is nothing to say."""
        est = self.estimator
        if self.manual is not None:
            says = est.offset() if est is not None else None  # fed the left's times: the offset
            return (f"right camera offset set by hand: {self.manual * 1e3:+.1f} ms"
                    + (f" (the motion says {says * 1e3:+.1f} ms)" if says is not None else ""))
        line = self._summary_line()
        if line is not None and self.read_ahead is not None:
            line += (f"; read ahead from the take's first {self.read_ahead[0]:.1f} s: "
                     f"{self.read_ahead[1] * 1e3:+.1f} ms")
        if line is not None and self._clock_mismatch is not None:
            line += (f"; the capture times were not used: the two cameras' clocks differ by "
                     f"{self._clock_mismatch * 1e3:+.0f} ms")
        return line

    def _summary_line(self) -> str | None:
        est = self.estimator
        c = est.correction() if est is not None else None
        spread = ""
        if self._dts:
            lo, hi = min(self._dts), max(self._dts)
            spread = f" ({lo * 1e3:+.1f} to {hi * 1e3:+.1f} ms over the take)" if hi - lo >= 5e-5 else ""
        if self._applied and c is not None:
            what = ("from timestamps, corrected from the motion by "
                    f"{c * 1e3:+.1f} ms (they disagreed)" if self._disagreed else "estimated from the motion")
            off = est.offset()
            return (f"right camera offset {what}: {off * 1e3:+.1f} ms at the end "
                    f"(+-{est.stderr * 1e3:.2f} ms){spread}")
        if self._timed and self._dts:
            mean = sum(self._dts) / len(self._dts)
            agree = (f"; the motion agrees within {max(abs(c), est.stderr) * 1e3:.1f} ms"
                     if c is not None else "")
            return f"right camera offset from timestamps: {mean * 1e3:+.1f} ms mean{spread}{agree}"
        if self.fed:
            if c is not None:
                return (f"right camera offset estimated from the motion: {c * 1e3:+.1f} ms "
                        f"(+-{est.stderr * 1e3:.2f} ms), too small to correct")
            return ("right camera offset unknown: no capture times, and too little vertical "
                    "motion to estimate it")
        return None

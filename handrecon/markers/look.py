"""A marker's look in one view, kept from its last clean frame, to find it where colour
cannot: in front of a same-coloured object.

When a marker runs into a look-alike of its own colour the colour mask is one blob, and
any centre taken from it (centroid, mean shift) slides towards the look-alike: 1-1.5 px
on the synthetic takes, 4-5 mm of depth at 45 cm. The ball's shading (its highlight, the
darker rim) still differs from the look-alike's, so a patch of the ball, cut from the last
frame where it was tracked on its own and masked to its disc, is found again by normalised
cross-correlation plus an image alignment, to ~0.1 px along the epipolar row.

Most searches find no match (a look sought where the marker is hidden, a look-alike that
is not the ball): those are told apart before OpenCV's masked correlation (~150-220 us,
float32 through DFTs) by an exact bound on the score it can reach, computed in integers
(:func:`_below`, compiled); only a search the bound cannot rule out is correlated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from handrecon.core.jit import kernel

# The patch spans the ball out to its rim, where the shading changes fastest (what pins
# the position); a round mask leaves out the background behind it, which moves.
_HALF = 1.0
_MASK = 0.85
# The bound (:func:`_below`) against OpenCV's float32 score. Its error, from sums of up to
# ~2e7 grey levels squared, is ~1e-3 at the flattest patch the bound accepts (a spread
# of 1e-4 of the patch's energy, below which float32 loses the variance to cancellation
# and the score can be anything): a search is ruled out only that far below its floor.
_SLACK = 0.05
_FLAT = 1e-4


@dataclass
class Template:
    """patch: (2h+1, 2h+1, 3) uint8 BGR around the marker; offset: marker centre minus the
    patch's centre pixel, px; frame: the tracker frame it was cut at; radius: the
    marker's, px."""

    patch: np.ndarray
    offset: tuple[float, float]
    frame: int
    radius: float
    _mask: np.ndarray | None = None
    _grey: np.ndarray | None = None
    _spread: float | None = None
    _runs: np.ndarray | None = None

    @property
    def mask(self) -> np.ndarray:
        """(2h+1, 2h+1) uint8, 255 inside the ball (made on first use, like ``grey``: most
        looks are cut every frame and never used)."""
        if self._mask is None:
            n = self.patch.shape[0]
            self._mask = np.empty((n, n), np.uint8)
            runs = np.empty((n * ((n + 1) // 2), 3), np.int64)  # at most (n + 1) // 2 a row
            k = _disc(n // 2, float(self.offset[0]), float(self.offset[1]), (_MASK * self.radius) ** 2,
                      self._mask, runs)
            self._runs = runs[:k]
        return self._mask

    @property
    def grey(self) -> np.ndarray:
        if self._grey is None:
            self._grey = cv2.cvtColor(self.patch, cv2.COLOR_BGR2GRAY)
        return self._grey

    @property
    def spread(self) -> float:
        """Standard deviation of ``grey`` inside ``mask`` (the look's contrast)."""
        if self._spread is None:
            self._spread = float(cv2.meanStdDev(self.grey, mask=self.mask)[1][0, 0])
        return self._spread

    @property
    def runs(self) -> np.ndarray:
        """(K, 3) int64: the mask's runs of set pixels, (row, first column, end column)."""
        if self._runs is None:
            self.mask  # noqa: B018 (made with it)
        return self._runs


@kernel
def _disc(h: int, ox: float, oy: float, r2: float, mask: np.ndarray,
          runs: np.ndarray) -> int:  # pragma: no cover (compiled)
    """The ball's mask (2h+1, 2h+1): 255 where (x - ox)^2 + (y - oy)^2 <= r2 for pixel
    offsets x, y in -h..h from the patch's centre, else 0; its runs of set pixels per row
    into ``runs`` (row, first column, end column), their count returned."""
    n = 2 * h + 1
    k = 0
    for j in range(n):
        dy = np.float64(j - h) - oy
        dy2 = dy * dy
        start = -1
        for i in range(n):
            dx = np.float64(i - h) - ox
            on = dx * dx + dy2 <= r2
            mask[j, i] = 255 if on else 0
            if on and start < 0:
                start = i
            elif not on and start >= 0:
                runs[k, 0], runs[k, 1], runs[k, 2] = j, start, i
                k += 1
                start = -1
        if start >= 0:
            runs[k, 0], runs[k, 1], runs[k, 2] = j, start, n
            k += 1
    return k


def cut_template(bgr: np.ndarray, uv, radius: float, frame: int) -> Template | None:
    """The patch around raw pixel ``uv`` (x, y) of a marker of ``radius`` px, or None
    near the image border or for a marker too small to have a look of its own."""
    h = int(round(_HALF * radius))
    if radius < 4.0:  # a few pixels carry no shading to recognise
        return None
    cx, cy = int(round(float(uv[0]))), int(round(float(uv[1])))
    H, W = bgr.shape[:2]
    if cx - h < 0 or cy - h < 0 or cx + h >= W or cy + h >= H:
        return None
    patch = bgr[cy - h:cy + h + 1, cx - h:cx + h + 1].copy()
    return Template(patch, (float(uv[0]) - cx, float(uv[1]) - cy), frame, float(radius))


def find_template(bgr: np.ndarray, tpl: Template, guess, search: int,
                  refine_above: float = 0.0, search_y: int | None = None,
                  floor: float | None = None) -> tuple[np.ndarray, float] | None:
    """Best match of ``tpl`` within ``search`` px (``search_y`` vertically, default the
    same) of raw pixel ``guess`` (x, y): the marker centre (2,) px, sub-pixel, and a
    score (-1..1, 1 = the same look); None when the region leaves the image.

    The score is the normalised correlation times the contrast agreement (the smaller of
    the two patches' brightness spreads over the larger). Correlation alone is blind to
    scale, and a patch of a bigger ball of the same colour, lit the same way, is a gentler
    version of the same shading ramp: it correlates at 0.95 but has a third of the spread.
    A change of light scales both patches alike and keeps the spread ratio. Matches
    scoring under ``refine_above`` are not refined below a pixel (their callers reject
    them; the refinement is the dear part). ``floor``: a search whose best score is
    certainly under it (:func:`_below`) gives None at once, as one leaving the image."""
    h = tpl.patch.shape[0] // 2
    gx, gy = int(round(float(guess[0]))), int(round(float(guess[1])))
    H, W = bgr.shape[:2]
    sy = search if search_y is None else search_y
    x0, y0 = gx - h - search, gy - h - sy
    x1, y1 = gx + h + search + 1, gy + h + sy + 1
    if x0 < 0 or y0 < 0 or x1 > W or y1 > H:
        return None
    # Grey: the shading is what tells the ball from a look-alike of its colour, and the
    # masked correlation costs a third of the colour one.
    a = tpl.grey
    grey = cv2.cvtColor(bgr[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY)
    if floor is not None and _below(grey, a, tpl.runs, tpl.spread, floor - _SLACK, _FLAT):
        return None
    res = cv2.matchTemplate(grey, a, cv2.TM_CCOEFF_NORMED, mask=tpl.mask)
    _, score, _, (bx, by) = cv2.minMaxLoc(res)
    if not math.isfinite(score):
        return None
    dx = _peak(res[by, bx - 1], res[by, bx], res[by, bx + 1]) if 0 < bx < res.shape[1] - 1 else 0.0
    dy = _peak(res[by - 1, bx], res[by, bx], res[by + 1, bx]) if 0 < by < res.shape[0] - 1 else 0.0
    ox, oy = x0 + bx, y0 + by
    n = tpl.patch.shape[0]
    s_tpl = tpl.spread
    patch = cv2.cvtColor(bgr[oy:oy + n, ox:ox + n], cv2.COLOR_BGR2GRAY)
    s_img = float(cv2.meanStdDev(patch, mask=tpl.mask)[1][0, 0])
    score *= min(s_tpl, s_img) / max(s_tpl, s_img, 1e-6)
    if score >= refine_above:
        # The correlation peak of a smooth ball is flat: interpolating it locks towards
        # whole pixels by up to 0.3 px. A few Gauss-Newton steps of the image alignment
        # (ECC, shift only) on the masked patch take it to the sub-pixel shift.
        fine = _align(tpl, bgr, ox, oy, dx, dy)
        if fine is not None:
            dx, dy = fine
    uv = np.array([ox + dx + h + tpl.offset[0], oy + dy + h + tpl.offset[1]])
    return uv, float(score)


@kernel
def _below(grey: np.ndarray, tpl: np.ndarray, runs: np.ndarray, spread: float, cut: float,
           flat: float) -> bool:  # pragma: no cover (compiled)
    """Whether :func:`find_template`'s score is certainly under ``cut`` everywhere in
    ``grey`` (Hr, Wr) uint8 for the (n, n) uint8 template ``tpl`` over its mask's ``runs``
    (:attr:`Template.runs`), of brightness spread ``spread``; False where it cannot say.

    The score at the correlation's best place is its masked correlation c times the
    spreads' agreement a there, and c <= 1: so it is at most the largest c a over all
    places. Computed from integer sums (exact) of the
    masked pixels I, I^2 and T I: c = (N S_TI - S_T S_I) / sqrt((N S_TT - S_T^2)
    (N S_II - S_I^2)), the place's spread sqrt(N S_II - S_I^2) / N. A patch flatter than
    ``flat`` of its energy S_II, or a flat template, is beyond what the bound speaks for
    (OpenCV's float32 variance cancels there): False."""
    n = tpl.shape[0]
    H, W = grey.shape
    ny, nx = H - n + 1, W - n + 1
    N, st, stt = 0, 0, 0
    for k in range(runs.shape[0]):
        r = runs[k, 0]
        for x in range(runs[k, 1], runs[k, 2]):
            v = np.int64(tpl[r, x])
            N += 1
            st += v
            stt += v * v
    nvt = N * stt - st * st
    if N == 0 or nvt <= flat * N * stt:
        return False
    # Row prefix sums of I and I^2 (a run's sums at any place in two look-ups); the
    # correlation of a whole row of places at once (a loop over places vectorises).
    g = np.empty((H, W), np.int64)
    p1 = np.zeros((H, W + 1), np.int64)
    p2 = np.zeros((H, W + 1), np.int64)
    for y in range(H):
        for x in range(W):
            v = np.int64(grey[y, x])
            g[y, x] = v
            p1[y, x + 1] = p1[y, x] + v
            p2[y, x + 1] = p2[y, x] + v * v
    si = np.empty(nx, np.int64)
    sii = np.empty(nx, np.int64)
    sti = np.empty(nx, np.int64)
    for py in range(ny):
        si[:] = 0
        sii[:] = 0
        sti[:] = 0
        for k in range(runs.shape[0]):
            r, a, b = runs[k, 0], runs[k, 1], runs[k, 2]
            q1, q2, row = p1[py + r], p2[py + r], g[py + r]
            for px in range(nx):
                si[px] += q1[px + b] - q1[px + a]
                sii[px] += q2[px + b] - q2[px + a]
            for x in range(a, b):
                t = np.int64(tpl[r, x])
                seg = row[x:x + nx]
                for px in range(nx):
                    sti[px] += t * seg[px]
        for px in range(nx):
            nvi = N * sii[px] - si[px] * si[px]
            if nvi <= flat * N * sii[px]:
                return False
            s_img = np.sqrt(np.float64(nvi)) / N
            agree = min(spread, s_img) / max(spread, s_img, 1e-6)
            c = (N * sti[px] - st * si[px]) / np.sqrt(np.float64(nvt) * np.float64(nvi))
            if c * agree >= cut:
                return False
    return True


def warm_up() -> None:
    """Compile, or load from the cache, the bound with the array types find_template passes."""
    _disc(2, 0.1, -0.2, 3.0, np.empty((5, 5), np.uint8), np.empty((15, 3), np.int64))
    g = np.arange(49, dtype=np.uint8).reshape(7, 7)
    _below(g, g[:5, :5].copy(), np.array([[0, 0, 5]], np.int64), 1.0, 0.5, _FLAT)


def _align(tpl: Template, bgr: np.ndarray, ox: int, oy: int,
           dx: float, dy: float) -> tuple[float, float] | None:
    """Sub-pixel shift (dx, dy) of the patch at (ox, oy) + (dx, dy) by ECC, or None."""
    n = tpl.patch.shape[0]
    H, W = bgr.shape[:2]
    if ox - 1 < 0 or oy - 1 < 0 or ox + n + 1 > W or oy + n + 1 > H:
        return None
    a = tpl.grey
    # One pixel of margin so the shifted patch stays inside what is compared.
    b = cv2.cvtColor(bgr[oy - 1:oy + n + 1, ox - 1:ox + n + 1], cv2.COLOR_BGR2GRAY)
    warp = np.array([[1.0, 0.0, dx + 1.0], [0.0, 1.0, dy + 1.0]], np.float32)
    try:
        _, warp = cv2.findTransformECCWithMask(
            a, b, tpl.mask, np.full(b.shape, 255, np.uint8), warp, cv2.MOTION_TRANSLATION,
            (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-4), 1)
    except cv2.error:
        return None
    fx, fy = float(warp[0, 2]) - 1.0, float(warp[1, 2]) - 1.0
    if not (abs(fx - dx) <= 1.0 and abs(fy - dy) <= 1.0):
        return None  # wandered off: keep the correlation's estimate
    return fx, fy


def _peak(a: float, b: float, c: float) -> float:
    """Sub-pixel offset of the maximum through the scores at -1, 0, +1: a Gaussian's (a
    parabola through the logarithms; the correlation peak is bell-shaped, and a parabola
    through the scores themselves pulls towards the nearer pixel by up to 0.3 px)."""
    a, b, c = (math.log(max(float(v), 1e-6)) for v in (a, b, c))
    d = a - 2.0 * b + c
    return 0.0 if d >= 0 else max(-0.5, min(0.5, 0.5 * (a - c) / d))

"""Batched window gating: HSV boxes, the shared tile, the spur opening, and the compiled
gate against the numpy/OpenCV implementation it replaced (``_reference_gate``)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handrecon.markers.colors import MarkerColor
from handrecon.markers.segment import channel_luts, forward_neighbour_filter, gate_bits, hsv_boxes
from handrecon.markers.window_gate import _GAP, gate_windows

MARKERS = [
    MarkerColor("thumb", [0.0] * 16, [0, 15], (90, 255), val_min=40),    # red, across 0/180
    MarkerColor("index", [0.0] * 16, [5, 6], (120, 240), val_min=60),
    MarkerColor("middle", [0.0] * 16, [2, 9], (60, 255), val_min=30),    # two separate bins
    MarkerColor("ring", [0.0] * 16, [11], (150, 255), val_min=0),
    MarkerColor("little", [0.0] * 16, [], (60, 255), val_min=40),        # nothing selected
]


def _in_boxes(hsv: np.ndarray, boxes) -> np.ndarray:
    m = np.zeros(hsv.shape[:2], bool)
    for lo, hi in boxes:
        m |= cv2.inRange(hsv, lo, hi) > 0
    return m


def test_hsv_boxes_pass_exactly_what_the_lookup_gate_passes() -> None:
    rng = np.random.default_rng(0)
    hsv = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    hsv[:, :, 0] = rng.integers(0, 180, (64, 96))
    bits = gate_bits(hsv, channel_luts(MARKERS))
    for k, m in enumerate(MARKERS):
        np.testing.assert_array_equal(_in_boxes(hsv, hsv_boxes(m)), (bits >> k) & 1 > 0, err_msg=m.name)
    assert len(hsv_boxes(MARKERS[0])) == 2 and len(hsv_boxes(MARKERS[2])) == 2


def _reference(bgr: np.ndarray, marker: MarkerColor, box, L: int) -> np.ndarray:
    """One window on its own: gate, neighbour search, 0/255."""
    x0, y0, x1, y1 = box
    hsv = cv2.cvtColor(np.ascontiguousarray(bgr[y0:y1, x0:x1]), cv2.COLOR_BGR2HSV)
    g = forward_neighbour_filter(gate_bits(hsv, channel_luts([marker])), L)
    return np.where(g > 0, 255, 0).astype(np.uint8)


def _scene(rng: np.random.Generator) -> np.ndarray:
    img = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    for _ in range(12):  # saturated blobs of assorted hues on the noise
        hue = int(rng.integers(0, 180))
        colour = cv2.cvtColor(np.uint8([[[hue, 230, 220]]]), cv2.COLOR_HSV2BGR)[0, 0].tolist()
        cv2.circle(img, (int(rng.integers(0, 160)), int(rng.integers(0, 120))), int(rng.integers(2, 12)),
                   colour, -1)
    return img


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_gate_windows_equals_each_window_on_its_own(seed: int) -> None:
    rng = np.random.default_rng(seed)
    views = []
    for _ in range(2):
        bgr = _scene(rng)
        items = []
        for bit in range(4):
            x0, y0 = int(rng.integers(0, 120)), int(rng.integers(0, 80))
            box = (x0, y0, x0 + int(rng.integers(4, 40)), y0 + int(rng.integers(4, 40)))
            items.append((bit, hsv_boxes(MARKERS[bit]), box, 0))
        items.append((1, hsv_boxes(MARKERS[1]), None, 0))  # an empty window keeps its slot
        views.append((bgr, items))
    out = gate_windows(views, 2)
    for (bgr, items), got in zip(views, out):
        assert got[-1] is None
        for (bit, _, box, _), g in zip(items[:-1], got[:-1]):
            np.testing.assert_array_equal(g.mask, _reference(bgr, MARKERS[bit], box, 2))
            x0, y0, x1, y1 = box
            np.testing.assert_array_equal(g.hsv, cv2.cvtColor(np.ascontiguousarray(bgr[y0:y1, x0:x1]),
                                                              cv2.COLOR_BGR2HSV))
            np.testing.assert_array_equal(g.tile[:y1 - y0, g.col:g.col + x1 - x0], bgr[y0:y1, x0:x1])


def test_opening_cuts_a_touching_stripe_and_keeps_the_disc_outline() -> None:
    index = MARKERS[1]
    colour = cv2.cvtColor(np.uint8([[[62, 200, 200]]]), cv2.COLOR_HSV2BGR)[0, 0].tolist()
    bgr = np.full((60, 60, 3), 90, np.uint8)
    cv2.circle(bgr, (30, 30), 10, colour, -1)
    cv2.line(bgr, (40, 30), (59, 30), colour, 2)  # a cable of the marker's colour
    disc = np.zeros((60, 60), np.uint8)
    cv2.circle(disc, (30, 30), 10, 255, -1)
    (g,), = gate_windows([(bgr, [(0, hsv_boxes(index), (0, 0, 60, 60), 7)])], 2)
    assert (g.mask[30, 45:58] > 0).all()  # the stripe passes the colour gate ...
    assert not (g.clean[28:33, 45:58] > 0).any()  # ... and the opening cuts it off
    np.testing.assert_array_equal(g.clean & disc, disc)  # every disc pixel kept
    assert np.count_nonzero(g.clean & ~disc) <= 6  # at most the stripe's root


# --- The compiled gate against the implementation it replaced -----------------------------


def _reference_fns_flat(buf: np.ndarray, n: int, W: int, L: int) -> np.ndarray:
    """The former whole-array forward neighbour search (segment.py before the kernel) on a
    padded flat buffer: h rows of width W ending in L zero columns, L + 1 zero rows after."""
    M: dict[tuple[int, int], np.ndarray] = {}
    good = None
    for a in range(L + 1):
        for b in range(L + 1):
            if a == 0 and b == 0:
                M[0, 0] = buf[:n]
                continue
            if a == 0:
                prev = M[0, b - 1]
            elif b == 0:
                prev = M[a - 1, 0]
            else:
                prev = M[a - 1, b] | M[a, b - 1]
                prev |= M[a - 1, b - 1]
            o = b * W + a
            cur = M[a, b] = np.bitwise_and(buf[o:o + n], prev, out=prev if a and b else None)
            if a == L or b == L:
                if good is None:
                    good = cur.copy()
                else:
                    good |= cur
    kept = np.zeros_like(buf)
    kept[:n] = good
    for (a, b), mm in M.items():
        if a == 0 and b == 0:
            continue
        o = b * W + a
        if a < L and b < L:
            mm &= good
        kept[o:o + n] |= mm
    return kept[:n]


def _reference_gate(views, min_extent):
    """The former gate_windows, verbatim but for names: cv2.inRange per marker, both views
    as byte planes of one 16-bit canvas searched at once, cv2.morphologyEx per opening size
    on the strip of all windows. Returns per view, per window, (mask, clean) or None."""
    ell = {k: cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) for k in (3, 5, 7)}
    items = sorted((bit, v, hb, box, k, i) for v, (_, ws) in enumerate(views)
                   for i, (bit, hb, box, k) in enumerate(ws) if box is not None)
    out = [[None] * len(ws) for _, ws in views]
    if not items:
        return out
    widths = [it[3][2] - it[3][0] for it in items]
    heights = [it[3][3] - it[3][1] for it in items]
    offs, a = [], 0
    for w in widths:
        offs.append(a)
        a += w + _GAP
    th, tw = max(heights), a
    tile = np.empty((th, tw, 3), np.uint8)
    for (_, v, _, (x0, y0, x1, y1), _, _), a, w, h in zip(items, offs, widths, heights):
        tile[:h, a:a + w] = views[v][0][y0:y1, x0:x1]
    hsv = cv2.cvtColor(tile, cv2.COLOR_BGR2HSV)
    L = max(int(min_extent), 0)
    cw = max(widths) + L
    nc = th * cw
    planes = [np.zeros((th, cw), np.uint8) for _ in views]
    bits = np.zeros(tw, np.uint16)
    j = 0
    while j < len(items):
        e = j + 1
        while e < len(items) and items[e][0] == items[j][0] and items[e][2] == items[j][2]:
            e += 1
        a0, hh = offs[j], max(heights[j:e])
        span = hsv[:hh, a0:offs[e - 1] + widths[e - 1]]
        hb = items[j][2]
        m = cv2.inRange(span, *hb[0])
        for lo, hi in hb[1:]:
            m |= cv2.inRange(span, lo, hi)
        m &= np.uint8(1 << items[j][0])
        for (bit, v, _, _, _, _), a, w, h in zip(items[j:e], offs[j:e], widths[j:e], heights[j:e]):
            planes[v][:h, :w] |= m[:h, a - a0:a - a0 + w]
            bits[a:a + w] = 1 << (bit + 8 * v)
        j = e
    buf = np.zeros((th + L + 1) * cw, np.uint16)
    if len(planes) > 1:
        buf[:nc] = (planes[0].astype(np.uint16) | (planes[1].astype(np.uint16) << 8)).ravel()
    else:
        buf[:nc] = planes[0].ravel()
    clean = (_reference_fns_flat(buf, nc, cw, L) if L > 0 else buf[:nc]).reshape(th, cw)
    strip16 = np.zeros((th, tw), np.uint16)
    for a, w, h in zip(offs, widths, heights):
        strip16[:h, a:a + w] = clean[:h, :w]
    strip16 &= bits
    strip = cv2.compare(strip16, 0, cv2.CMP_GT)
    spans: dict[int, list[int]] = {}
    for it, a, w in zip(items, offs, widths):
        if it[4]:
            sp = spans.setdefault(it[4], [max(a - _GAP, 0), 0])
            sp[1] = a + w + _GAP
    opened = {}
    for k, (c0, c1) in spans.items():
        sub = strip[:, c0:c1]
        core = cv2.morphologyEx(sub, cv2.MORPH_OPEN, ell[k])
        opened[k] = (cv2.bitwise_and(cv2.dilate(core, ell[3]), sub), c0)
    for (_, v, _, _, ks, i), a, w, h in zip(items, offs, widths, heights):
        m = strip[:h, a:a + w]
        if ks:
            o, c0 = opened[ks]
            c = o[:h, a - c0:a - c0 + w]
        else:
            c = m
        out[v][i] = (m, c)
    return out


def _random_boxes(rng: np.random.Generator) -> list:
    """1-3 inclusive HSV boxes, some wide (dense, noisy masks), some narrow."""
    out = []
    for _ in range(int(rng.integers(1, 4))):
        h0 = int(rng.integers(0, 180))
        h1 = min(179, h0 + int(rng.integers(0, 90)))
        s0 = int(rng.integers(0, 200))
        v0 = int(rng.integers(0, 150))
        out.append(((h0, s0, v0), (h1, int(rng.integers(s0, 256)), 255)))
    return out


def _structured_scene(rng: np.random.Generator, shape=(110, 150)) -> np.ndarray:
    """Noise with saturated discs and thin stripes touching them, in assorted hues."""
    img = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    for _ in range(14):
        colour = cv2.cvtColor(np.uint8([[[int(rng.integers(0, 180)), 230, 220]]]),
                              cv2.COLOR_HSV2BGR)[0, 0].tolist()
        c = (int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0])))
        r = int(rng.integers(3, 16))
        cv2.circle(img, c, r, colour, -1)
        if rng.random() < 0.6:  # a stripe (cable) of the disc's colour from its rim
            ang = rng.uniform(0, 2 * np.pi)
            p0 = (int(c[0] + r * np.cos(ang)), int(c[1] + r * np.sin(ang)))
            p1 = (int(c[0] + 3 * r * np.cos(ang)), int(c[1] + 3 * r * np.sin(ang)))
            cv2.line(img, p0, p1, colour, int(rng.integers(1, 3)))
    return img


def _random_views(rng: np.random.Generator, n_views: int, structured: bool):
    views = []
    for _ in range(n_views):
        bgr = _structured_scene(rng) if structured else rng.integers(0, 256, (110, 150, 3), dtype=np.uint8)
        if rng.random() < 0.3:  # a frame that is a view (rows not contiguous): copied by numpy
            wide = np.zeros((110, 156, 3), np.uint8)
            wide[:, 3:153] = bgr
            bgr = wide[:, 3:153]
        H, W = bgr.shape[:2]
        items = []
        for bit in rng.permutation(8)[:int(rng.integers(1, 7))]:
            w, h = int(rng.integers(8, 71)), int(rng.integers(8, 71))
            where = rng.random()
            # corners and edges of the image as well as anywhere inside it
            x0 = 0 if where < 0.2 else W - w if where < 0.4 else int(rng.integers(0, W - w + 1))
            where = rng.random()
            y0 = 0 if where < 0.25 else H - h if where < 0.45 else int(rng.integers(0, H - h + 1))
            box = None if rng.random() < 0.1 else (x0, y0, x0 + w, y0 + h)
            items.append((int(bit), _random_boxes(rng), box, int(rng.choice([0, 3, 5, 7]))))
        views.append((bgr, items))
    return views


def _assert_same_as_reference(views, L: int) -> int:
    got, want = gate_windows(views, L), _reference_gate(views, L)
    n = 0
    for (bgr, items), gv, wv in zip(views, got, want):
        for (_, _, box, k), g, r in zip(items, gv, wv):
            assert (g is None) == (r is None) == (box is None)
            if g is None:
                continue
            np.testing.assert_array_equal(g.mask, r[0], err_msg=f"mask {box} k={k} L={L}")
            np.testing.assert_array_equal(g.clean, r[1], err_msg=f"clean {box} k={k} L={L}")
            x0, y0, x1, y1 = box
            np.testing.assert_array_equal(g.tile[:y1 - y0, g.col:g.col + x1 - x0], bgr[y0:y1, x0:x1])
            n += 1
    return n


@pytest.mark.parametrize("L", [0, 1, 2, 3])
@pytest.mark.parametrize("n_views", [1, 2])
def test_compiled_gate_equals_former_implementation_random(L: int, n_views: int) -> None:
    rng = np.random.default_rng(10 * L + n_views)
    n = 0
    for trial in range(12):
        n += _assert_same_as_reference(_random_views(rng, n_views, structured=trial % 2 == 1), L)
    assert n > 12 * n_views  # windows were compared, not skipped


def test_compiled_gate_equals_former_implementation_on_discs_and_stripes() -> None:
    rng = np.random.default_rng(5)
    index = MARKERS[1]
    colour = cv2.cvtColor(np.uint8([[[62, 200, 200]]]), cv2.COLOR_HSV2BGR)[0, 0].tolist()
    for _ in range(10):
        views = []
        for _ in range(2):
            bgr = np.full((90, 120, 3), 90, np.uint8)
            c = (int(rng.integers(10, 110)), int(rng.integers(10, 80)))
            r = int(rng.integers(4, 14))
            cv2.circle(bgr, c, r, colour, -1)
            cv2.line(bgr, (c[0] + r - 1, c[1]), (119, c[1] + int(rng.integers(-20, 20))), colour,
                     int(rng.integers(1, 3)))
            items = [(0, hsv_boxes(index), (max(c[0] - 2 * r, 0), max(c[1] - 2 * r, 0),
                                            min(c[0] + 2 * r + 1, 120), min(c[1] + 2 * r + 1, 90)), k)
                     for k in (3, 5, 7)]
            items = [(b, hb, box, k) for b, (_, hb, box, k) in enumerate(items)]
            views.append((bgr, items))
        _assert_same_as_reference(views, 2)


def test_window_border_is_the_former_strips_border() -> None:
    """4 px bands along a window's edges are narrower than the 7 px opening, so they survive
    only where the erosion reads 255 beyond the edge: above the top (always), left of the
    strip's first window, below the tallest window; not beside gaps or below a shorter one."""
    bgr = np.full((80, 80, 3), 90, np.uint8)
    colour = cv2.cvtColor(np.uint8([[[62, 200, 200]]]), cv2.COLOR_HSV2BGR)[0, 0]
    bgr[:, :4] = bgr[:4] = bgr[26:30] = bgr[16:20] = colour  # left, top, two bottom bands
    hb = hsv_boxes(MARKERS[1])
    items = [(0, hb, (0, 0, 30, 30), 7), (1, hb, (0, 0, 30, 30), 7), (2, hb, (0, 0, 30, 20), 7)]
    views = [(bgr, items)]
    _assert_same_as_reference(views, 2)
    first, second, short = gate_windows(views, 2)[0]
    for g in (first, second, short):
        assert (g.mask[:, :4] == 255).all() and (g.mask[:4] == 255).all() and (g.mask[-4:] == 255).all()
        assert (g.clean[0, 4:-4] == 255).all()  # top band
    assert (first.clean[4:-4, 0] == 255).all() and not second.clean[4:-4, 0].any()  # left band
    assert (second.clean[-1, 4:-4] == 255).all() and not short.clean[-1, 4:-4].any()  # bottom band


def test_even_opening_size_is_refused() -> None:
    bgr = np.zeros((20, 20, 3), np.uint8)
    with pytest.raises(ValueError, match="odd"):
        gate_windows([(bgr, [(0, hsv_boxes(MARKERS[1]), (0, 0, 10, 10), 4)])], 2)


# --- The tile's HSV: OpenCV's 8-bit conversion, computed in the gate pass -----------------


def test_hsv_division_tables_round_as_opencv_tables() -> None:
    """The kernel takes OpenCV's tables round((255 << 12) / v) and round((180 << 12) / (6 d))
    from float32 divisions: equal to the exact rational rounding (no value is a tie)."""
    i = np.arange(1, 256)
    exact_s = (2 * (255 << 12) + i) // (2 * i)
    exact_h = (2 * (180 << 12) + 6 * i) // (12 * i)
    assert not ((2 * (255 << 12)) % (2 * i) == i).any() and not ((2 * (180 << 12)) % (12 * i) == 6 * i).any()
    f = i.astype(np.float32)
    np.testing.assert_array_equal(np.rint(np.float32(255 << 12) / f).astype(np.int64), exact_s)
    np.testing.assert_array_equal(np.rint(np.float32(30 << 12) / f).astype(np.int64), exact_h)


def test_tile_hsv_is_cvtcolor_for_all_colours() -> None:
    """Every one of the 2^24 BGR colours converts to cv2.cvtColor's COLOR_BGR2HSV exactly."""
    from handrecon.markers.window_gate import bgr_hsv

    c = np.arange(1 << 24, dtype=np.uint32)
    bgr = np.stack([c & 255, (c >> 8) & 255, c >> 16], -1).astype(np.uint8)
    got = np.empty_like(bgr)
    bgr_hsv(bgr.reshape(-1), got.reshape(-1), 0, len(bgr))
    want = cv2.cvtColor(bgr.reshape(4096, 4096, 3), cv2.COLOR_BGR2HSV).reshape(-1, 3)
    np.testing.assert_array_equal(got, want)
    part = np.full_like(bgr[:100], 7)  # a run x0..x1 leaves the pixels around it alone
    bgr_hsv(bgr[:100].reshape(-1), part.reshape(-1), 10, 90)
    np.testing.assert_array_equal(part[10:90], want[10:90])
    assert (part[:10] == 7).all() and (part[90:] == 7).all()


def test_window_leaving_its_image_is_refused() -> None:
    bgr = np.zeros((20, 30, 3), np.uint8)
    for box in ((0, 0, 31, 10), (0, 15, 10, 21), (-1, 0, 10, 10), (5, 5, 5, 10)):
        with pytest.raises(ValueError, match="empty or leaves"):
            gate_windows([(bgr, [(0, hsv_boxes(MARKERS[1]), box, 3)])], 2)

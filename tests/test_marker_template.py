"""A marker's kept look finds it in front of a look-alike of its own colour."""

from __future__ import annotations

import numpy as np

from handrecon.markers.look import cut_template, find_template

COLOUR = np.array([200.0, 190.0, 40.0])  # BGR, cyan-ish


_SS = 4  # supersampling: edges and shading at the true sub-pixel position


def _sphere(img: np.ndarray, c, r: float) -> None:
    """A Lambert-shaded ball of ``COLOUR`` (light from the upper left) drawn over ``img``
    (H, W, 3) float at sub-pixel centre ``c`` px, supersampled."""
    h, w = img.shape[:2]
    yy, xx = (np.mgrid[0:h * _SS, 0:w * _SS].astype(float) + 0.5) / _SS - 0.5
    dx, dy = (xx - c[0]) / r, (yy - c[1]) / r
    inside = dx * dx + dy * dy < 1.0
    nz = np.sqrt(np.clip(1.0 - dx * dx - dy * dy, 0.0, 1.0))
    shade = np.clip(-0.4 * dx - 0.5 * dy + 0.77 * nz, 0.0, 1.0) * 0.8 + 0.2
    big = np.repeat(np.repeat(img, _SS, 0), _SS, 1)
    big[inside] = shade[inside, None] * COLOUR
    img[:] = big.reshape(h, _SS, w, _SS, 3).mean(axis=(1, 3))


def _image(*balls) -> np.ndarray:
    img = np.full((120, 160, 3), 90.0)
    for c, r in balls:
        _sphere(img, c, r)
    return np.round(img).astype(np.uint8)


def test_look_found_to_a_fifth_of_a_pixel_in_front_of_a_same_coloured_ball() -> None:
    tpl = cut_template(_image(((50.3, 60.6), 12.0)), (50.3, 60.6), 12.0, frame=0)
    assert tpl is not None
    true = (87.45, 55.15)
    merged = _image(((110.0, 70.0), 40.0), (true, 12.0))  # the marker over the look-alike's edge
    uv, score = find_template(merged, tpl, (true[0] + 3.0, true[1] - 2.0), search=6)
    assert score > 0.9
    assert np.linalg.norm(uv - true) < 0.2
    # Far from the marker, only the look-alike: nothing matches as well.
    _, elsewhere = find_template(merged, tpl, (120.0, 80.0), search=6)
    assert elsewhere < score - 0.1


def test_no_look_near_the_border_or_for_tiny_markers() -> None:
    img = np.zeros((50, 50, 3), np.uint8)
    assert cut_template(img, (3.0, 25.0), 10.0, 0) is None
    assert cut_template(img, (25.0, 25.0), 3.0, 0) is None
    tpl = cut_template(img, (25.0, 25.0), 10.0, 0)
    assert find_template(img, tpl, (5.0, 25.0), search=4) is None


def _brute_bound(grey: np.ndarray, tpl, spread: float) -> float:
    """The largest masked correlation times spread agreement over all places, in float64
    numpy (the textbook masked zero-mean correlation, one place at a time)."""
    m = tpl.mask > 0
    n = tpl.grey.shape[0]
    t = tpl.grey[m].astype(float)
    t = t - t.mean()
    best = -np.inf
    for y in range(grey.shape[0] - n + 1):
        for x in range(grey.shape[1] - n + 1):
            i = grey[y:y + n, x:x + n][m].astype(float)
            i = i - i.mean()
            c = float(t @ i) / np.sqrt(float(t @ t) * float(i @ i))
            s = float(np.sqrt((i * i).mean()))
            best = max(best, c * min(spread, s) / max(spread, s, 1e-6))
    return best


def test_the_bound_is_the_brute_force_maximum_and_never_rules_out_a_match() -> None:
    import cv2

    from handrecon.markers.look import _FLAT, _below

    rng = np.random.default_rng(3)
    for trial in range(12):
        img = np.full((70, 90, 3), 90.0)
        for _ in range(3):
            _sphere(img, rng.uniform(10, 80, 2), rng.uniform(6, 14))
        img = np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
        tpl = cut_template(img, rng.uniform(20, 50, 2), rng.uniform(5, 11), 0)
        guess = rng.uniform(25, 45, 2)
        search, sy = int(rng.integers(2, 12)), int(rng.integers(2, 6))
        gx, gy, h = int(round(guess[0])), int(round(guess[1])), tpl.patch.shape[0] // 2
        grey = cv2.cvtColor(img[gy - h - sy:gy + h + sy + 1, gx - h - search:gx + h + search + 1], cv2.COLOR_BGR2GRAY)
        bound = _brute_bound(grey, tpl, tpl.spread)
        for cut in (bound - 1e-6, bound + 1e-6):
            assert _below(grey, tpl.grey, tpl.runs, tpl.spread, cut, _FLAT) == (bound < cut)
        # OpenCV's own search (no floor) scores at most the bound; with a floor above it,
        # the same search gives None.
        exact = find_template(img, tpl, guess, search, search_y=sy)
        assert exact is not None and exact[1] <= bound + 1e-3
        assert find_template(img, tpl, guess, search, search_y=sy, floor=bound + 0.06) is None
        assert find_template(img, tpl, guess, search, search_y=sy, floor=bound) is not None


def test_a_flat_patch_is_left_to_the_exact_search() -> None:
    from handrecon.markers.look import _FLAT, _below

    img = _image(((50.3, 60.6), 12.0))
    tpl = cut_template(img, (50.3, 60.6), 12.0, frame=0)
    flat = np.full((40, 40), 90, np.uint8)  # the background: no variance at any place
    assert not _below(flat, tpl.grey, tpl.runs, tpl.spread, 0.75, _FLAT)


def test_the_mask_is_the_disc_and_its_runs_its_set_pixels() -> None:
    """The compiled mask against the numpy disc it replaced, over random sub-pixel centres
    and radii; its runs against the mask's set pixels."""
    rng = np.random.default_rng(11)
    img = np.zeros((80, 80, 3), np.uint8)
    for _ in range(200):
        r = float(rng.uniform(4.0, 20.0))
        uv = rng.uniform(30.0, 50.0, 2)
        tpl = cut_template(img, uv, r, 0)
        h = tpl.patch.shape[0] // 2
        yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
        inside = (xx - tpl.offset[0]) ** 2 + (yy - tpl.offset[1]) ** 2 <= (0.85 * r) ** 2
        assert np.array_equal(tpl.mask, np.where(inside, 255, 0).astype(np.uint8))
        again = np.zeros_like(inside)
        for row, a, b in tpl.runs:
            assert not again[row, a:b].any()
            again[row, a:b] = True
        assert np.array_equal(again, inside)

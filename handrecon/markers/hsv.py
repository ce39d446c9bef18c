"""OpenCV's 8-bit BGR -> HSV for compiled loops, bit for bit ``cv2.cvtColor(..,
COLOR_BGR2HSV)``: every colour model was tuned on that HSV, so every compiled gate converts
as OpenCV does.

OpenCV (imgproc, color_hsv) works in fixed point with hsv_shift 12: V = max(B, G, R),
diff = V - min(B, G, R), S = (diff * sdiv[V] + 2^11) >> 12, and H = (the sector's
difference * hdiv[diff] + 2^11) >> 12, plus 180 where negative; its tables are
sdiv[v] = round((255 << 12) / v) and hdiv[d] = round((180 << 12) / (6 d)), 0 at 0. Here each
table entry comes from a float32 division, which vectorises where a table lookup does
not; no entry is a tie, so the divisions round to the tables' integers for every v and d
(``tests/test_window_gate.py`` checks that, and all 2^24 colours against OpenCV).
"""

from __future__ import annotations

import numpy as np

from handrecon.core.jit import kernel

HSV_SHIFT = 12


@kernel(inline=True)
def hsv_of(b, g, r):  # pragma: no cover (compiled)
    """(h, s, v) int32 of one 8-bit BGR pixel (b, g, r as int32): hue 0-179."""
    i32 = np.int32  # every step cast back to 32 bits: numba's integers widen to 64 (half the lanes)
    half, sh, one = i32(1 << (HSV_SHIFT - 1)), i32(HSV_SHIFT), i32(1)
    v = max(b, max(g, r))
    diff = i32(v - min(b, min(g, r)))
    # sdiv[v], hdiv[diff] ((180 << 12) / 6 = 30 << 12); diff is 0 where v is, and the
    # hue's difference where diff is, so 1 stands in for a divisor 0 (the tables' 0).
    sdiv = i32(np.rint(np.float32(255 << HSV_SHIFT) / np.float32(max(v, one))))
    hdiv = i32(np.rint(np.float32(30 << HSV_SHIFT) / np.float32(max(diff, one))))
    s = i32(i32(i32(diff * sdiv) + half) >> sh)
    if v == r:
        h = i32(g - b)
    elif v == g:
        h = i32(i32(b - r) + i32(2 * diff))
    else:
        h = i32(i32(r - g) + i32(4 * diff))
    h = i32(i32(i32(h * hdiv) + half) >> sh)
    h = i32(h + i32(180)) if h < 0 else h
    return h, s, v

"""The compiled track shift (handrecon.stereo.track_shift via time_align.shifts) against
two oracles: ViewTrack.at, the Python model it compiles, bit for bit on random tracks;
and the closed form of a noise-free steady motion, which every fit reproduces."""

import math
import random

from handrecon.stereo.time_align import ViewTrack, shifts


def _at_shift(tr: ViewTrack, t0: float, t1: float):
    a0, a1 = tr.at(t0), tr.at(t1)
    if a0 is None or a1 is None:
        return None
    return (a1.uv[0] - a0.uv[0], a1.uv[1] - a0.uv[1], a1.err_uv[1])


def test_shifts_equal_at_bit_for_bit_on_random_tracks():
    rng = random.Random(7)
    defined = 0
    for _ in range(3000):
        period = rng.choice([1 / 30, 1 / 25])
        base = rng.uniform(0.0, 50.0)
        tracks = []
        for m in range(rng.randint(1, 6)):
            tr, t = ViewTrack(), base
            for _ in range(rng.randint(0, 10)):
                t += period * rng.uniform(0.8, 1.2) * (3 if rng.random() < 0.05 else 1)
                tr.push(t, (100 + 60 * math.sin(3 * t + m) + rng.gauss(0, 0.2),
                            200 + 40 * math.cos(2 * t) + rng.gauss(0, 0.2)))
            tracks.append(tr)
        t0 = base + rng.uniform(0.0, 0.45)
        t1 = t0 + rng.uniform(-0.03, 0.03)
        want = [_at_shift(tr, t0, t1) for tr in tracks]
        assert shifts(tracks, t0, t1) == want
        defined += sum(w is not None for w in want)
    assert defined > 500  # most trials had tracks that could say


def test_shift_of_steady_motion_is_its_displacement():
    # Constant velocity: every candidate fit (quadratics, line) passes through it exactly,
    # up to rounding, so the shift is the closed-form displacement.
    def pos(t):
        return 3 + 240 * t, 7 - 95 * t

    tr = ViewTrack()
    for k in range(8):
        tr.push(k / 30, pos(k / 30))
    t0, t1 = 8 / 30, 8 / 30 - 0.011
    (du, dv, ev), = shifts([tr], t0, t1)
    (u0, v0), (u1, v1) = pos(t0), pos(t1)
    assert abs(du - (u1 - u0)) < 1e-9 and abs(dv - (v1 - v0)) < 1e-9
    assert 0 < ev < 1.0  # noise only: no bias


def test_shifts_none_where_the_track_cannot_say():
    short, old = ViewTrack(), ViewTrack()
    short.push(0.0, (1.0, 1.0))
    short.push(1 / 30, (2.0, 2.0))
    for k in range(5):
        old.push(k / 30, (k, k))
    assert shifts([short, old], 4 / 30 + 0.2, 4 / 30 + 0.21) == [None, None]  # too few; too far ahead
    assert shifts([], 0.0, 1.0) == []

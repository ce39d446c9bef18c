"""The compiled kernels' cache: keyed by the source, and known to be filled."""

from __future__ import annotations

import numba

from handrecon.core.jit import compiled_before
from handrecon.tracking.tracker import warm_up


def test_after_a_warm_up_the_tracking_kernels_are_cached():
    assert numba.config.CACHE_DIR  # a writable folder was found
    warm_up()
    assert compiled_before("window_gate", "limb", "blob_moments", "look", "search", "search_scan")
    assert not compiled_before("window_gate", "no_such_module")


def test_after_a_warm_up_the_hand_kernels_are_cached():
    from handrecon.hand.solver import warm_up as warm_up_hand

    warm_up_hand()
    assert compiled_before("finger_ik", "solution_space", "thumb_ik", "solver", "palm_residuals")

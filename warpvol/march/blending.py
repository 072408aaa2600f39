"""Building blocks the blend modes (:mod:`warpvol.modes`) share, as :mod:`.skipping` is the skip
modes'."""

# No ``from __future__ import annotations`` here: Warp reads the annotations of the functions.

import warp as wp


def zero_init(State):
    """``BlendFuncs.init`` of a mode whose ray state starts at all zeros: ``State()``."""

    @wp.func
    def init() -> State:
        return State()

    return init

"""The ray-interval cut every ray kind and scene feature shares: clip ``t`` to one axis' slab.

The index box (:mod:`.rays`), the crop box (:mod:`.clip`) and a sort-last part's owned box
(:mod:`.slab`) are each three of these cuts, through the same float64 operations, so a ray cut
into parts is the whole ray's lattice to the bit.
"""

# No ``from __future__ import annotations``: Warp reads the annotations of the functions.

import warp as wp


@wp.func
def _cut(o: wp.float64, d: wp.float64, lo: wp.float64, hi: wp.float64, t: wp.vec2d, outside: bool) -> wp.vec2d:
    if d == wp.float64(0.0):
        if outside:
            return wp.vec2d(wp.float64(1.0), wp.float64(0.0))
        return t
    ta = (lo - o) / d
    tb = (hi - o) / d
    if ta > tb:
        tmp = ta
        ta = tb
        tb = tmp
    return wp.vec2d(wp.max(t[0], ta), wp.min(t[1], tb))


@wp.func
def clip_interval(o: wp.float64, d: wp.float64, lo: wp.float64, hi: wp.float64, t: wp.vec2d) -> wp.vec2d:
    """Clip the parameter interval t = (t0, t1) to lo <= o + s d <= hi; parallel rays safe."""
    return _cut(o, d, lo, hi, t, o < lo or o > hi)


@wp.func
def clip_interval_half_open(o: wp.float64, d: wp.float64, lo: wp.float64, hi: wp.float64,
                            t: wp.vec2d) -> wp.vec2d:
    """:func:`clip_interval` to the half-open lo <= o + s d < hi: a ray along a face shared by two
    sort-last parts belongs to one of them."""
    return _cut(o, d, lo, hi, t, o < lo or o >= hi)

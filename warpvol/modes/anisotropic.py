"""``skip="anisotropic"``: eight one-sided Chebyshev maps, one per ray-direction octant, counting
only the occupied blocks ahead of the ray (longer jumps near surfaces behind it)."""

# No ``from __future__ import annotations`` in a mode file: Warp reads the annotations.

import numpy as np
import warp as wp

from ..march.skipping import jump_steps
from ..skipmaps.distance import anisotropic_distance_device
from .registry import MapBuilder, SkipFuncs, SkipMode, register_skip


@wp.struct
class OctantMaps:
    """Eight one-sided Chebyshev maps (8, bz, by, bx), one per ray-direction octant."""

    map: wp.array4d(dtype=wp.uint8)
    block_size: int
    nblocks: wp.vec3i
    inv_block: float  # as warpvol.march.skipping.BlockMaps
    occ_box: wp.array(dtype=wp.int32)


def anisotropic_reference(occupied) -> np.ndarray:
    """Brute force per octant (bit 0: x < 0, bit 1: y < 0, bit 2: z < 0), saturated at 255 (NumPy)."""
    occ = np.asarray(occupied, dtype=bool)
    idx = np.indices(occ.shape).reshape(3, -1).T  # (z, y, x)
    out = np.full((8, idx.shape[0]), 255, np.int64)
    for o in range(8):
        s = np.array([-1 if o & 4 else 1, -1 if o & 2 else 1, -1 if o & 1 else 1])
        for c in np.argwhere(occ):
            diff = c - idx
            ahead = np.all(s * diff >= 0, axis=1)
            out[o] = np.where(ahead, np.minimum(out[o], np.abs(diff).max(axis=1)), out[o])
    return np.minimum(out, 255).astype(np.uint8).reshape(8, *occ.shape)


#: The per-octant maps, (8, bz, by, bx) uint8 blocks.
OCTANT_MAPS = MapBuilder("aniso", anisotropic_distance_device, anisotropic_reference)


@wp.func
def octant(maps: OctantMaps, dstep: wp.vec3) -> int:
    o = int(0)
    if dstep[0] < 0.0:
        o = o + 1
    if dstep[1] < 0.0:
        o = o + 2
    if dstep[2] < 0.0:
        o = o + 4
    return o


def build(cfg) -> SkipFuncs:
    @wp.func
    def lookup(maps: OctantMaps, p: wp.vec3, dstep: wp.vec3, inv: wp.vec3, blk: wp.vec3i,
               ctx: int) -> int:
        d = int(maps.map[ctx, blk[2], blk[1], blk[0]])
        if d == 0:
            return 0
        return jump_steps(p, inv, blk, d, maps.block_size)

    return SkipFuncs(octant, lookup)


MODE = register_skip(SkipMode("anisotropic", build, OctantMaps, OCTANT_MAPS, code_path="octant maps"))

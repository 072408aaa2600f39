"""``skip="block"``: block occupancy alone ("block ESS"); a ray crosses an empty block in one jump."""

# No ``from __future__ import annotations`` in a mode file: Warp reads the annotations.

import numpy as np
import warp as wp

from ..march.skipping import BlockMaps, jump_steps, no_context
from .registry import MapBuilder, SkipFuncs, SkipMode, register_skip


def _occupied(occ):
    return occ  # SkipMaps.update always builds the occupancy itself


#: The occupancy map: (bz, by, bx) uint8, 1 = occupied.
OCCUPANCY_MAP = MapBuilder("occupied", _occupied, lambda occ: np.asarray(occ, dtype=bool).astype(np.uint8))


def build(cfg) -> SkipFuncs:
    @wp.func
    def lookup(maps: BlockMaps, p: wp.vec3, dstep: wp.vec3, inv: wp.vec3, blk: wp.vec3i,
               ctx: int) -> int:
        if maps.map[blk[2], blk[1], blk[0]] != wp.uint8(0):
            return 0
        return jump_steps(p, inv, blk, 1, maps.block_size)

    return SkipFuncs(no_context, lookup)


MODE = register_skip(SkipMode("block", build, BlockMaps, OCCUPANCY_MAP, code_path="block occupancy"))

"""``skip="euclidean"``: the Euclidean distance to the nearest occupied block, rounded down; a
ray jumps as far as the ball of empty blocks around it reaches."""

# No ``from __future__ import annotations`` in a mode file: Warp reads the annotations.

import numpy as np
import warp as wp

from ..march.skipping import BlockMaps, distance_lookup, jump_steps, no_context
from ..skipmaps.distance import euclidean_distance_device
from .registry import MapBuilder, SkipFuncs, SkipMode, register_skip

#: sqrt(3): two points of unit cubes lie at most this far further apart than the cubes' corners.
SQRT3 = wp.constant(1.7320508)


def euclidean_reference(occupied) -> np.ndarray:
    """Brute force: floor of the smallest L2 distance in blocks, saturated at 255 (NumPy)."""
    occ = np.asarray(occupied, dtype=bool)
    best = np.full(occ.shape, np.iinfo(np.int64).max, np.int64)
    idx = np.indices(occ.shape).reshape(3, -1).T
    for c in np.argwhere(occ):
        best = np.minimum(best, ((idx - c) ** 2).sum(axis=1).reshape(occ.shape))
    r = np.floor(np.sqrt(best.astype(np.float64))).astype(np.int64)
    r = np.where((r + 1) ** 2 <= best, r + 1, np.where(r * r > best, r - 1, r))  # exact integer floor
    return np.minimum(r, 255).astype(np.uint8)


#: The Euclidean distance map, (bz, by, bx) uint8 blocks.
EUCLIDEAN_MAP = MapBuilder("euclidean", euclidean_distance_device, euclidean_reference)


@wp.func
def ball_jump(p: wp.vec3, dstep: wp.vec3, inv: wp.vec3, blk: wp.vec3i, d: int, bsize: int) -> int:
    # The map holds floor(Euclidean distance) in blocks from this block to the nearest
    # occupied one. A point of this block and a point of a block c are at most sqrt(3)
    # blocks further apart than |c - b|, so every point within (d - sqrt(3)) blocks of p
    # lies in an empty block: the ray may pass over samples that close.
    reach = (float(d) - SQRT3) * float(bsize)
    ball = int(0)
    length = wp.length(dstep)
    if reach > 0.0 and length > 0.0:
        ball = int(wp.floor(wp.min(reach / length, 1.0e9)))
    return wp.max(ball, jump_steps(p, inv, blk, 1, bsize))


def build(cfg) -> SkipFuncs:
    return SkipFuncs(no_context, distance_lookup(ball_jump))


MODE = register_skip(SkipMode("euclidean", build, BlockMaps, EUCLIDEAN_MAP, code_path="Euclidean lookups"))

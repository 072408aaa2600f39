"""Building blocks the skip modes (:mod:`warpvol.modes`) share: the one-value-per-block maps
struct and the lattice arithmetic of a jump (after Deakin & Knackstedt).

The skeleton (:mod:`warpvol.march.kernel`) looks a block up once: after an "occupied" answer it
samples on, without asking again, until the ray leaves that block (:func:`block_exit_steps`).
Every jump a mode allows only passes over samples in empty blocks, so skipping never changes
the image.
"""

# No ``from __future__ import annotations`` here: Warp reads the annotations of the functions.

import warp as wp


@wp.struct
class BlockMaps:
    """One uint8 value per block (bz, by, bx): occupancy, or a distance in blocks."""

    map: wp.array3d(dtype=wp.uint8)
    block_size: int
    nblocks: wp.vec3i  # (bx, by, bz)


@wp.func
def block_index(p: wp.vec3, block_size: int, nblocks: wp.vec3i) -> wp.vec3i:
    b = float(block_size)
    return wp.vec3i(
        wp.clamp(int(wp.floor(p[0] / b)), 0, nblocks[0] - 1),
        wp.clamp(int(wp.floor(p[1] / b)), 0, nblocks[1] - 1),
        wp.clamp(int(wp.floor(p[2] / b)), 0, nblocks[2] - 1),
    )


@wp.func
def _face_steps(p: float, d: float, blk: int, dist: int, bsize: int) -> float:
    """Steps along one axis until the ray leaves the cube of blocks of radius dist - 1."""
    if d > 0.0:
        return (float((blk + dist) * bsize) - p) / d
    if d < 0.0:
        return (float((blk - dist + 1) * bsize) - p) / d
    return 1.0e30


@wp.func
def cube_steps(p: wp.vec3, dstep: wp.vec3, blk: wp.vec3i, dist: int, bsize: int) -> int:
    """Whole lattice steps to the first sample outside the cube of blocks ``blk ± (dist - 1)``, >= 1."""
    t = wp.min(
        _face_steps(p[0], dstep[0], blk[0], dist, bsize),
        wp.min(_face_steps(p[1], dstep[1], blk[1], dist, bsize), _face_steps(p[2], dstep[2], blk[2], dist, bsize)),
    )
    # The margin keeps float32 rounding from jumping over a sample that is already outside.
    t = wp.min(t, 1.0e9)
    return wp.max(1, int(wp.ceil(t - 1.0e-3)))


@wp.func
def block_exit_steps(p: wp.vec3, dstep: wp.vec3, blk: wp.vec3i, bsize: int) -> int:
    """Steps until the ray leaves block ``blk`` (a run sampled without another lookup)."""
    return cube_steps(p, dstep, blk, 1, bsize)


@wp.func
def no_context(maps: BlockMaps, dstep: wp.vec3) -> int:
    """``SkipFuncs.setup`` of the modes that need no per-ray context."""
    return 0

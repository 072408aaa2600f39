"""Building blocks the skip modes (:mod:`warpvol.modes`) share: the one-value-per-block maps
struct and the lattice arithmetic of a jump (after Deakin & Knackstedt).

The skeleton (:mod:`warpvol.march.kernel`) looks a block up once: after an "occupied" answer it
samples on, without asking again, until the ray leaves that block (:func:`exit_steps`).
Every jump a mode allows only passes over samples in empty blocks, so skipping never changes
the image. Before the loop it clips the ray to the box of the occupied blocks
(:func:`occupied_range`): a sample outside that box lies in an empty block, so a ray that misses it
takes no step at all.

Per lookup a march (the skeleton, the DRR and the composite adjoint alike) needs the block of a
sample and the distance to a face: :func:`block_of` (a multiply by ``1/B`` and an exact integer
correction, no division) and :func:`jump_steps` (a multiply by the ray's reciprocal step,
:func:`reciprocal_step`, with a margin that keeps every jump conservative).
"""

# No ``from __future__ import annotations`` here: Warp reads the annotations of the functions.

import numpy as np
import warp as wp


@wp.struct
class BlockMaps:
    """One uint8 value per block (bz, by, bx): occupancy, or a distance in blocks."""

    map: wp.array3d(dtype=wp.uint8)
    block_size: int
    nblocks: wp.vec3i  # (bx, by, bz)
    inv_block: float  # 1 / block_size (float32)
    # The occupied blocks' bounding box in blocks: (x0, y0, z0, x1, y1, z1), inclusive; x1 < x0
    # when nothing is occupied (skipmaps.occupied_box).
    occ_box: wp.array(dtype=wp.int32)


def fill_block_fields(st, block_size: int, shape, occ_box) -> None:
    """Set the fields every maps struct shares (block edge, block counts, occupied box)."""
    st.block_size = int(block_size)
    bz, by, bx = shape
    st.nblocks = wp.vec3i(bx, by, bz)
    st.inv_block = float(np.float32(1.0) / np.float32(block_size))
    st.occ_box = occ_box


@wp.func
def _block_axis(p: float, inv: float, bsize: int, nb: int) -> int:
    # floor(p * (1/B)) is floor(p / B) but where p lies within rounding of a face; the integer
    # test against the face (b * B is exact in float32) puts it on the side the division would.
    b = int(wp.floor(p * inv))
    if float(b * bsize) > p:
        b = b - 1
    elif float((b + 1) * bsize) <= p:
        b = b + 1
    return wp.clamp(b, 0, nb - 1)


@wp.func
def block_of(p: wp.vec3, bsize: int, inv: float, nblocks: wp.vec3i) -> wp.vec3i:
    """The block of index position ``p``, clamped to the grid: ``floor(p / B)`` without a division."""
    return wp.vec3i(_block_axis(p[0], inv, bsize, nblocks[0]), _block_axis(p[1], inv, bsize, nblocks[1]),
                    _block_axis(p[2], inv, bsize, nblocks[2]))


#: Below this a step component counts as 0 (its reciprocal would overflow float32).
TINY_STEP = wp.constant(1.0e-30)


@wp.func
def _reciprocal(d: float) -> float:
    if wp.abs(d) < TINY_STEP:
        return 0.0
    return 1.0 / d


@wp.func
def reciprocal_step(dstep: wp.vec3) -> wp.vec3:
    """1 / dstep per axis, 0 on an axis the ray does not move along: once per ray."""
    return wp.vec3(_reciprocal(dstep[0]), _reciprocal(dstep[1]), _reciprocal(dstep[2]))


@wp.func
def _face_steps_inv(p: float, inv: float, blk: int, dist: int, bsize: int) -> float:
    if inv > 0.0:
        return (float((blk + dist) * bsize) - p) * inv
    if inv < 0.0:
        return (float((blk - dist + 1) * bsize) - p) * inv
    return 1.0e30


@wp.func
def jump_steps(p: wp.vec3, inv: wp.vec3, blk: wp.vec3i, dist: int, bsize: int) -> int:
    """Whole lattice steps to the first sample outside the cube of blocks ``blk ± (dist - 1)``, >= 1.

    With the ray's reciprocal step (:func:`reciprocal_step`) instead of three divisions. The two
    roundings of a product are at most 2.4e-7 of ``t``; the margin covers them
    on top of the 1e-3 that keeps float32 positions from jumping over a sample already outside.
    """
    t = wp.min(
        _face_steps_inv(p[0], inv[0], blk[0], dist, bsize),
        wp.min(_face_steps_inv(p[1], inv[1], blk[1], dist, bsize), _face_steps_inv(p[2], inv[2], blk[2], dist, bsize)),
    )
    t = wp.min(t, 1.0e9)
    return wp.max(1, int(wp.ceil(t - (1.0e-3 + 2.5e-7 * wp.abs(t)))))


@wp.func
def exit_steps(p: wp.vec3, inv: wp.vec3, blk: wp.vec3i, bsize: int) -> int:
    """Steps until the ray leaves block ``blk`` (a run sampled without another lookup)."""
    return jump_steps(p, inv, blk, 1, bsize)


@wp.func
def _axis_range(p0: float, d: float, inv: float, lo: float, hi: float, r: wp.vec2) -> wp.vec2:
    # Lattice indices i (as floats) with lo <= p0 + d i < hi, widened by a step each way.
    if inv == 0.0:  # (near) parallel: p stays within rounding of p0
        if p0 < lo - 1.0e-3 or p0 > hi + 1.0e-3:
            return wp.vec2(1.0, 0.0)
        return r
    ta = (lo - p0) * inv
    tb = (hi - p0) * inv
    if ta > tb:
        tmp = ta
        ta = tb
        tb = tmp
    return wp.vec2(wp.max(r[0], wp.floor(ta) - 1.0), wp.min(r[1], wp.ceil(tb) + 1.0))


@wp.func
def occupied_range(p0: wp.vec3, dstep: wp.vec3, inv: wp.vec3, n: int, box: wp.array(dtype=wp.int32),
                   bsize: int, nblocks: wp.vec3i) -> wp.vec2i:
    """The lattice indices [i0, i1) of a ray that may lie in the occupied blocks' box, within [0, n).

    Every sample outside the range is in an empty block (the bounds are widened by a step, and
    a box face on the grid's edge is open), so the march may start and end there and take the
    same samples: the image is unchanged; i1 <= i0 when the ray misses every occupied block.
    """
    r = wp.vec2(-1.0, float(n) + 1.0)
    for a in range(3):
        b0 = box[a]
        b1 = box[3 + a]
        if b1 < b0:
            return wp.vec2i(0, 0)
        lo = float(b0 * bsize)
        hi = float((b1 + 1) * bsize)
        if b0 == 0:
            lo = -1.0e30
        if b1 >= nblocks[a] - 1:
            hi = 1.0e30
        r = _axis_range(p0[a], dstep[a], inv[a], lo, hi, r)
    if r[0] > r[1]:
        return wp.vec2i(0, 0)
    i0 = wp.max(int(wp.clamp(r[0], -1.0, float(n) + 1.0)), 0)
    i1 = wp.min(int(wp.clamp(r[1], -1.0, float(n) + 1.0)), n)
    return wp.vec2i(i0, i1)


@wp.func
def no_context(maps: BlockMaps, dstep: wp.vec3) -> int:
    """``SkipFuncs.setup`` of the modes that need no per-ray context."""
    return 0


@wp.func
def cube_jump(p: wp.vec3, dstep: wp.vec3, inv: wp.vec3, blk: wp.vec3i, dist: int, bsize: int) -> int:
    """A Chebyshev distance ``dist`` (>= 1): jump to where the ray leaves the cube of empty blocks
    ``blk ± (dist - 1)`` (:func:`jump_steps`)."""
    return jump_steps(p, inv, blk, dist, bsize)


def distance_lookup(jump=cube_jump):
    """``SkipFuncs.lookup`` of a mode over one :class:`BlockMaps` distance map (0: occupied): no
    jump in an occupied block, else ``jump(p, dstep, inv, blk, dist, block_size)`` lattice steps
    (:func:`cube_jump` for a Chebyshev distance)."""
    @wp.func
    def lookup(maps: BlockMaps, p: wp.vec3, dstep: wp.vec3, inv: wp.vec3, blk: wp.vec3i, ctx: int) -> int:
        d = int(maps.map[blk[2], blk[1], blk[0]])
        if d == 0:
            return 0
        return wp.static(jump)(p, dstep, inv, blk, d, maps.block_size)

    return lookup

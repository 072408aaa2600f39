"""The skip modes: how a ray jumps over empty space (after Deakin & Knackstedt).

Each mode is one :class:`~warpvol.march.registry.SkipMode`: the ``wp.struct`` type of its maps
(a typed kernel argument: no dummy arrays, no argument that means one thing in one mode and
another in the next) and ``build(cfg)``, which returns a :class:`SkipFuncs`:

* ``setup(maps, dstep) -> int``: per-ray context (the octant for the anisotropic maps);
* ``lookup(maps, p, dstep, blk, ctx) -> int``: how many whole lattice steps from ``p`` (in block
  ``blk``) are certainly empty, at least 1; 0 when the block is occupied.

The skeleton looks a block up once: after an "occupied" answer it samples on, without asking
again, until the ray leaves that block (:func:`block_exit_steps`). Every jump only passes over
samples in empty blocks, so skipping never changes the image.
"""

# No ``from __future__ import annotations`` here: Warp reads the per-config argument types
# (``VolT``, ``MapsT``) of the closures below from their evaluated annotations.


from dataclasses import dataclass

import warp as wp

from .registry import SkipMode, register_skip

#: sqrt(3): two points of unit cubes lie at most this far further apart than the cubes' corners.
_SQRT3 = wp.constant(1.7320508)


@dataclass(frozen=True)
class SkipFuncs:
    setup: object
    lookup: object


@wp.struct
class NoMaps:
    """``skip="none"``: nothing to look up."""

    unused: int


@wp.struct
class BlockMaps:
    """One uint8 value per block (bz, by, bx): occupancy, Chebyshev or Euclidean distance."""

    map: wp.array3d(dtype=wp.uint8)
    block_size: int
    nblocks: wp.vec3i  # (bx, by, bz)


@wp.struct
class OctantMaps:
    """Eight one-sided Chebyshev maps (8, bz, by, bx), one per ray-direction octant."""

    map: wp.array4d(dtype=wp.uint8)
    block_size: int
    nblocks: wp.vec3i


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
def _no_context(maps: BlockMaps, dstep: wp.vec3) -> int:
    return 0


def _block(cfg) -> SkipFuncs:
    @wp.func
    def lookup(maps: BlockMaps, p: wp.vec3, dstep: wp.vec3, blk: wp.vec3i, ctx: int) -> int:
        if maps.map[blk[2], blk[1], blk[0]] != wp.uint8(0):
            return 0  # the map holds occupancy
        return cube_steps(p, dstep, blk, 1, maps.block_size)

    return SkipFuncs(_no_context, lookup)


def _chebyshev(cfg) -> SkipFuncs:
    @wp.func
    def lookup(maps: BlockMaps, p: wp.vec3, dstep: wp.vec3, blk: wp.vec3i, ctx: int) -> int:
        d = int(maps.map[blk[2], blk[1], blk[0]])
        if d == 0:
            return 0
        return cube_steps(p, dstep, blk, d, maps.block_size)

    return SkipFuncs(_no_context, lookup)


def _euclidean(cfg) -> SkipFuncs:
    @wp.func
    def lookup(maps: BlockMaps, p: wp.vec3, dstep: wp.vec3, blk: wp.vec3i, ctx: int) -> int:
        d = int(maps.map[blk[2], blk[1], blk[0]])
        if d == 0:
            return 0
        # The map holds floor(Euclidean distance) in blocks from this block to the nearest
        # occupied one. A point of this block and a point of a block c are at most sqrt(3)
        # blocks further apart than |c - b|, so every point within (d - sqrt(3)) blocks of p
        # lies in an empty block: the ray may pass over samples that close.
        reach = (float(d) - _SQRT3) * float(maps.block_size)
        ball = int(0)
        length = wp.length(dstep)
        if reach > 0.0 and length > 0.0:
            ball = int(wp.floor(wp.min(reach / length, 1.0e9)))
        return wp.max(ball, cube_steps(p, dstep, blk, 1, maps.block_size))

    return SkipFuncs(_no_context, lookup)


@wp.func
def _octant(maps: OctantMaps, dstep: wp.vec3) -> int:
    o = int(0)
    if dstep[0] < 0.0:
        o = o + 1
    if dstep[1] < 0.0:
        o = o + 2
    if dstep[2] < 0.0:
        o = o + 4
    return o


def _anisotropic(cfg) -> SkipFuncs:
    @wp.func
    def lookup(maps: OctantMaps, p: wp.vec3, dstep: wp.vec3, blk: wp.vec3i, ctx: int) -> int:
        d = int(maps.map[ctx, blk[2], blk[1], blk[0]])
        if d == 0:
            return 0
        return cube_steps(p, dstep, blk, d, maps.block_size)

    return SkipFuncs(_octant, lookup)


register_skip(SkipMode("none", None, NoMaps))
register_skip(SkipMode("block", _block, BlockMaps, frozenset({"occupied"})))
register_skip(SkipMode("chebyshev", _chebyshev, BlockMaps, frozenset({"distance"})))
register_skip(SkipMode("anisotropic", _anisotropic, OctantMaps, frozenset({"aniso"})))
register_skip(SkipMode("euclidean", _euclidean, BlockMaps, frozenset({"euclidean"})))

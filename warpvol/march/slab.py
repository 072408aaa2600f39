"""Slab renders for sort-last compositing (:mod:`warpvol.distributed`): one part of the volume.

A slab render marches the *same* rays as a render of the whole volume (same eye, same global
sample lattice ``t_k = (k + jitter) * step``, same float32 positions ``p0 + dstep * i``) but keeps
only the samples whose lattice index falls inside the slab's *owned* box, and reads the voxels
from the slab's sub-array (the owned bricks plus an apron) at their global indices. Sample
values, gradients and colours are therefore bit-identical to the whole-volume render; only the
"over" of the partial images afterwards rounds differently.

Ownership is decided per lattice index in float64, half-open at the slab's interior faces: the
sample on a split plane goes to the slab the ray enters there. Every plane's crossing index is
computed by the same expression in every slab, so the slabs of a k-d split partition each ray's
samples exactly (each belongs to one slab; none is lost). Faces that are the volume's own are
given as +-1e300 (no clip: the whole-volume clip of :func:`~warpvol.march.rays.ray_setup` applies).

Compiled in only for ``RenderConfig(slab=True)``; every other kernel contains none of this.
"""

from __future__ import annotations

import warp as wp

from .interval import clip_interval_half_open
from .params import RayParams
from .rays import ray_world
from .sampling import lerp_, trilinear_cell

#: An owned-box face that is the volume's own boundary: no slab clip on that side.
OPEN_FACE = 1.0e300


@wp.struct
class SlabVolume:
    """The volume argument of a slab kernel: a sub-array of the volume and where it lies."""

    data: wp.array3d(dtype=wp.float32)  # (z, y, x): owned bricks plus apron, float32 data units
    offset: wp.vec3i  # global (x, y, z) voxel index of data[0, 0, 0]
    dims: wp.vec3i  # the whole volume's (nx, ny, nz)
    own_lo: wp.vec3d  # owned box, continuous global index space; -OPEN_FACE: the volume's face
    own_hi: wp.vec3d  # +OPEN_FACE: the volume's face


@wp.func
def _read(vol: SlabVolume, x: int, y: int, z: int) -> float:
    # Clamped to the sub-array only for memory safety: the apron makes every read of a sample
    # the slab owns land inside it (tests compare against the whole-volume render).
    lx = wp.clamp(x - vol.offset[0], 0, vol.data.shape[2] - 1)
    ly = wp.clamp(y - vol.offset[1], 0, vol.data.shape[1] - 1)
    lz = wp.clamp(z - vol.offset[2], 0, vol.data.shape[0] - 1)
    return vol.data[lz, ly, lx]


@wp.func
def slab_trilinear(vol: SlabVolume, p: wp.vec3) -> float:
    """:func:`~warpvol.march.sampling.trilinear` of the whole volume at global index position p,
    with the same float32 arithmetic (clamp, cell, weights), reading from the slab's sub-array."""
    ix, iy, iz, jx, jy, jz, fx, fy, fz = trilinear_cell(vol.dims[2], vol.dims[1], vol.dims[0], p)
    c00 = lerp_(_read(vol, ix, iy, iz), _read(vol, jx, iy, iz), fx)
    c10 = lerp_(_read(vol, ix, jy, iz), _read(vol, jx, jy, iz), fx)
    c01 = lerp_(_read(vol, ix, iy, jz), _read(vol, jx, iy, jz), fx)
    c11 = lerp_(_read(vol, ix, jy, jz), _read(vol, jx, jy, jz), fx)
    return lerp_(lerp_(c00, c10, fy), lerp_(c01, c11, fy), fz)


@wp.func
def owned_interval(r: int, c: int, rp: RayParams, vol: SlabVolume) -> wp.vec2d:
    """The ray parameters [t0, t1) of pixel (r, c)'s ray inside the slab's owned box: neighbouring
    slabs meet at the same float64 value, so their intervals partition the ray."""
    o, d, t_whole = ray_world(r, c, rp)  # the ray ray_setup makes: the same origin and direction
    oi = rp.w2i * (o - rp.origin)
    di = rp.w2i * d
    big = wp.float64(1.0e308)
    t = wp.vec2d(-big, big)
    t = clip_interval_half_open(oi[0], di[0], vol.own_lo[0], vol.own_hi[0], t)
    t = clip_interval_half_open(oi[1], di[1], vol.own_lo[1], vol.own_hi[1], t)
    return clip_interval_half_open(oi[2], di[2], vol.own_lo[2], vol.own_hi[2], t)


@wp.func
def slab_owns(r: int, c: int, rp: RayParams, vol: SlabVolume, t_end: wp.float64) -> bool:
    """Whether the point at ``t_end`` on pixel (r, c)'s ray (where a mesh ends it) is the slab's:
    exactly one slab draws the mesh's colour under its partial image."""
    t = owned_interval(r, c, rp, vol)
    return t[0] <= t_end and t_end < t[1]


@wp.func
def slab_range(r: int, c: int, rp: RayParams, vol: SlabVolume, jitter: wp.float64, n: int,
               t_first: wp.float64):
    """(first, end) lattice steps of pixel (r, c)'s ray that the slab owns, counted from the
    whole-volume ray's first sample (``t_first``, ``n`` samples from ``ray_setup``)."""
    t = owned_interval(r, c, rp, vol)
    if n <= 0 or t[0] > t[1]:
        return int(0), int(0)
    # The whole-volume ray's first lattice index, recovered from its first sample's t.
    k0 = wp.floor(t_first / rp.step - jitter + wp.float64(0.5))
    lo = wp.max(wp.ceil(t[0] / rp.step - jitter) - k0, wp.float64(0.0))
    hi = wp.min(wp.ceil(t[1] / rp.step - jitter) - k0, wp.float64(n))
    if hi <= lo:
        return int(0), int(0)
    return int(lo), int(hi)

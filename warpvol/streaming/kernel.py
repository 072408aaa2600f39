"""The streamed march kernel: the skeleton of :mod:`warpvol.march.kernel` sampling a brick pool.

The volume argument is a :func:`stream_struct` (one ``wp.struct`` type per pool dtype): the
pool, the page tables of every level and what the level of detail needs. Its ``value`` and
``gradient`` functions take the place of the in-core interpolation's, so every registered blend
mode builds against it unchanged (``Parts`` with ``VolT`` = the struct).

Exactness: at level 0 the sampler repeats :func:`warpvol.march.sampling.trilinear`'s arithmetic
on the level's global index (clamp, floor, fraction) and only then moves to the brick's slot, so
a sample reads the same voxels with the same weights as the in-core exact path; the apron of
:data:`APRON` voxels holds every voxel the sample and its central-difference gradient read.

Page-table entries: a slot ``>= 0`` (resident), :data:`NOT_RESIDENT` (the ray flags a request
and samples the nearest resident coarser level), :data:`EMPTY` (the brick cannot change the
pixel under the transfer function: the brick's representative value, inside its range, stands
in for every sample; never loaded).

The kernel is the in-core skeleton (:func:`warpvol.march.kernel.march_kernel`) with a ``Parts``
whose ``sampler`` walks the pool a brick run at a time (:func:`stream_sampler`); a non-streamed
scene has no sampler, so its kernel has none of this code. Clip planes and the crop box come with
the skeleton's ray set-up (:func:`warpvol.march.clip.clipped_setup`: the ray's interval is cut
before the march, the lattice unchanged), so a clipped streamed frame samples the in-core clipped
frame's positions. What the streamed path takes is its support table, :data:`STREAMED` (meshes,
label maps, channels and slab parts refused; camera batches and texture sampling taken another way).
"""

# No ``from __future__ import annotations``: Warp reads the closures' annotations.

from dataclasses import dataclass

import warp as wp

from ..march.kernel import Parts, march_kernel
from ..march.params import PropertyParams
from ..march.sampling import central_difference, index_to_world_gradient, lerp_, trilinear_cell
from ..support import FEATURES, SUPPORTED, Instead, PathSupport, Refused
from .lod import HYSTERESIS

#: What the streamed march takes (warpvol/support.py). Adding a scene feature to the streamed
#: path is its entry here plus its kernel code.
STREAMED = PathSupport("the streamed march", "streamed volumes", {
    **dict.fromkeys(FEATURES, SUPPORTED),
    # the label map and channels ride in an in-core volume argument (warpvol/march/layers.py)
    "labels": Refused("render the label map with an in-core volume"),
    "channels": Refused("render the channels with an in-core volume"),
    "slab": Refused("sort-last slabs march in-core parts (warpvol.distributed)"),
    # no texture pool yet: never worse than the texture path, which filters with 8-bit weights on CUDA
    "texture": Instead("the pool is sampled by exact trilinear interpolation"),
    "batched": Instead("each camera is rendered to convergence, one launch per camera"),
})

#: Voxels around each brick in its slot: trilinear reads floor(p) + 1 and a gradient reads p ± 1.
APRON = 2
NOT_RESIDENT = -1
EMPTY = -2
#: Most levels a stream may have (the kernel loops over them).
MAX_LEVELS = 16
HYST = wp.constant(float(HYSTERESIS))

_STRUCTS = {}


def stream_struct(wdtype):
    """The kernel's volume argument for a pool of Warp scalar type ``wdtype`` (made once per type)."""
    if wdtype in _STRUCTS:
        return _STRUCTS[wdtype]

    @wp.struct
    class StreamVol:
        pool: wp.array4d(dtype=wdtype)  # (slot, z, y, x): brick + apron, native dtype
        table: wp.array(dtype=wp.int32)  # every level's page table, flattened (z, y, x) per level
        rep: wp.array(dtype=wp.float32)  # per brick: a value inside its range (used where EMPTY)
        requests: wp.array(dtype=wp.int32)  # per brick: 1 when a ray wanted it and it was not resident
        used: wp.array(dtype=wp.int32)  # per slot: the frame number of its last use
        frame: int
        nlevels: int
        lv_offset: wp.array(dtype=wp.int32)  # first table entry of each level
        lv_grid: wp.array(dtype=wp.vec3i)  # bricks (x, y, z)
        lv_chunk: wp.array(dtype=wp.vec3i)  # brick shape (x, y, z), voxels
        lv_dims: wp.array(dtype=wp.vec3i)  # level shape (x, y, z), voxels
        lv_mul: wp.array(dtype=wp.vec3)  # level-0 index → level index: q = mul * p + add
        lv_add: wp.array(dtype=wp.vec3)
        lv_voxel: wp.array(dtype=wp.float32)  # finest spacing of the level, mm
        lod: float  # the level-of-detail factor; 0: level 0 always
        bias: int  # levels coarser than wanted that every sample starts from (a pool smaller than the view needs)
        eye: wp.vec3  # the eye in level-0 index space (perspective)
        i2w: wp.mat33  # level-0 index → world, linear part
        footprint: float  # parallel: pixel size (mm); perspective: mm per mm of distance
        parallel: int
        coarse: wp.array2d(dtype=wp.int32)  # (H, W) out: samples per ray taken from a coarser level than wanted

    _STRUCTS[wdtype] = StreamVol
    return StreamVol


def stream_funcs(SV):
    """``(lookup, value, gradient)`` ``wp.func``\\ s over the stream struct type ``SV``. ``value`` and
    ``gradient`` (what blend modes call) flag requests but do not mark slots used: the skeleton
    marks the slot of each brick its main samples enter."""

    @wp.func
    def wanted_lim(sv: SV, p: wp.vec3) -> float:
        # lod_factor times the pixel footprint at p (mm); 0 at lod_factor 0 (level 0 always)
        if sv.lod <= 0.0:
            return 0.0
        fp = sv.footprint
        if sv.parallel == 0:
            fp = wp.length(sv.i2w * (p - sv.eye)) * sv.footprint
        return fp * sv.lod

    @wp.func
    def level_of(sv: SV, lim: float) -> int:
        k = int(0)
        for lvl in range(1, sv.nlevels):
            if sv.lv_voxel[lvl] <= lim:
                k = lvl
        return k

    @wp.func
    def wanted_level(sv: SV, p: wp.vec3) -> int:
        return level_of(sv, wanted_lim(sv, p))

    @wp.func
    def tolerated(sv: SV, start: int, lvl: int, lim: float) -> int:
        """1 when level ``lvl`` (one finer or one coarser than ``start``) is within the hysteresis
        band of the footprint ``lim`` (lod.HYSTERESIS): the sample would want it after a small move."""
        if lvl == start - 1:
            return int(lim < sv.lv_voxel[start] * HYST)
        if lvl == start + 1 and lvl < sv.nlevels:
            return int(lim * HYST >= sv.lv_voxel[lvl])
        return int(lvl == start)

    @wp.func
    def floor_index(x: float, n: int) -> int:
        # trilinear's cell: floor of the clamped position, at most n - 2
        return wp.min(int(wp.floor(wp.clamp(x, 0.0, float(n - 1)))), wp.max(n - 2, 0))

    @wp.func
    def entry_of(sv: SV, lvl: int, q: wp.vec3):
        """(table index, brick start voxel (x, y, z)) of the brick holding level position q."""
        dims = sv.lv_dims[lvl]
        ch = sv.lv_chunk[lvl]
        g = sv.lv_grid[lvl]
        bx = wp.min(floor_index(q[0], dims[0]) // ch[0], g[0] - 1)
        by = wp.min(floor_index(q[1], dims[1]) // ch[1], g[1] - 1)
        bz = wp.min(floor_index(q[2], dims[2]) // ch[2], g[2] - 1)
        idx = sv.lv_offset[lvl] + (bz * g[1] + by) * g[0] + bx
        return idx, wp.vec3i(bx * ch[0] - APRON, by * ch[1] - APRON, bz * ch[2] - APRON)

    @wp.func
    def slot_trilinear(sv: SV, lvl: int, slot: int, o: wp.vec3i, q: wp.vec3) -> float:
        # The arithmetic of march.sampling.trilinear on the level's global index, then the slot.
        dims = sv.lv_dims[lvl]
        ix, iy, iz, jx, jy, jz, fx, fy, fz = trilinear_cell(dims[2], dims[1], dims[0], q)
        jx = jx - o[0]
        jy = jy - o[1]
        jz = jz - o[2]
        ix = ix - o[0]
        iy = iy - o[1]
        iz = iz - o[2]
        c00 = lerp_(float(sv.pool[slot, iz, iy, ix]), float(sv.pool[slot, iz, iy, jx]), fx)
        c10 = lerp_(float(sv.pool[slot, iz, jy, ix]), float(sv.pool[slot, iz, jy, jx]), fx)
        c01 = lerp_(float(sv.pool[slot, jz, iy, ix]), float(sv.pool[slot, jz, iy, jx]), fx)
        c11 = lerp_(float(sv.pool[slot, jz, jy, ix]), float(sv.pool[slot, jz, jy, jx]), fx)
        return lerp_(lerp_(c00, c10, fy), lerp_(c01, c11, fy), fz)

    @wp.func
    def table_at(sv: SV, lvl: int, p: wp.vec3):
        q = wp.cw_mul(sv.lv_mul[lvl], p) + sv.lv_add[lvl]
        idx, o = entry_of(sv, lvl, q)
        return idx, sv.table[idx], o

    @wp.func
    def resolve(sv: SV, p: wp.vec3, flag: int):
        """(wanted level, level counted as wanted, level used, table index, slot or EMPTY or
        NOT_RESIDENT, brick start, how) of the data p uses: the wanted level's brick (how 0); else
        one level finer or coarser that is resident and inside the hysteresis band (how 1: no
        request, not counted coarse); else the wanted brick is requested (``flag``) and its nearest
        resident (or empty) ancestor used (how 2)."""
        lim = wanted_lim(sv, p)
        k = level_of(sv, lim)
        start = wp.min(k + sv.bias, sv.nlevels - 1)
        idx, e, o = table_at(sv, start, p)
        if e != NOT_RESIDENT:
            return k, k, start, idx, e, o, 0
        if start > 0 and tolerated(sv, start, start - 1, lim) != 0:
            fidx, fe, fo = table_at(sv, start - 1, p)
            if fe != NOT_RESIDENT:
                return k, k, start - 1, fidx, fe, fo, 1
        if start + 1 < sv.nlevels and tolerated(sv, start, start + 1, lim) != 0:
            cidx, ce, co = table_at(sv, start + 1, p)
            if ce != NOT_RESIDENT:
                return k, k + 1, start + 1, cidx, ce, co, 1
        if flag != 0:
            sv.requests[idx] = 1
        lvl = start + 1
        while lvl < sv.nlevels:
            aidx, ae, ao = table_at(sv, lvl, p)
            if ae != NOT_RESIDENT:
                return k, k, lvl, aidx, ae, ao, 2
            lvl += 1
        return k, k, sv.nlevels, -1, NOT_RESIDENT, wp.vec3i(0), 2

    @wp.func
    def lookup(sv: SV, p: wp.vec3):
        """(value at level-0 index p, 1 when it came from a coarser level than wanted, its slot or -1)."""
        k, ck, lvl, idx, e, o, how = resolve(sv, p, 1)
        coarse = int(lvl > ck)
        if e >= 0:
            q = wp.cw_mul(sv.lv_mul[lvl], p) + sv.lv_add[lvl]
            return slot_trilinear(sv, lvl, e, o, q), coarse, e
        if idx >= 0:
            return sv.rep[idx], coarse, -1
        return 0.0, 1, -1  # nothing resident at any level (the coarsest is kept resident: not reached)

    @wp.func
    def value(vol: SV, p: wp.vec3, pp: PropertyParams) -> float:
        v, coarse, slot = lookup(vol, p)
        return v

    @wp.func
    def gradient(vol: SV, p: wp.vec3, pp: PropertyParams) -> wp.vec3:
        # Central differences one voxel of the level apart, all from the slot of p's brick.
        k, ck, lvl, idx, e, o, how = resolve(vol, p, 0)
        if e < 0:
            return wp.vec3(0.0)
        q = wp.cw_mul(vol.lv_mul[lvl], p) + vol.lv_add[lvl]
        ex = wp.vec3(1.0, 0.0, 0.0)
        ey = wp.vec3(0.0, 1.0, 0.0)
        ez = wp.vec3(0.0, 0.0, 1.0)
        gi = wp.vec3(
            central_difference(slot_trilinear(vol, lvl, e, o, q + ex), slot_trilinear(vol, lvl, e, o, q - ex)),
            central_difference(slot_trilinear(vol, lvl, e, o, q + ey), slot_trilinear(vol, lvl, e, o, q - ey)),
            central_difference(slot_trilinear(vol, lvl, e, o, q + ez), slot_trilinear(vol, lvl, e, o, q - ez)),
        )
        if lvl > 0:  # per level voxel → per level-0 voxel
            gi = wp.cw_mul(gi, vol.lv_mul[lvl])
        return index_to_world_gradient(gi, pp)

    @wp.func
    def box_steps(sv: SV, lvl: int, o: wp.vec3i, p: wp.vec3, dstep: wp.vec3) -> int:
        """Lattice steps from p (>= 1) that stay inside the core of the level-``lvl`` brick starting
        at ``o`` (give or take float rounding, which the slot's 2-voxel apron absorbs)."""
        ch = sv.lv_chunk[lvl]
        q = wp.cw_mul(sv.lv_mul[lvl], p) + sv.lv_add[lvl]
        dq = wp.cw_mul(sv.lv_mul[lvl], dstep)
        t = float(1.0e9)
        for a in range(3):
            lo = float(o[a] + APRON)
            hi = float(o[a] + APRON + ch[a])
            if dq[a] > 0.0:
                t = wp.min(t, (hi - q[a]) / dq[a])
            elif dq[a] < 0.0:
                t = wp.min(t, (lo - q[a]) / dq[a])
            if q[a] < lo or q[a] > hi:
                t = 0.0  # at the volume's edge, outside the core: one sample at a time
        return wp.max(1, int(wp.floor(wp.max(t, 0.0))) + 1)

    @wp.func
    def resolve_run(sv: SV, p: wp.vec3, dstep: wp.vec3):
        """``resolve`` for the skeleton, plus how many lattice steps from p keep to the same data:
        inside the brick it resolved to and inside the wanted brick (so every wanted brick a ray
        crosses is requested), never past a change of the wanted level (the next sample then
        resolves anew)."""
        k, ck, lvl, idx, e, o, how = resolve(sv, p, 1)
        steps = int(1)
        if idx >= 0:
            steps = box_steps(sv, lvl, o, p, dstep)
            start = wp.min(k + sv.bias, sv.nlevels - 1)
            if lvl != start:
                q = wp.cw_mul(sv.lv_mul[start], p) + sv.lv_add[start]
                widx, wo = entry_of(sv, start, q)
                steps = wp.min(steps, box_steps(sv, start, wo, p, dstep))
            if sv.lod > 0.0:
                # the wanted level (and the hysteresis band) change only at distance thresholds:
                # check the run's last sample
                last = p + dstep * float(steps - 1)
                while steps > 1 and (wanted_level(sv, last) != k or
                                     (how == 1 and tolerated(sv, start, lvl, wanted_lim(sv, last)) == 0)):
                    steps = wp.max(1, steps // 2)
                    last = p + dstep * float(steps - 1)
        return k, ck, lvl, idx, e, o, steps

    return lookup, value, gradient, resolve_run, slot_trilinear


@wp.struct
class RunState:
    """A ray's current run of samples inside one brick (what the streamed sampler carries)."""

    last_slot: int  # the slot last marked used (one write per brick a ray enters)
    run_end: int  # lattice index where the run ends
    rlvl: int
    ridx: int
    re: int
    ro: wp.vec3i
    run_coarse: int
    n_coarse: int
    v: float  # the value at the last sample


@dataclass(frozen=True)
class Sampler:
    """The skeleton's ``Parts.sampler`` hook (:class:`warpvol.march.kernel.Parts`)."""

    init: object
    sample: object
    finish: object


def stream_sampler(SV, resolve_run, slot_trilinear):
    """The pool sampler over ``SV``: resolves the brick once per run of samples inside it."""

    @wp.func
    def init() -> RunState:
        s = RunState()
        s.last_slot = -1
        s.run_end = 0
        s.rlvl = 0
        s.ridx = -1
        s.re = -1
        s.ro = wp.vec3i(0)
        s.run_coarse = 0
        s.n_coarse = 0
        s.v = 0.0
        return s

    @wp.func
    def sample(s: RunState, vol: SV, p: wp.vec3, i: int, dstep: wp.vec3) -> RunState:
        if i >= s.run_end:
            rk, rck, rlvl, ridx, re, ro, rsteps = resolve_run(vol, p, dstep)
            s.run_end = i + rsteps
            s.rlvl = rlvl
            s.ridx = ridx
            s.re = re
            s.ro = ro
            s.run_coarse = int(rlvl > rck)
            if re >= 0 and re != s.last_slot:  # one write per brick a ray enters (LRU)
                vol.used[re] = vol.frame
                s.last_slot = re
        v = float(0.0)
        if s.re >= 0:
            v = slot_trilinear(vol, s.rlvl, s.re, s.ro, wp.cw_mul(vol.lv_mul[s.rlvl], p) + vol.lv_add[s.rlvl])
        elif s.ridx >= 0:
            v = vol.rep[s.ridx]
        s.n_coarse += s.run_coarse
        s.v = v
        return s

    @wp.func
    def finish(s: RunState, vol: SV, r: int, c: int):
        vol.coarse[r, c] = s.n_coarse

    return Sampler(init, sample, finish)


@dataclass(frozen=True)
class _Key:
    cfg: object
    wdtype: object


_KERNELS = {}


def get_stream_kernel(cfg, wdtype):
    """The streamed march kernel for a :class:`~warpvol.RenderConfig` and pool type (cached)."""
    key = _Key(cfg, wdtype)
    if key not in _KERNELS:
        _KERNELS[key] = _make_kernel(cfg, wdtype)
    return _KERNELS[key]


def _make_kernel(cfg, wdtype):
    STREAMED.check_kernel(cfg)
    SV = stream_struct(wdtype)
    lookup, value, gradient, resolve_run, slot_trilinear = stream_funcs(SV)
    return march_kernel(cfg, Parts(cfg, SV, value, gradient, sampler=stream_sampler(SV, resolve_run, slot_trilinear)))

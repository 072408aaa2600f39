"""The march kernel skeleton: one Warp kernel per :class:`~warpvol.march.config.RenderConfig`.

The skeleton sets up the ray, walks the sample lattice and writes the pixel; what a sample does
comes from the blend mode's functions, how empty space is jumped from the skip mode's (both
from the registry, :mod:`warpvol.modes`). Everything a configuration does not use is left out through
``wp.static``. Kernels are cached by configuration: asking twice builds nothing.
"""

# No ``from __future__ import annotations`` here: Warp reads the per-config argument types
# (``VolT``, ``MapsT``) of the closures below from their evaluated annotations.


import os
from dataclasses import dataclass

import warp as wp

from ..frame import pixel_type
from ..modes.registry import SKIP_MODES
from .config import RenderConfig
from .detector import DetectorParams, detector_setup
from .params import PropertyParams, RayParams
from .rays import ray_setup
from .sampling import central_difference, corrected_alpha, index_to_world_gradient, lut_rgba, texture_value, trilinear
from .skipping import block_of, exit_steps, occupied_range, reciprocal_step
from .slab import SlabVolume, slab_owns, slab_range, slab_trilinear


@dataclass(frozen=True)
class Parts:
    """What a blend mode's ``build`` gets: the config, the volume type and its sampling funcs.

    ``classify(v, p, vol, pp, lut) -> vec4`` is a sample's colour and step-corrected opacity
    (straight RGB): the table's for a plain scene, with the label map and channels folded in for
    a layered one (:mod:`warpvol.march.layers`, which also sets ``channel_values`` and ``fold``).

    ``sampler`` (None: the loop calls ``value``) is a kernel built elsewhere's per-ray sampler, for
    state carried from sample to sample (the streamed kernel's brick runs, warpvol/streaming):
    ``init() -> S``, ``sample(S, vol, p, i, dstep) -> S`` (``S.v``: the value at lattice index ``i``)
    and ``finish(S, vol, r, c)`` after the loop.
    """

    cfg: RenderConfig
    VolT: object
    value: object
    gradient: object
    classify: object = None
    channel_values: object = None
    fold: object = None
    sampler: object = None

    def __post_init__(self):
        if self.classify is None:  # the table's (a kernel built elsewhere, e.g. the streamed one, needs no layers)
            object.__setattr__(self, "classify", plain_classify(self.VolT))


@wp.func
def table_classify(v: float, p: wp.vec3, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
    rgba = lut_rgba(lut, v, pp.lut_lo, pp.lut_scale)
    return wp.vec4(rgba[0], rgba[1], rgba[2], corrected_alpha(rgba[3], pp.opacity_exponent))


def plain_classify(VolT):
    """``classify`` of a scene without layers: the transfer function's colour and corrected opacity."""

    @wp.func
    def classify(v: float, p: wp.vec3, vol: VolT, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        return table_classify(v, p, pp, lut)

    return classify


def sampling_parts(cfg: RenderConfig) -> Parts:
    """The volume argument type and ``value``/``gradient`` funcs for the interpolation (and the
    scene layers' ``classify``): what the forward and the adjoint skeleton sample with."""
    if cfg.slab:  # one part of the volume, sampled at global indices (march/slab.py)
        VolT = SlabVolume

        @wp.func
        def value(vol: VolT, p: wp.vec3, pp: PropertyParams) -> float:
            return slab_trilinear(vol, p)
    elif cfg.interpolation == "exact":
        VolT = wp.array3d(dtype=wp.float32)

        @wp.func
        def value(vol: VolT, p: wp.vec3, pp: PropertyParams) -> float:
            return trilinear(vol, p)
    else:
        VolT = wp.Texture3D

        @wp.func
        def value(vol: VolT, p: wp.vec3, pp: PropertyParams) -> float:
            return texture_value(vol, p, pp.vscale)

    @wp.func
    def gradient(vol: VolT, p: wp.vec3, pp: PropertyParams) -> wp.vec3:
        # Central differences one voxel apart, index space, then to world units (per mm).
        ex = wp.vec3(1.0, 0.0, 0.0)
        ey = wp.vec3(0.0, 1.0, 0.0)
        ez = wp.vec3(0.0, 0.0, 1.0)
        gi = wp.vec3(
            central_difference(value(vol, p + ex, pp), value(vol, p - ex, pp)),
            central_difference(value(vol, p + ey, pp), value(vol, p - ey, pp)),
            central_difference(value(vol, p + ez, pp), value(vol, p - ez, pp)),
        )
        return index_to_world_gradient(gi, pp)

    if cfg.labels or cfg.channels > 1:  # a label map or channels in the ray (warpvol/scene/layers.py)
        from .layers import layer_parts  # noqa: PLC0415

        return Parts(cfg, **layer_parts(cfg, Parts(cfg, VolT, value, gradient)))
    return Parts(cfg, VolT, value, gradient)


@wp.func
def encode_rgba8(rgba: wp.vec4, pp: PropertyParams) -> wp.uint32:
    """Premultiplied RGBA → RGBA8 packed little-endian (R in the low byte), on the background."""
    c = rgba
    if pp.has_background != 0:
        k = 1.0 - rgba[3]
        c = wp.vec4(rgba[0] + k * pp.background[0], rgba[1] + k * pp.background[1],
                    rgba[2] + k * pp.background[2], 1.0)
    r = wp.uint32(wp.clamp(c[0], 0.0, 1.0) * 255.0 + 0.5)
    g = wp.uint32(wp.clamp(c[1], 0.0, 1.0) * 255.0 + 0.5)
    b = wp.uint32(wp.clamp(c[2], 0.0, 1.0) * 255.0 + 0.5)
    a = wp.uint32(wp.clamp(c[3], 0.0, 1.0) * 255.0 + 0.5)
    return r | (g << wp.uint32(8)) | (b << wp.uint32(16)) | (a << wp.uint32(24))


def _tile(text: str) -> tuple[int, int]:
    try:
        th, tw = (int(v) for v in text.lower().split("x"))
    except ValueError:
        th = tw = 0
    if th * tw != 32 or th < 1 or tw < 1:
        raise ValueError(f"WARPVOL_TILE={text!r}: give rows x columns of one warp, e.g. 8x4 (their product is 32)")
    return th, tw


#: Pixels a warp of 32 threads marches: TILE[0] rows by TILE[1] columns. Neighbouring rays
#: cross the same blocks, so a square-ish tile keeps a warp's lanes on one path through the skip
#: maps (a row of 32 pixels diverged: 9 of 32 lanes active, issue #28). WARPVOL_TILE="HxW"
#: (H * W == 32) is for the benchmarks' sweep (bench/bench_march.py); read once, at import.
TILE = _tile(os.environ.get("WARPVOL_TILE", "8x4"))
_TH = wp.constant(TILE[0])
_TW = wp.constant(TILE[1])
#: Rays clip to the occupied blocks' box before the loop (skip modes only). WARPVOL_OCC_BOX=0
#: turns it off, for the benchmarks' before/after.
OCC_BOX = os.environ.get("WARPVOL_OCC_BOX", "1") != "0"
#: Code-generation options of the march kernels. WARPVOL_MAX_REGS=N caps the registers a thread
#: may use (more warps resident, issue #28's profile: 50 registers, 50 % occupancy) and
#: WARPVOL_GRID_STRIDE=0 drops Warp's grid-stride loop; both only for the benchmarks' sweep.
KERNEL_OPTIONS = {k: v for k, v in (("cuda_max_registers", int(os.environ.get("WARPVOL_MAX_REGS", "0")) or None),
                                    ("grid_stride", None if os.environ.get("WARPVOL_GRID_STRIDE", "1") != "0"
                                     else False)) if v is not None}


def launch_dim(shape) -> tuple[int, ...]:
    """The launch dimension of an image ``(H, W)`` or batch ``(N, H, W)``: tiles of 32 lanes
    (every march kernel's ``wp.tid()`` is ``(tile, lane)`` or ``(k, tile, lane)``)."""
    *lead, h, w = shape
    tiles = -(-int(h) // TILE[0]) * -(-int(w) // TILE[1])
    return (*lead, tiles, 32)


_KERNELS: dict[RenderConfig, wp.Kernel] = {}


def built_configs() -> list[RenderConfig]:
    """Every configuration whose kernel this process has generated."""
    return list(_KERNELS)


def get_kernel(cfg: RenderConfig) -> wp.Kernel:
    """The march kernel for ``cfg``, generated once and cached."""
    if cfg not in _KERNELS:
        _KERNELS[cfg] = _make_kernel(cfg)
    return _KERNELS[cfg]


def _make_kernel(cfg: RenderConfig) -> wp.Kernel:
    return march_kernel(cfg, sampling_parts(cfg))


def ray_parts(cfg: RenderConfig):
    """(RaysT, setup): the rays argument's type and the ray set-up ``setup(r, c, rp, jitter) ->
    (p0, dstep, n, view, t_first)`` of ``cfg`` (a camera's, clipped when it has clip planes, a
    crop box or meshes; or a detector's), for the forward and the adjoint skeleton alike."""
    ParamsT, setup = (RayParams, ray_setup) if cfg.rays == "camera" else (DetectorParams, detector_setup)
    if cfg.clip_planes or cfg.crop_box or cfg.meshes:  # otherwise no clipping or mesh code (march/clip.py)
        from .clip import clipped_setup  # noqa: PLC0415

        setup = clipped_setup(cfg.clip_planes, cfg.crop_box, cfg.meshes, cfg.rays)
    return (wp.array(dtype=ParamsT) if cfg.batched else ParamsT), setup


@dataclass(frozen=True)
class SkipParts:
    """What a skeleton marches ``cfg``'s skip mode with (:func:`skip_parts`).

    * ``MapsT``: the maps argument's type; ``lookups``: the mode looks blocks up;
    * ``start(maps, p0, dstep, n, i_first) -> (ctx, inv, i_first, i_end)``: the per-ray context,
      reciprocal step and lattice range (clipped to the occupied blocks' box where that takes the
      same samples, :func:`~warpvol.march.skipping.occupied_range`);
    * ``lookup(maps, p, dstep, inv, ctx, i) -> (jump, next_lookup)``: the steps from lattice index
      ``i`` that are certainly empty (0: occupied, and no lookup before ``next_lookup``, where the
      ray leaves the block).
    """

    MapsT: type
    lookups: bool
    start: object
    lookup: object


def skip_parts(cfg: RenderConfig, inspects_empty: bool = False) -> SkipParts:
    """The skip mode of ``cfg`` for a skeleton; ``inspects_empty``: the blend mode looks at what a
    jump passes over (an isosurface between two samples), so rays keep their whole range."""
    skip_mode = SKIP_MODES[cfg.skip]
    MapsT = skip_mode.maps
    sf = skip_mode.build(cfg) if skip_mode.build is not None else None
    skipping = sf is not None
    lookups = skipping and sf.lookup is not None
    occ_box = skipping and OCC_BOX and not inspects_empty

    @wp.func
    def start(maps: MapsT, p0: wp.vec3, dstep: wp.vec3, n: int, i_first: int):
        ctx = int(0)
        inv = wp.vec3(0.0)
        i0 = i_first
        i1 = n
        if wp.static(skipping):
            ctx = wp.static(sf.setup)(maps, dstep)
            inv = reciprocal_step(dstep)
            if wp.static(occ_box):
                span = occupied_range(p0, dstep, inv, n, maps.occ_box, maps.block_size, maps.nblocks)
                i0 = span[0]
                i1 = span[1]
        return ctx, inv, i0, i1

    lookup = None
    if lookups:
        @wp.func
        def lookup(maps: MapsT, p: wp.vec3, dstep: wp.vec3, inv: wp.vec3, ctx: int, i: int):
            blk = block_of(p, maps.block_size, maps.inv_block, maps.nblocks)
            jump = wp.static(sf.lookup)(maps, p, dstep, inv, blk, ctx)
            next_lookup = i
            if jump == 0:
                next_lookup = i + exit_steps(p, inv, blk, maps.block_size)
            return jump, next_lookup

    return SkipParts(MapsT, lookups, start, lookup)


@wp.func
def tile_pixel(tile: int, lane: int, width: int):
    """(r, c): the pixel of lane ``lane`` of tile ``tile`` in an image ``width`` wide (:data:`TILE`)."""
    tiles_x = (width + (_TW - 1)) // _TW
    return (tile // tiles_x) * _TH + lane // _TW, (tile % tiles_x) * _TW + lane % _TW


def march_kernel(cfg: RenderConfig, parts: Parts) -> wp.Kernel:
    """The skeleton for ``cfg`` over ``parts``' volume type and sampling (uncached: see :func:`get_kernel`).

    Launched over :func:`launch_dim` of the image: each warp marches one :data:`TILE` of pixels.
    """
    VolT, value, sampler = parts.VolT, parts.value, parts.sampler
    blend = cfg.mode
    bf = blend.build(parts)
    sk = skip_parts(cfg, blend.inspects_empty)
    MapsT = sk.MapsT
    stats_on, jitter, batched = cfg.stats, cfg.jitter, cfg.batched
    uint8, scalar = cfg.pixel == "uint8", cfg.pixel == "scalar"
    if batched and (stats_on or cfg.depth):
        raise ValueError("a camera batch records no stats or depth; render those frames one at a time")
    pixel = pixel_type(cfg.pixel)
    OutT = wp.array3d(dtype=pixel) if batched else wp.array2d(dtype=pixel)
    RaysT, setup = ray_parts(cfg)
    meshes = cfg.meshes

    @wp.kernel(enable_backward=False, module="unique", **KERNEL_OPTIONS)
    def march(vol: VolT, rays: RaysT, pp: PropertyParams, maps: MapsT, lut: wp.array(dtype=wp.vec4), out: OutT,
              stats: wp.array3d(dtype=wp.int32), depth: wp.array2d(dtype=wp.float32)):
        if wp.static(batched):
            k, tile, lane = wp.tid()
            rp = rays[k]
        else:
            tile, lane = wp.tid()
            rp = rays
        W = out.shape[wp.static(2 if batched else 1)]
        r, c = tile_pixel(tile, lane, W)
        if r >= out.shape[wp.static(1 if batched else 0)] or c >= W:
            return
        jit = wp.float64(0.0)
        if wp.static(jitter):
            state = wp.rand_init(rp.seed, r * W + c)
            jit = wp.float64(wp.randf(state))
        if wp.static(meshes):  # under: the mesh hit's colour, under the volume's pixel; t_end: where the ray ends
            p0, dstep, n, view, t_first, under, t_end = wp.static(setup)(r, c, rp, jit)
        else:
            p0, dstep, n, view, t_first = wp.static(setup)(r, c, rp, jit)
        i_first = int(0)
        if wp.static(cfg.slab):  # only the lattice steps this slab owns (march/slab.py)
            if wp.static(meshes):
                if not slab_owns(r, c, rp, vol, t_end):
                    under = wp.vec4(0.0)  # another slab's: its partial carries the mesh
            i_first, n = slab_range(r, c, rp, vol, jit, n, t_first)
        st = wp.static(bf.init)()
        ctx, inv, i_first, i_end = wp.static(sk.start)(maps, p0, dstep, n, i_first)
        if wp.static(sampler is not None):
            ss = wp.static(sampler.init)()
        n_samples = int(0)
        n_lookups = int(0)
        n_steps = int(0)
        next_lookup = int(0)  # lattice index of the next skip-map lookup
        i = i_first
        while i < i_end:
            p = p0 + dstep * float(i)
            if wp.static(stats_on):
                n_steps += 1
            if wp.static(sk.lookups):
                if i >= next_lookup:
                    jump, next_lookup = wp.static(sk.lookup)(maps, p, dstep, inv, ctx, i)
                    if wp.static(stats_on):
                        n_lookups += 1
                    if jump != 0:
                        take = int(1)
                        if wp.static(blend.inspects_empty):
                            last = wp.min(i + jump, i_end) - 1
                            st = wp.static(bf.empty)(st, p, p0 + dstep * float(last), int(last > i), vol, pp)
                            take = 1 - st.refuse
                        if take != 0:
                            i = i + jump
                            continue
            if wp.static(sampler is None):
                v = value(vol, p, pp)
            else:
                ss = wp.static(sampler.sample)(ss, vol, p, i, dstep)
                v = ss.v
            if wp.static(stats_on):
                n_samples += 1
            st = wp.static(bf.sample)(st, v, p, dstep, view, t_first + wp.float64(i) * rp.step, vol, rp, pp, lut)
            if wp.static(blend.early_termination or blend.inspects_empty):
                if st.done != 0:
                    break
            i += 1
        rgba = wp.static(bf.finish)(st, n, pp, lut)
        if wp.static(meshes):
            rgba = rgba + under * (1.0 - rgba[3])
        if wp.static(scalar):
            out[k, r, c] = rgba[0]  # a DRR mode's value (detector rays are batched)
        elif wp.static(uint8 and batched):
            out[k, r, c] = encode_rgba8(rgba, pp)
        elif wp.static(uint8):
            out[r, c] = encode_rgba8(rgba, pp)
        elif wp.static(batched):
            out[k, r, c] = rgba
        else:
            out[r, c] = rgba
        if wp.static(sampler is not None):
            wp.static(sampler.finish)(ss, vol, r, c)
        if wp.static(cfg.depth):
            depth[r, c] = st.t_hit
        if wp.static(stats_on):
            if wp.static(blend.inspects_empty):
                n_samples += st.extra
            stats[r, c, 0] = n_samples
            stats[r, c, 1] = n_lookups
            stats[r, c, 2] = n_steps

    return march


@wp.kernel(enable_backward=False)
def _jitter_kernel(seed: int, out: wp.array2d(dtype=wp.float64)):
    r, c = wp.tid()
    state = wp.rand_init(seed, r * out.shape[1] + c)
    out[r, c] = wp.float64(wp.randf(state))


def jitter_offsets(seed: int, height: int, width: int, device=None):
    """The per-pixel lattice offsets in [0, 1) that a jittered render with ``seed`` uses, (H, W)."""
    out = wp.empty((height, width), dtype=wp.float64, device=device)
    wp.launch(_jitter_kernel, dim=(height, width), inputs=[int(seed)], outputs=[out], device=device)
    return out.numpy()

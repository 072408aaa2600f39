"""Ray-march kernels, specialised per scene.

One Warp kernel is generated per :class:`RenderConfig` (a frozen, hashable description of what
the scene needs: blending, interpolation, skipping, shading, jitter, statistics, ...). Every
feature a configuration does not use is removed at code-generation time through
``wp.static(...)``, so an unshaded composite kernel contains no gradient code, a MIP kernel no
compositing, a texture kernel no software trilinear path, and so on. Kernels are cached by
configuration: asking twice returns the same kernel and builds nothing.

Conventions shared with :mod:`warpvol.reference`:

* Rays are set up in float64 (so a camera 1e6 mm away still lands its samples to float32
  precision), transformed to continuous voxel index space, clipped to the box spanned by the
  voxel centres (``[-0.5, 0.5]`` on an axis with a single voxel), and sampled on a fixed lattice
  ``t_k = (k + jitter) * step`` mm along the ray, measured from the eye (from the image plane for
  parallel projection).
* Samples are trilinear in index space; data values go through a lookup table (LUT) that is
  linear between entries and clamped at the ends.
* Composite opacity is corrected per step: ``a = 1 - (1 - alpha) ** (step / unit)``.
* Gradients are central differences one voxel apart; a difference within float32 rounding
  noise of the samples (:data:`GRADIENT_NOISE`) is zero. Shaded colour is clamped to [0, 1].
* Output is premultiplied RGBA.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import warp as wp

BLENDINGS = ("composite", "maximum", "minimum", "average", "additive", "isosurface")
INTERPOLATIONS = ("texture", "exact")
SKIPS = ("none", "block", "chebyshev", "anisotropic")

#: Most isovalues one isosurface render takes.
MAX_ISOVALUES = 4

#: Central differences smaller than this fraction of the samples' magnitude count as zero
#: (2**-19, about 16 float32 ulps: the rounding noise of interpolating a constant).
GRADIENT_NOISE = wp.constant(2.0**-19)


def _check_choice(name: str, value, valid) -> str:
    if not isinstance(value, str) or value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid values are {', '.join(valid)}")
    return value


@dataclass(frozen=True)
class RenderConfig:
    """What one render needs; each distinct value gets its own compiled kernel.

    Attributes:
        blending: One of :data:`BLENDINGS` (PyVista's names plus ``"isosurface"``).
        interpolation: ``"texture"`` (``wp.Texture3D``; hardware trilinear on CUDA) or
            ``"exact"`` (float32 trilinear from a ``wp.array3d``).
        skip: Empty-space skipping, one of :data:`SKIPS`.
        shade: Gradient (Blinn-Phong) shading of composite and isosurface samples.
        gradient_opacity: Scale opacity by a ramp of the gradient magnitude (composite only).
        jitter: Offset each pixel's sample lattice by a seeded random fraction of a step.
        early_termination: Stop a composite ray once its opacity reaches the threshold.
        stats: Count samples, skip-map lookups and march steps per ray.
        depth: Write the distance (mm along the ray) of the isosurface hit per pixel.
    """

    blending: str = "composite"
    interpolation: str = "texture"
    skip: str = "none"
    shade: bool = False
    gradient_opacity: bool = False
    jitter: bool = False
    early_termination: bool = True
    stats: bool = False
    depth: bool = False

    def __post_init__(self):
        _check_choice("blending", self.blending, BLENDINGS)
        _check_choice("interpolation", self.interpolation, INTERPOLATIONS)
        _check_choice("skip", self.skip, SKIPS)
        # Features that cannot matter for a blending are switched off, so the same scene never
        # builds two kernels that differ only in dead code.
        lit = self.blending in ("composite", "isosurface")
        if not lit:
            object.__setattr__(self, "shade", False)
        if self.blending != "composite":
            object.__setattr__(self, "gradient_opacity", False)
        if self.blending not in ("composite", "isosurface"):
            object.__setattr__(self, "early_termination", False)
        if self.blending != "isosurface":
            object.__setattr__(self, "depth", False)

    @property
    def samples_gradient(self) -> bool:
        """True when the kernel evaluates the volume gradient."""
        return self.shade or self.gradient_opacity

    def left_out(self) -> tuple[str, ...]:
        """Names of the code paths this configuration's kernel does not contain."""
        out = []
        if not self.samples_gradient:
            out.append("gradients")
        if not self.shade:
            out.append("lighting")
        if self.blending != "composite":
            out.append("compositing")
        if self.blending != "isosurface":
            out.append("isosurface refinement")
        out.append("exact trilinear" if self.interpolation == "texture" else "texture sampling")
        if self.skip == "none":
            out.append("skip maps")
        elif self.skip != "anisotropic":
            out.append("octant maps")
        if not self.jitter:
            out.append("jitter")
        if not self.early_termination:
            out.append("early ray termination")
        if not self.stats:
            out.append("statistics")
        if not self.depth:
            out.append("depth")
        return tuple(out)

    def key(self) -> str:
        return ",".join(f"{f.name}={getattr(self, f.name)}" for f in fields(self))


# ------------------------------------------------------------------------------------------
# Per-frame parameters shared by every kernel variant.
# ------------------------------------------------------------------------------------------
@wp.struct
class RayParams:
    """Ray generation and clipping, float64 (see :meth:`Camera.kernel_params`)."""

    eye: wp.vec3d
    du: wp.vec3d
    dv: wp.vec3d
    corner: wp.vec3d
    forward: wp.vec3d
    parallel: int
    w2i: wp.mat33d  # world → index, linear part
    origin: wp.vec3d  # world position of voxel (0, 0, 0)
    box_lo: wp.vec3d  # index-space box
    box_hi: wp.vec3d
    step: wp.float64  # mm
    seed: int
    max_samples: int


@wp.struct
class ShadeParams:
    """Lighting (world space) and transfer-function constants."""

    grad_w: wp.mat33  # index-space gradient → world-space gradient (w2i transposed)
    light: wp.vec3  # unit vector towards the light; ignored when headlight
    headlight: int
    ambient: float
    diffuse: float
    specular: float
    specular_power: float
    lut_lo: float
    lut_scale: float  # (LUT_SIZE - 1) / (hi - lo)
    opacity_exponent: float  # step / opacity_unit_distance
    ert: float  # early-termination opacity
    win_lo: float  # value window for maximum / minimum / average / additive
    win_hi: float
    grad_lo: float  # gradient-opacity ramp, data units per mm
    grad_hi: float
    isovalues: wp.vec4
    n_iso: int


@wp.struct
class SkipParams:
    block_size: int
    nblocks: wp.vec3i  # (bx, by, bz)


# ------------------------------------------------------------------------------------------
# Small building blocks.
# ------------------------------------------------------------------------------------------
@wp.func
def slab(o: wp.float64, d: wp.float64, lo: wp.float64, hi: wp.float64, t: wp.vec2d) -> wp.vec2d:
    """Clip the parameter interval t = (t0, t1) to lo <= o + s d <= hi; parallel rays safe."""
    if d == wp.float64(0.0):
        if o < lo or o > hi:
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
def lerp_(a: float, b: float, t: float) -> float:
    """wp.lerp kept within [min(a, b), max(a, b)]: exact where a == b (flat data stays flat, a
    voxel at the window's edge stays inside it) and free of overflow at ±3e38."""
    return wp.clamp(wp.lerp(a, b, t), wp.min(a, b), wp.max(a, b))


@wp.func
def trilinear(vol: wp.array3d(dtype=wp.float32), p: wp.vec3) -> float:
    """Float32 trilinear interpolation at index position p = (x, y, z), clamped to the grid."""
    nz = vol.shape[0]
    ny = vol.shape[1]
    nx = vol.shape[2]
    x = wp.clamp(p[0], 0.0, float(nx - 1))
    y = wp.clamp(p[1], 0.0, float(ny - 1))
    z = wp.clamp(p[2], 0.0, float(nz - 1))
    ix = wp.min(int(wp.floor(x)), wp.max(nx - 2, 0))
    iy = wp.min(int(wp.floor(y)), wp.max(ny - 2, 0))
    iz = wp.min(int(wp.floor(z)), wp.max(nz - 2, 0))
    fx = x - float(ix)
    fy = y - float(iy)
    fz = z - float(iz)
    jx = wp.min(ix + 1, nx - 1)
    jy = wp.min(iy + 1, ny - 1)
    jz = wp.min(iz + 1, nz - 1)
    c00 = lerp_(vol[iz, iy, ix], vol[iz, iy, jx], fx)
    c10 = lerp_(vol[iz, jy, ix], vol[iz, jy, jx], fx)
    c01 = lerp_(vol[jz, iy, ix], vol[jz, iy, jx], fx)
    c11 = lerp_(vol[jz, jy, ix], vol[jz, jy, jx], fx)
    return lerp_(lerp_(c00, c10, fy), lerp_(c01, c11, fy), fz)


@wp.func
def texture_value(tex: wp.Texture3D, p: wp.vec3, scale: float, offset: float) -> float:
    """Texture sample at index position p, back in data units (texel i is centred at i + 0.5)."""
    s = wp.texture_sample(tex, wp.vec3(p[0] + 0.5, p[1] + 0.5, p[2] + 0.5), dtype=float)
    return s * scale + offset


@wp.func
def lut_rgba(lut: wp.array(dtype=wp.vec4), v: float, lo: float, scale: float) -> wp.vec4:
    """Linear lookup of RGBA at data value v, clamped to the table."""
    n = lut.shape[0]
    d = v - lo
    u = d * scale
    if wp.isinf(d):  # |v - lo| beyond float32 (data and domain near ±3e38): scale first
        u = v * scale - lo * scale
    x = wp.clamp(u, 0.0, float(n - 1))
    i0 = wp.min(int(x), n - 1)
    i1 = wp.min(i0 + 1, n - 1)
    a = lut[i0]
    b = lut[i1]
    # a + (b - a) t is exact where the table is flat (an opacity of 0.999999 stays 0.999999, so
    # 1 - alpha keeps its digits), and the clamp keeps rounding from leaving [a, b].
    r = a + (b - a) * (x - float(i0))
    return wp.min(wp.max(r, wp.min(a, b)), wp.max(a, b))


@wp.func
def log1p_(x: float) -> float:
    """log(1 + x) to a few float32 ulps for every x > -1 (Kahan's trick: the rounding of 1 + x
    cancels in log(u) / (u - 1), so tiny x keep their digits)."""
    u = 1.0 + x
    if u == 1.0:
        return x
    return wp.log(u) * (x / (u - 1.0))


@wp.func
def expm1_(x: float) -> float:
    """exp(x) - 1 to a few float32 ulps for every x (Kahan's trick, as in log1p_)."""
    u = wp.exp(x)
    if u == 1.0:
        return x
    um1 = u - 1.0
    if um1 == -1.0:
        return -1.0
    return um1 * (x / wp.log(u))


@wp.func
def corrected_alpha(alpha: float, exponent: float) -> float:
    """1 - (1 - alpha) ** exponent, stable for alpha near 0 and 1 and tiny or huge exponents."""
    if alpha <= 0.0:
        return 0.0
    if alpha >= 1.0:
        return 1.0
    return wp.clamp(-expm1_(exponent * log1p_(-alpha)), 0.0, 1.0)


@wp.func
def central_difference(a: float, b: float) -> float:
    """(a - b) / 2 without overflow; 0 when within float32 rounding noise of the samples.

    Interpolating a constant in float32 (software lerp or texture filter) wobbles by a few ulps,
    which would otherwise turn a flat region into random normals.
    """
    d = 0.5 * a - 0.5 * b
    if wp.abs(d) <= GRADIENT_NOISE * wp.max(wp.abs(a), wp.abs(b)):
        return 0.0
    return d


@wp.func
def index_to_world_gradient(gi: wp.vec3, sp: ShadeParams) -> wp.vec3:
    """sp.grad_w * gi, scaled so that no component overflows float32 (direction kept)."""
    m = wp.max(wp.abs(gi[0]), wp.max(wp.abs(gi[1]), wp.abs(gi[2])))
    if m == 0.0:
        return wp.vec3(0.0)
    gw = sp.grad_w * (gi / m)
    s = wp.max(wp.abs(gw[0]), wp.max(wp.abs(gw[1]), wp.abs(gw[2])))
    if s == 0.0:
        return wp.vec3(0.0)
    return gw * wp.min(m, 1.0e38 / s)


@wp.func
def clamp01(c: wp.vec3) -> wp.vec3:
    return wp.min(wp.max(c, wp.vec3(0.0)), wp.vec3(1.0))


@wp.func
def blinn_phong(rgb: wp.vec3, grad_world: wp.vec3, view: wp.vec3, sp: ShadeParams) -> wp.vec3:
    """VTK-style two-sided Blinn-Phong; colour unchanged where the gradient vanishes.

    The lit colour is clamped to [0, 1] per sample (coefficients may sum to more than 1), and
    the normal is found after scaling by the largest component, so |gradient| up to float32's
    range never overflows.
    """
    m = wp.max(wp.abs(grad_world[0]), wp.max(wp.abs(grad_world[1]), wp.abs(grad_world[2])))
    g = float(0.0)
    n = wp.vec3(0.0)
    if m > 0.0:
        gs = grad_world / m
        lg = wp.length(gs)
        g = lg * m
        n = gs / lg
    if g < 1.0e-12:
        return clamp01(rgb * (sp.ambient + sp.diffuse))
    light = sp.light
    if sp.headlight != 0:
        light = view
    h = wp.normalize(light + view)
    ndl = wp.abs(wp.dot(n, light))
    ndh = wp.abs(wp.dot(n, h))
    spec = sp.specular * wp.pow(ndh, sp.specular_power)
    return clamp01(rgb * (sp.ambient + sp.diffuse * ndl) + wp.vec3(spec, spec, spec))


@wp.func
def brackets(fa: float, fb: float) -> bool:
    """fa * fb <= 0, by signs: the product underflows to 0 for tiny values and overflows at ±1e38."""
    return (fa <= 0.0 and fb >= 0.0) or (fa >= 0.0 and fb <= 0.0)


@wp.func
def nearest_crossing(a: float, b: float, sp: ShadeParams) -> int:
    """Index of the isovalue crossed first between samples a and b, or -1."""
    best = float(2.0)
    found = int(-1)
    for q in range(sp.n_iso):
        iso = sp.isovalues[q]
        if a != b and brackets(a - iso, b - iso):
            f = (0.5 * iso - 0.5 * a) / (0.5 * b - 0.5 * a)
            if f < best:
                best = f
                found = q
    return found


@wp.func
def block_index(p: wp.vec3, sk: SkipParams) -> wp.vec3i:
    b = float(sk.block_size)
    return wp.vec3i(
        wp.clamp(int(wp.floor(p[0] / b)), 0, sk.nblocks[0] - 1),
        wp.clamp(int(wp.floor(p[1] / b)), 0, sk.nblocks[1] - 1),
        wp.clamp(int(wp.floor(p[2] / b)), 0, sk.nblocks[2] - 1),
    )


@wp.func
def face_steps(p: float, d: float, blk: int, dist: int, bsize: int) -> float:
    """Steps along one axis until the ray leaves the cube of empty blocks of radius dist - 1."""
    if d > 0.0:
        return (float((blk + dist) * bsize) - p) / d
    if d < 0.0:
        return (float((blk - dist + 1) * bsize) - p) / d
    return 1.0e30


@wp.func
def skip_steps(p: wp.vec3, dstep: wp.vec3, blk: wp.vec3i, dist: int, sk: SkipParams) -> int:
    """Whole lattice steps to the first sample outside the empty cube, at least one."""
    t = wp.min(
        face_steps(p[0], dstep[0], blk[0], dist, sk.block_size),
        wp.min(face_steps(p[1], dstep[1], blk[1], dist, sk.block_size),
               face_steps(p[2], dstep[2], blk[2], dist, sk.block_size)),
    )
    # The margin keeps float32 rounding from jumping over a sample that is already outside.
    t = wp.min(t, 1.0e9)
    return wp.max(1, int(wp.ceil(t - 1.0e-3)))


@wp.func
def ray_setup(r: int, c: int, rp: RayParams, jitter: wp.float64):
    """Index-space first sample, step vector and sample count for pixel (r, c).

    Returns (p0, dstep, n_samples, view, t_first): view is the unit world direction towards the
    eye, t_first the ray parameter (mm) of the first sample.
    """
    plane = rp.corner + rp.du * (wp.float64(c) + wp.float64(0.5)) + rp.dv * (wp.float64(r) + wp.float64(0.5))
    o = rp.eye
    d = rp.forward
    t = wp.vec2d(wp.float64(0.0), wp.float64(1.0e300))
    if rp.parallel != 0:
        o = rp.eye + plane
        t = wp.vec2d(wp.float64(-1.0e300), wp.float64(1.0e300))
    else:
        d = wp.normalize(plane)
    oi = rp.w2i * (o - rp.origin)
    di = rp.w2i * d
    t = slab(oi[0], di[0], rp.box_lo[0], rp.box_hi[0], t)
    t = slab(oi[1], di[1], rp.box_lo[1], rp.box_hi[1], t)
    t = slab(oi[2], di[2], rp.box_lo[2], rp.box_hi[2], t)
    n = int(0)
    p0 = wp.vec3(0.0)
    dstep = wp.vec3(0.0)
    ts = wp.float64(0.0)
    if t[0] <= t[1]:
        k0 = wp.ceil(t[0] / rp.step - jitter)
        k1 = wp.floor(t[1] / rp.step - jitter)
        if k1 >= k0:
            n = int(wp.min(k1 - k0 + wp.float64(1.0), wp.float64(rp.max_samples)))
            ts = (k0 + jitter) * rp.step
            p0 = wp.vec3(oi + di * ts)
            dstep = wp.vec3(di * rp.step)
    view = -wp.vec3(d)
    return p0, dstep, n, view, ts


# ------------------------------------------------------------------------------------------
# Kernel generation.
# ------------------------------------------------------------------------------------------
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
    blending = cfg.blending
    exact = cfg.interpolation == "exact"
    skip = cfg.skip
    shade = cfg.shade
    grad_opacity = cfg.gradient_opacity
    need_grad = cfg.samples_gradient
    jitter = cfg.jitter
    ert_on = cfg.early_termination
    stats_on = cfg.stats

    @wp.func
    def value_at(tex: wp.Texture3D, vol: wp.array3d(dtype=wp.float32), p: wp.vec3, vscale: float, voff: float):
        if wp.static(exact):
            return trilinear(vol, p)
        else:
            return texture_value(tex, p, vscale, voff)

    @wp.func
    def gradient_at(tex: wp.Texture3D, vol: wp.array3d(dtype=wp.float32), p: wp.vec3, vscale: float,
                    voff: float, sp: ShadeParams):
        # Central differences one voxel apart, index space, then to world units (per mm).
        ex = wp.vec3(1.0, 0.0, 0.0)
        ey = wp.vec3(0.0, 1.0, 0.0)
        ez = wp.vec3(0.0, 0.0, 1.0)
        gi = wp.vec3(
            central_difference(value_at(tex, vol, p + ex, vscale, voff), value_at(tex, vol, p - ex, vscale, voff)),
            central_difference(value_at(tex, vol, p + ey, vscale, voff), value_at(tex, vol, p - ey, vscale, voff)),
            central_difference(value_at(tex, vol, p + ez, vscale, voff), value_at(tex, vol, p - ez, vscale, voff)),
        )
        return index_to_world_gradient(gi, sp)

    @wp.kernel(enable_backward=False, module="unique")
    def march(
        tex: wp.Texture3D,
        vol: wp.array3d(dtype=wp.float32),
        vscale: float,
        voff: float,
        rp: RayParams,
        sp: ShadeParams,
        sk: SkipParams,
        lut: wp.array(dtype=wp.vec4),
        dist: wp.array3d(dtype=wp.uint8),
        octant_dist: wp.array4d(dtype=wp.uint8),
        out: wp.array2d(dtype=wp.vec4),
        stats: wp.array3d(dtype=wp.int32),
        depth: wp.array2d(dtype=wp.float32),
    ):
        r, c = wp.tid()
        jit = wp.float64(0.0)
        if wp.static(jitter):
            state = wp.rand_init(rp.seed, r * out.shape[1] + c)
            jit = wp.float64(wp.randf(state))
        p0, dstep, n, view, t_first = ray_setup(r, c, rp, jit)
        t_hit = float(wp.inf)

        octant = int(0)
        if wp.static(skip == "anisotropic"):
            if dstep[0] < 0.0:
                octant = octant + 1
            if dstep[1] < 0.0:
                octant = octant + 2
            if dstep[2] < 0.0:
                octant = octant + 4

        acc = wp.vec3(0.0)  # premultiplied colour (composite)
        alpha = float(0.0)
        vmax = float(-wp.inf)  # not ∓3.4e38: float32's extremes lie beyond that literal
        vmin = float(wp.inf)
        vsum = float(0.0)  # additive: sum; average: running mean (a plain sum overflows at ±1e38)
        vcount = int(0)
        prev_v = float(0.0)
        have_prev = int(0)
        hit = int(0)
        hit_rgb = wp.vec3(0.0)
        n_taken = int(0)
        n_lookups = int(0)
        n_steps = int(0)

        i = int(0)
        while i < n:
            p = p0 + dstep * float(i)
            if wp.static(stats_on):
                n_steps += 1
            if wp.static(skip != "none"):
                blk = block_index(p, sk)
                d_here = int(0)
                if wp.static(skip == "anisotropic"):
                    d_here = int(octant_dist[octant, blk[2], blk[1], blk[0]])
                elif wp.static(skip == "chebyshev"):
                    d_here = int(dist[blk[2], blk[1], blk[0]])
                else:
                    d_here = 1 - int(dist[blk[2], blk[1], blk[0]])  # block ESS: dist holds occupancy
                if wp.static(stats_on):
                    n_lookups += 1
                if d_here > 0:
                    jump = skip_steps(p, dstep, blk, d_here, sk)
                    if wp.static(blending == "isosurface"):
                        # Connected empty blocks lie wholly on one side of every isovalue (their
                        # aprons overlap), so a crossing can only sit where the ray enters or
                        # leaves the empty cube: look at those two samples, so every bracket is
                        # the one the unskipped march would see.
                        v_in = value_at(tex, vol, p, vscale, voff)
                        if wp.static(stats_on):
                            n_taken += 1
                        if have_prev == 0 or nearest_crossing(prev_v, v_in, sp) < 0:
                            last = wp.min(i + jump, n) - 1
                            prev_v = v_in
                            if last > i:
                                prev_v = value_at(tex, vol, p0 + dstep * float(last), vscale, voff)
                                if wp.static(stats_on):
                                    n_taken += 1
                            have_prev = 1
                            i = i + jump
                            continue
                        # else: fall through and refine this bracket below
                    else:
                        i = i + jump
                        continue
            v = value_at(tex, vol, p, vscale, voff)
            if wp.static(stats_on):
                n_taken += 1

            if wp.static(blending == "composite"):
                rgba = lut_rgba(lut, v, sp.lut_lo, sp.lut_scale)
                a = corrected_alpha(rgba[3], sp.opacity_exponent)
                if a > 0.0:
                    rgb = wp.vec3(rgba[0], rgba[1], rgba[2])
                    if wp.static(need_grad):
                        g = gradient_at(tex, vol, p, vscale, voff, sp)
                        if wp.static(grad_opacity):
                            gm = wp.length(g)
                            ramp = wp.clamp((gm - sp.grad_lo) / wp.max(sp.grad_hi - sp.grad_lo, 1.0e-20), 0.0, 1.0)
                            a = a * ramp
                        if wp.static(shade):
                            rgb = blinn_phong(rgb, g, view, sp)
                    w = (1.0 - alpha) * a
                    acc = acc + rgb * w
                    alpha = alpha + w
                    if wp.static(ert_on):
                        if alpha >= sp.ert:
                            break
            elif wp.static(blending == "maximum"):
                vmax = wp.max(vmax, v)
            elif wp.static(blending == "minimum"):
                vmin = wp.min(vmin, v)
            elif wp.static(blending == "average"):
                if v >= sp.win_lo and v <= sp.win_hi:
                    vcount += 1
                    inv = 1.0 / float(vcount)
                    vsum = vsum + (v * inv - vsum * inv)
            elif wp.static(blending == "additive"):
                rgba = lut_rgba(lut, v, sp.lut_lo, sp.lut_scale)
                a = corrected_alpha(rgba[3], sp.opacity_exponent)
                # Halves: no overflow for a window as wide as float32; the floor is float32's smallest
                # normal, so tiny windows keep their scale.
                vn = wp.clamp((0.5 * v - 0.5 * sp.win_lo) / wp.max(0.5 * sp.win_hi - 0.5 * sp.win_lo, 1.0e-38),
                              0.0, 1.0)
                vsum += a * vn
            elif wp.static(blending == "isosurface"):
                if have_prev != 0:
                    q = nearest_crossing(prev_v, v, sp)
                    if q >= 0:
                        iso = sp.isovalues[q]
                        # Bisection between the bracketing samples, to 2^-20 of a step.
                        pa = p - dstep
                        pa0 = pa
                        pb = p
                        fa = prev_v - iso
                        for _ in range(20):
                            pm = (pa + pb) * 0.5
                            fm = value_at(tex, vol, pm, vscale, voff) - iso
                            if brackets(fa, fm):
                                pb = pm
                            else:
                                pa = pm
                                fa = fm
                        ph = (pa + pb) * 0.5
                        rgba = lut_rgba(lut, iso, sp.lut_lo, sp.lut_scale)
                        hit_rgb = wp.vec3(rgba[0], rgba[1], rgba[2])
                        if wp.static(shade):
                            g = gradient_at(tex, vol, ph, vscale, voff, sp)
                            hit_rgb = blinn_phong(hit_rgb, g, view, sp)
                        hit = 1
                        if wp.static(cfg.depth):
                            frac = wp.length(ph - pa0) / wp.max(wp.length(dstep), 1.0e-30)
                            t_hit = float(t_first + (wp.float64(i - 1) + wp.float64(frac)) * rp.step)
                        break
                prev_v = v
                have_prev = 1
            i += 1

        result = wp.vec4(0.0)
        if wp.static(blending == "composite"):
            result = wp.vec4(acc[0], acc[1], acc[2], alpha)
        elif wp.static(blending == "maximum" or blending == "minimum" or blending == "average"):
            mapped = int(0)
            vm = float(0.0)
            if wp.static(blending == "maximum"):
                if n > 0:
                    mapped = 1
                    vm = wp.max(vmax, sp.win_lo)
            elif wp.static(blending == "minimum"):
                if n > 0:
                    mapped = 1
                    vm = wp.min(vmin, sp.win_hi)
            else:
                if vcount > 0:
                    mapped = 1
                    vm = vsum
            if mapped != 0:
                rgba = lut_rgba(lut, vm, sp.lut_lo, sp.lut_scale)
                a = wp.clamp(rgba[3], 0.0, 1.0)
                result = wp.vec4(rgba[0] * a, rgba[1] * a, rgba[2] * a, a)
        elif wp.static(blending == "additive"):
            if n > 0:
                s = wp.clamp(vsum, 0.0, 1.0)
                result = wp.vec4(s, s, s, 1.0)
        elif wp.static(blending == "isosurface"):
            if hit != 0:
                result = wp.vec4(hit_rgb[0], hit_rgb[1], hit_rgb[2], 1.0)
        out[r, c] = result
        if wp.static(cfg.depth):
            depth[r, c] = t_hit
        if wp.static(stats_on):
            stats[r, c, 0] = n_taken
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

"""Small ``wp.func`` building blocks: interpolation, table lookup, opacity correction, gradients
and lighting. The kernels compose them; the reference (:mod:`warpvol.reference`) implements the
same conventions independently in float64 NumPy.
"""

from __future__ import annotations

import os

import warp as wp

from ..conventions import GRADIENT_NOISE as _GRADIENT_NOISE
from .params import PropertyParams

GRADIENT_NOISE = wp.constant(_GRADIENT_NOISE)


@wp.func
def lerp_(a: float, b: float, t: float) -> float:
    """wp.lerp kept within [min(a, b), max(a, b)]: exact where a == b (flat data stays flat, a
    voxel at the window's edge stays inside it) and free of overflow at ±3e38."""
    return wp.clamp(wp.lerp(a, b, t), wp.min(a, b), wp.max(a, b))


@wp.func
def trilinear_cell(nz: int, ny: int, nx: int, p: wp.vec3):
    """(ix, iy, iz, jx, jy, jz, fx, fy, fz): the cell of index position p = (x, y, z) clamped to an
    (nz, ny, nx) grid: its low and high corners (equal on an axis one voxel thick) and p's fraction
    across it. The one place :func:`trilinear` and its derivatives (warpvol.march.derivatives) locate a
    sample, so the three agree to the bit."""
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
    return ix, iy, iz, jx, jy, jz, fx, fy, fz


@wp.func
def trilinear(vol: wp.array3d(dtype=wp.float32), p: wp.vec3) -> float:
    """Float32 trilinear interpolation at index position p = (x, y, z), clamped to the grid."""
    ix, iy, iz, jx, jy, jz, fx, fy, fz = trilinear_cell(vol.shape[0], vol.shape[1], vol.shape[2], p)
    c00 = lerp_(vol[iz, iy, ix], vol[iz, iy, jx], fx)
    c10 = lerp_(vol[iz, jy, ix], vol[iz, jy, jx], fx)
    c01 = lerp_(vol[jz, iy, ix], vol[jz, iy, jx], fx)
    c11 = lerp_(vol[jz, jy, ix], vol[jz, jy, jx], fx)
    return lerp_(lerp_(c00, c10, fy), lerp_(c01, c11, fy), fz)


@wp.func
def texture_value(tex: wp.Texture3D, p: wp.vec3, scale: float) -> float:
    """Texture sample at index position p, back in data units (texel i is centred at i + 0.5)."""
    s = wp.texture_sample(tex, wp.vec3(p[0] + 0.5, p[1] + 0.5, p[2] + 0.5), dtype=float)
    return s * scale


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


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return -expm1f(e * log1pf(-a));
#else
// Warp's CPU runtime has no expm1f / log1pf: Kahan's forms, as log1p_ and expm1_ above.
float u = 1.0f - a;
float l = (u == 1.0f) ? -a : logf(u) * (-a / (u - 1.0f));
float x = e * l;
float v = expf(x);
if (v == 1.0f) return -x;
float vm1 = v - 1.0f;
if (vm1 == -1.0f) return 1.0f;
return -(vm1 * (x / logf(v)));
#endif
""")
def _corrected_libm(a: float, e: float) -> float: ...


#: The opacity correction on CUDA goes through libdevice's expm1f / log1pf (about 10 % of a
#: composite frame's GPU time against Kahan's two-log form, images within 1e-6: issue #28,
#: bench/results/h200-2026-12-25); the CPU keeps Kahan's form (Warp's CPU runtime has neither).
#: WARPVOL_FAST_ALPHA=0 uses Kahan's form on both, for the benchmarks' before/after.
_LIBM_ALPHA = os.environ.get("WARPVOL_FAST_ALPHA", "1") != "0"


@wp.func
def _corrected_kahan(a: float, e: float) -> float:
    return -expm1_(e * log1p_(-a))


# Chosen here, not with wp.static: a static expression in a module-level function is evaluated at
# import, and Warp reports each one when a user has turned its log level up.
_correct = _corrected_libm if _LIBM_ALPHA else _corrected_kahan


@wp.func
def corrected_alpha(alpha: float, exponent: float) -> float:
    """1 - (1 - alpha) ** exponent, stable for alpha near 0 and 1 and tiny or huge exponents."""
    if alpha <= 0.0:
        return 0.0
    if alpha >= 1.0:
        return 1.0
    return wp.clamp(_correct(alpha, exponent), 0.0, 1.0)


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
def index_to_world_gradient(gi: wp.vec3, pp: PropertyParams) -> wp.vec3:
    """pp.grad_w * gi, scaled so that no component overflows float32 (direction kept)."""
    m = wp.max(wp.abs(gi[0]), wp.max(wp.abs(gi[1]), wp.abs(gi[2])))
    if m == 0.0:
        return wp.vec3(0.0)
    gw = pp.grad_w * (gi / m)
    s = wp.max(wp.abs(gw[0]), wp.max(wp.abs(gw[1]), wp.abs(gw[2])))
    if s == 0.0:
        return wp.vec3(0.0)
    return gw * wp.min(m, 1.0e38 / s)


@wp.func
def clamp01(c: wp.vec3) -> wp.vec3:
    return wp.min(wp.max(c, wp.vec3(0.0)), wp.vec3(1.0))


@wp.func
def blinn_phong(rgb: wp.vec3, grad_world: wp.vec3, view: wp.vec3, pp: PropertyParams) -> wp.vec3:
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
        return clamp01(rgb * (pp.ambient + pp.diffuse))
    light = pp.light
    if pp.headlight != 0:
        light = view
    h = wp.normalize(light + view)
    ndl = wp.abs(wp.dot(n, light))
    ndh = wp.abs(wp.dot(n, h))
    spec = pp.specular * wp.pow(ndh, pp.specular_power)
    return clamp01(rgb * (pp.ambient + pp.diffuse * ndl) + wp.vec3(spec, spec, spec))


@wp.func
def brackets(fa: float, fb: float) -> bool:
    """fa * fb <= 0, by signs: the product underflows to 0 for tiny values and overflows at ±1e38."""
    return (fa <= 0.0 and fb >= 0.0) or (fa >= 0.0 and fb <= 0.0)


@wp.func
def nearest_crossing(a: float, b: float, pp: PropertyParams) -> int:
    """Index of the isovalue crossed first between samples a and b, or -1."""
    best = float(2.0)
    found = int(-1)
    for q in range(pp.n_iso):
        iso = pp.isovalues[q]
        if a != b and brackets(a - iso, b - iso):
            f = (0.5 * iso - 0.5 * a) / (0.5 * b - 0.5 * a)
            if f < best:
                best = f
                found = q
    return found


@wp.func
def mapped_rgba(v: float, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
    """One value through the table as premultiplied RGBA (the projections' pixel)."""
    rgba = lut_rgba(lut, v, pp.lut_lo, pp.lut_scale)
    a = wp.clamp(rgba[3], 0.0, 1.0)
    return wp.vec4(rgba[0] * a, rgba[1] * a, rgba[2] * a, a)

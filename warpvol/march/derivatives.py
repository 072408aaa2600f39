"""The derivatives of the sampling building blocks (:mod:`warpvol.march.sampling`), for the
adjoint skeleton (:mod:`warpvol.march.adjoint`) and the modes' adjoint functions.

Each is the exact derivative of the float32 function it belongs to, located through the same
cell (:func:`~warpvol.march.sampling.trilinear_cell`) or table segment, so a gradient and its
forward agree on which voxels and entries a sample reads.
"""

# No ``from __future__ import annotations``: Warp reads the annotations of the functions.

import warp as wp

from .sampling import trilinear_cell


@wp.func
def trilinear_gradient(vol: wp.array3d(dtype=wp.float32), p: wp.vec3) -> wp.vec3:
    """The exact derivative of :func:`~warpvol.march.sampling.trilinear` at p, index units
    (0 on an axis where p lies outside the grid and the value is clamped)."""
    nz = vol.shape[0]
    ny = vol.shape[1]
    nx = vol.shape[2]
    ix, iy, iz, jx, jy, jz, fx, fy, fz = trilinear_cell(nz, ny, nx, p)
    v000 = vol[iz, iy, ix]
    v001 = vol[iz, iy, jx]
    v010 = vol[iz, jy, ix]
    v011 = vol[iz, jy, jx]
    v100 = vol[jz, iy, ix]
    v101 = vol[jz, iy, jx]
    v110 = vol[jz, jy, ix]
    v111 = vol[jz, jy, jx]
    gx = ((1.0 - fy) * (1.0 - fz) * (v001 - v000) + fy * (1.0 - fz) * (v011 - v010)
          + (1.0 - fy) * fz * (v101 - v100) + fy * fz * (v111 - v110))
    gy = ((1.0 - fx) * (1.0 - fz) * (v010 - v000) + fx * (1.0 - fz) * (v011 - v001)
          + (1.0 - fx) * fz * (v110 - v100) + fx * fz * (v111 - v101))
    gz = ((1.0 - fx) * (1.0 - fy) * (v100 - v000) + fx * (1.0 - fy) * (v101 - v001)
          + (1.0 - fx) * fy * (v110 - v010) + fx * fy * (v111 - v011))
    if p[0] < 0.0 or p[0] > float(nx - 1):
        gx = 0.0
    if p[1] < 0.0 or p[1] > float(ny - 1):
        gy = 0.0
    if p[2] < 0.0 or p[2] > float(nz - 1):
        gz = 0.0
    return wp.vec3(gx, gy, gz)


@wp.func
def scatter_trilinear(grad: wp.array3d(dtype=wp.float32), p: wp.vec3, w: float):
    """grad[voxel] += w * (the voxel's trilinear weight at p): the adjoint of one sample."""
    ix, iy, iz, jx, jy, jz, fx, fy, fz = trilinear_cell(grad.shape[0], grad.shape[1], grad.shape[2], p)
    gx = 1.0 - fx
    gy = 1.0 - fy
    gz = 1.0 - fz
    wp.atomic_add(grad, iz, iy, ix, w * gx * gy * gz)
    wp.atomic_add(grad, iz, iy, jx, w * fx * gy * gz)
    wp.atomic_add(grad, iz, jy, ix, w * gx * fy * gz)
    wp.atomic_add(grad, iz, jy, jx, w * fx * fy * gz)
    wp.atomic_add(grad, jz, iy, ix, w * gx * gy * fz)
    wp.atomic_add(grad, jz, iy, jx, w * fx * gy * fz)
    wp.atomic_add(grad, jz, jy, ix, w * gx * fy * fz)
    wp.atomic_add(grad, jz, jy, jx, w * fx * fy * fz)


@wp.func
def lut_slope(lut: wp.array(dtype=wp.vec4), v: float, lo: float, scale: float) -> wp.vec4:
    """d(lut_rgba)/dv: the slope of the table segment holding v (0 where v is clamped)."""
    n = lut.shape[0]
    u = (v - lo) * scale
    if u <= 0.0 or u >= float(n - 1):
        return wp.vec4(0.0)
    i0 = wp.min(int(u), n - 2)
    return (lut[i0 + 1] - lut[i0]) * scale


@wp.func
def lut_scatter(grad_lut: wp.array(dtype=wp.vec4), v: float, lo: float, scale: float, g: wp.vec4):
    """grad_lut[entry] += g * (the entry's interpolation weight at v): the adjoint of lut_rgba."""
    n = grad_lut.shape[0]
    d = v - lo
    u = d * scale
    if wp.isinf(d):
        u = v * scale - lo * scale
    x = wp.clamp(u, 0.0, float(n - 1))
    i0 = wp.min(int(x), n - 1)
    i1 = wp.min(i0 + 1, n - 1)
    f = x - float(i0)
    wp.atomic_add(grad_lut, i0, g * (1.0 - f))
    if f > 0.0:
        wp.atomic_add(grad_lut, i1, g * f)

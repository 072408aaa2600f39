"""The DRR kernels: the forward line integral and its hand-written adjoint.

Both march the same lattice (``tau_k = k * step`` mm from the source, or from the source plane
for a parallel beam, up to the ray's detector pixel) through the same float32 sample positions,
so the adjoint is the exact derivative of the forward's discrete sum (up to float32 rounding),
not of some other discretisation. The sum is linear in the samples, so nothing of the forward has to be stored:
the backward re-marches each ray and accumulates, per pixel,

* into ``grad_volume`` the trilinear weights of every sample times ``dL/dI * step`` (a scatter,
  ``wp.atomic_add``: memory O(volume)), and
* ``dL/dt = sum_k dL/dI * step * grad mu(x_k)`` and ``dL/dR = sum_k dL/dI * step *
  grad mu(x_k) ⊗ c_k`` (``c_k``: the sample in camera coordinates about the pivot; ``x_k = R c_k
  + t``) into 12 float64 numbers per view: memory O(views).

No ``wp.Tape``: Warp's tape does not replay dynamic loops (Warp's differentiability guide,
"Dynamic loops"), and the march is one. Kernels are generated per (skipping, output, which
gradients) and cached.
"""

# No ``from __future__ import annotations``: Warp reads the annotations of the closures below.

import warp as wp

from ..march.rays import slab
from ..march.sampling import trilinear, trilinear_cell
from ..march.skipping import BlockMaps, block_of, exit_steps, jump_steps, occupied_range, reciprocal_step


@wp.struct
class DetectorParams:
    """One view: the pose (camera → world), the detector and the volume's index map, float64."""

    R: wp.mat33d
    t: wp.vec3d
    pivot: wp.float64
    sdd: wp.float64
    delx: wp.float64
    dely: wp.float64
    x0: wp.float64
    y0: wp.float64
    width: int
    height: int
    parallel: int
    w2i: wp.mat33d  # world → index, linear part
    grad_w: wp.mat33  # index-space gradient → world-space gradient (w2i transposed)
    origin: wp.vec3d
    box_lo: wp.vec3d
    box_hi: wp.vec3d
    step: wp.float64  # mm
    max_samples: int


@wp.func
def drr_ray(r: int, c: int, dp: DetectorParams):
    """(p0, dstep, n, c0, cstep): index-space first sample and step, sample count, and the same
    two in camera coordinates about the pivot (float32). The samples lie between the ray's start
    (the source, or the source plane for a parallel beam) and its detector pixel, inside the box
    of voxel centres: the forward and the adjoint both march this lattice."""
    half = wp.float64(0.5)
    u = (wp.float64(c) + half - wp.float64(dp.width) * half) * dp.delx + dp.x0
    v = (wp.float64(r) + half - wp.float64(dp.height) * half) * dp.dely + dp.y0
    oc = wp.vec3d(wp.float64(0.0), wp.float64(0.0), -dp.pivot)
    dc = wp.normalize(wp.vec3d(u, v, dp.sdd))
    t_detector = wp.length(wp.vec3d(u, v, dp.sdd))  # the ray ends at its pixel (a detector inside the volume)
    if dp.parallel != 0:
        oc = wp.vec3d(u, v, -dp.pivot)
        dc = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))
        t_detector = dp.sdd
    o = dp.R * oc + dp.t
    d = dp.R * dc
    oi = dp.w2i * (o - dp.origin)
    di = dp.w2i * d
    t = wp.vec2d(wp.float64(0.0), t_detector)
    t = slab(oi[0], di[0], dp.box_lo[0], dp.box_hi[0], t)
    t = slab(oi[1], di[1], dp.box_lo[1], dp.box_hi[1], t)
    t = slab(oi[2], di[2], dp.box_lo[2], dp.box_hi[2], t)
    n = int(0)
    p0 = wp.vec3(0.0)
    dstep = wp.vec3(0.0)
    c0 = wp.vec3(0.0)
    cstep = wp.vec3(0.0)
    if t[0] <= t[1]:
        k0 = wp.ceil(t[0] / dp.step)
        k1 = wp.floor(t[1] / dp.step)
        if k1 >= k0:
            n = int(wp.min(k1 - k0 + wp.float64(1.0), wp.float64(dp.max_samples)))
            ts = k0 * dp.step
            p0 = wp.vec3(oi + di * ts)
            dstep = wp.vec3(di * dp.step)
            c0 = wp.vec3(oc + dc * ts)
            cstep = wp.vec3(dc * dp.step)
    return p0, dstep, n, c0, cstep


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


_FORWARD: dict = {}
_BACKWARD: dict = {}


def forward_kernel(skipping: bool, transmission: bool):
    """The forward kernel: out[k, r, c] = step * sum of mu over the ray's lattice samples
    (``transmission``: exp of minus that)."""
    key = (skipping, transmission)
    if key not in _FORWARD:
        _FORWARD[key] = _make_forward(skipping, transmission)
    return _FORWARD[key]


def backward_kernel(skipping: bool, transmission: bool, wrt_volume: bool, wrt_pose: bool):
    """The adjoint kernel for the gradients asked for. A volume gradient needs every sample
    (air voxels get gradient too), so ``skipping`` must be False with ``wrt_volume``."""
    if skipping and wrt_volume:
        raise ValueError("the volume gradient reaches voxels in empty blocks: march it without skipping")
    key = (skipping, transmission, wrt_volume, wrt_pose)
    if key not in _BACKWARD:
        _BACKWARD[key] = _make_backward(*key)
    return _BACKWARD[key]


def _make_forward(skipping, transmission):
    @wp.kernel(enable_backward=False, module="unique")
    def drr_forward(vol: wp.array3d(dtype=wp.float32), views: wp.array(dtype=DetectorParams), maps: BlockMaps,
                    out: wp.array3d(dtype=wp.float32)):
        k, r, c = wp.tid()
        dp = views[k]
        p0, dstep, n, c0, cstep = drr_ray(r, c, dp)
        # Only the samples in the box of the blocks where mu is not 0: the others add exactly 0.
        inv = reciprocal_step(dstep)
        span = occupied_range(p0, dstep, inv, n, maps.occ_box, maps.block_size, maps.nblocks)
        acc = float(0.0)
        i = span[0]
        n = span[1]
        next_lookup = int(0)
        while i < n:
            p = p0 + dstep * float(i)
            if wp.static(skipping):
                if i >= next_lookup:
                    blk = block_of(p, maps.block_size, maps.inv_block, maps.nblocks)
                    dist = int(maps.map[blk[2], blk[1], blk[0]])
                    if dist != 0:
                        i = i + jump_steps(p, inv, blk, dist, maps.block_size)
                        continue
                    next_lookup = i + exit_steps(p, inv, blk, maps.block_size)
            acc += trilinear(vol, p)
            i += 1
        line = acc * float(dp.step)
        if wp.static(transmission):
            out[k, r, c] = wp.exp(-line)
        else:
            out[k, r, c] = line

    return drr_forward


def _make_backward(skipping, transmission, wrt_volume, wrt_pose):
    @wp.kernel(enable_backward=False, module="unique")
    def drr_backward(vol: wp.array3d(dtype=wp.float32), views: wp.array(dtype=DetectorParams), maps: BlockMaps,
                     out: wp.array3d(dtype=wp.float32), grad_out: wp.array3d(dtype=wp.float32),
                     grad_volume: wp.array3d(dtype=wp.float32), grad_pose: wp.array2d(dtype=wp.float64)):
        k, r, c = wp.tid()
        dp = views[k]
        a = grad_out[k, r, c]
        if wp.static(transmission):
            a = -a * out[k, r, c]  # d exp(-I) / dI = -exp(-I)
        if a == 0.0:
            return  # no gradient flows through this pixel: no march
        a = a * float(dp.step)
        p0, dstep, n, c0, cstep = drr_ray(r, c, dp)
        gt = wp.vec3(0.0)
        gR = wp.mat33(0.0)
        i = int(0)
        inv = reciprocal_step(dstep)
        if wp.static(not wrt_volume):  # mu's gradient is 0 outside the box of its non-zero blocks
            span = occupied_range(p0, dstep, inv, n, maps.occ_box, maps.block_size, maps.nblocks)
            i = span[0]
            n = span[1]
        next_lookup = int(0)
        while i < n:
            p = p0 + dstep * float(i)
            if wp.static(skipping):
                if i >= next_lookup:
                    blk = block_of(p, maps.block_size, maps.inv_block, maps.nblocks)
                    dist = int(maps.map[blk[2], blk[1], blk[0]])
                    if dist != 0:
                        i = i + jump_steps(p, inv, blk, dist, maps.block_size)
                        continue
                    next_lookup = i + exit_steps(p, inv, blk, maps.block_size)
            if wp.static(wrt_volume):
                scatter_trilinear(grad_volume, p, a)
            if wp.static(wrt_pose):
                gw = dp.grad_w * trilinear_gradient(vol, p)
                gt += gw
                gR += wp.outer(gw, c0 + cstep * float(i))
            i += 1
        if wp.static(wrt_pose):
            for q in range(3):
                for s in range(3):
                    wp.atomic_add(grad_pose, k, 3 * q + s, wp.float64(a * gR[q, s]))
                wp.atomic_add(grad_pose, k, 9 + q, wp.float64(a * gt[q]))

    return drr_backward

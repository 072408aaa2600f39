"""The adjoint of composite DVR: one kernel re-marches each ray and inverts the blend.

The forward (:mod:`warpvol.modes.composite`) composites front to back,
``C_{i+1} = C_i + T_i a_i rgb_i``, ``A_{i+1} = A_i + T_i a_i`` with ``T_i = 1 - A_i`` and
``a_i = 1 - (1 - alpha_i) ** e`` (``e = step / opacity_unit_distance``). A running product, so a
``wp.Tape`` over the march would be wrong (Warp does not replay dynamic loops). Instead, with
the forward's final ``(C, A)`` per pixel known, the adjoint walks the same lattice front to back
again, keeping the prefix ``(C_{i+1}, A_{i+1})`` with the forward's own float32 operations, so
the suffix behind sample ``i`` is ``S_i = C - C_{i+1}`` (DiffDVR's inversion, Weiss & Westermann
2021, run forwards). Per sample, in O(1) memory per pixel:

* ``dC/d rgb_i = T_i a_i``;
* ``dC/d a_i = T_i rgb_i - S_i / (1 - a_i)``, ``dA/d a_i = T_i - (A - A_{i+1}) / (1 - a_i)``;
  times ``da/dalpha = e (1 - a_i) / (1 - alpha_i)`` this is free of the division by
  ``1 - a_i``: ``dL/dalpha_i = e / (1 - alpha_i) * ((1 - a_i) T_i (g_C . rgb_i + g_A) -
  (g_C . S_i + g_A (A - A_{i+1})))``. At ``alpha_i = 0`` (a transparent entry) this is the
  one-sided derivative towards opacity, so a transparent control point can become visible; at
  ``alpha_i >= 1`` the forward clamps and the derivative is 0.

Then ``dL/d(rgb, alpha)_i`` goes to the two table entries of the sample (weights ``1 - f`` and
``f``), to the voxels through the table's slope times the trilinear weights, and to the pose
through the slope times the trilinear gradient. Memory: the table gradient (4096 vec4), the
volume gradient, 6 float64; nothing per sample.
"""

# No ``from __future__ import annotations``: Warp reads the annotations of the closures below.

import warp as wp

from ..drr.kernels import scatter_trilinear, trilinear_gradient
from ..march.kernel import _sampling
from ..march.params import PropertyParams, RayParams
from ..march.rays import ray_setup
from ..march.sampling import corrected_alpha, lut_rgba
from ..march.skipping import block_of, exit_steps, occupied_range, reciprocal_step
from ..modes.registry import SKIP_MODES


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


_KERNELS: dict = {}


def adjoint_kernel(interpolation: str, skip: str, early_termination: bool, wrt_tf: bool, wrt_volume: bool,
                   wrt_pose: bool):
    """The composite adjoint for one configuration (cached). ``skip`` other than ``"none"`` is
    only for a pose-only gradient: table and voxel gradients reach samples in empty blocks."""
    if skip != "none" and (wrt_tf or wrt_volume):
        raise ValueError("table and voxel gradients reach samples in empty blocks: march them with skip='none'")
    if interpolation != "exact" and (wrt_volume or wrt_pose):
        raise ValueError("voxel and pose gradients need the exact (float32 trilinear) path")
    key = (interpolation, skip, early_termination, wrt_tf, wrt_volume, wrt_pose)
    if key not in _KERNELS:
        _KERNELS[key] = _make(*key)
    return _KERNELS[key]


def _make(interpolation, skip, early_termination, wrt_tf, wrt_volume, wrt_pose):
    from ..march.config import RenderConfig  # noqa: PLC0415

    cfg = RenderConfig(blending="composite", interpolation=interpolation, skip=skip,
                       early_termination=early_termination)
    parts = _sampling(cfg)
    VolT, value = parts.VolT, parts.value
    skip_mode = SKIP_MODES[skip]
    MapsT = skip_mode.maps
    skipping = skip_mode.build is not None
    sf = skip_mode.build(cfg) if skipping else None
    slope_needed = wrt_volume or wrt_pose

    @wp.kernel(enable_backward=False, module="unique")
    def composite_adjoint(vol: VolT, rp: RayParams, pp: PropertyParams, maps: MapsT, lut: wp.array(dtype=wp.vec4),
                          image: wp.array2d(dtype=wp.vec4), grad_image: wp.array2d(dtype=wp.vec4),
                          grad_lut: wp.array(dtype=wp.vec4), grad_volume: wp.array3d(dtype=wp.float32),
                          grad_pose: wp.array(dtype=wp.float64)):
        r, c = wp.tid()
        g = grad_image[r, c]
        if g[0] == 0.0 and g[1] == 0.0 and g[2] == 0.0 and g[3] == 0.0:
            return  # no gradient flows through this pixel: no march
        gC = wp.vec3(g[0], g[1], g[2])
        gA = g[3]
        final = image[r, c]
        Cf = wp.vec3(final[0], final[1], final[2])
        Af = final[3]
        p0, dstep, n, view, t_first = ray_setup(r, c, rp, wp.float64(0.0))
        e = pp.opacity_exponent
        acc = wp.vec3(0.0)
        alpha = float(0.0)
        g_omega = wp.vec3(0.0)
        g_t = wp.vec3(0.0)
        # The sample's offset from the eye in world mm (rigid with the camera): for the rotation.
        plane = rp.corner + rp.du * (wp.float64(c) + wp.float64(0.5)) + rp.dv * (wp.float64(r) + wp.float64(0.5))
        dworld = rp.forward
        base = plane
        if rp.parallel == 0:
            dworld = wp.normalize(plane)
            base = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
        ctx = int(0)
        inv = wp.vec3(0.0)
        next_lookup = int(0)
        i = int(0)
        if wp.static(skipping):  # the forward's jumps, and its start and end at the occupied box
            ctx = wp.static(sf.setup)(maps, dstep)
            inv = reciprocal_step(dstep)
            span = occupied_range(p0, dstep, inv, n, maps.occ_box, maps.block_size, maps.nblocks)
            i = span[0]
            n = span[1]
        while i < n:
            p = p0 + dstep * float(i)
            if wp.static(skipping):
                if i >= next_lookup:
                    blk = block_of(p, maps.block_size, maps.inv_block, maps.nblocks)
                    jump = wp.static(sf.lookup)(maps, p, dstep, inv, blk, ctx)
                    if jump == 0:
                        next_lookup = i + exit_steps(p, inv, blk, maps.block_size)
                    else:
                        i = i + jump
                        continue
            v = value(vol, p, pp)
            rgba = lut_rgba(lut, v, pp.lut_lo, pp.lut_scale)
            a = corrected_alpha(rgba[3], e)
            rgb = wp.vec3(rgba[0], rgba[1], rgba[2])
            T = 1.0 - alpha
            if a > 0.0:  # the forward's own operations: the prefix matches it bit for bit
                w = (1.0 - alpha) * a
                acc = acc + rgb * w
                alpha = alpha + w
            S = Cf - acc
            SA = Af - alpha
            q = float(0.0)
            if rgba[3] < 1.0:
                q = e / (1.0 - wp.max(rgba[3], 0.0))
            d_alpha = q * ((1.0 - a) * T * (wp.dot(gC, rgb) + gA) - (wp.dot(gC, S) + gA * SA))
            d_rgb = gC * (T * a)
            d_rgba = wp.vec4(d_rgb[0], d_rgb[1], d_rgb[2], d_alpha)
            if wp.static(wrt_tf):
                lut_scatter(grad_lut, v, pp.lut_lo, pp.lut_scale, d_rgba)
            if wp.static(slope_needed):
                dv = wp.dot(d_rgba, lut_slope(lut, v, pp.lut_lo, pp.lut_scale))
                if wp.static(wrt_volume):
                    if dv != 0.0:
                        scatter_trilinear(grad_volume, p, dv)
                if wp.static(wrt_pose):
                    gw = pp.grad_w * trilinear_gradient(vol, p) * dv  # dL/dx, world, per mm
                    tau = t_first + wp.float64(i) * rp.step
                    rel = wp.vec3(base + dworld * tau)
                    g_t += gw
                    g_omega += wp.cross(rel, gw)
            if wp.static(early_termination):
                if alpha >= pp.ert:
                    break  # where the forward stopped: the gradient of the image it made
            i += 1
        if wp.static(wrt_pose):
            for q3 in range(3):
                wp.atomic_add(grad_pose, q3, wp.float64(g_omega[q3]))
                wp.atomic_add(grad_pose, 3 + q3, wp.float64(g_t[q3]))

    return composite_adjoint

"""Ray set-up: clip to the index box and place the sample lattice (float64, per pixel)."""

from __future__ import annotations

import warp as wp

from .params import RayParams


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
def ray_world(r: int, c: int, rp: RayParams):
    """World origin, unit world direction and the unclipped parameter interval of pixel (r, c)."""
    plane = rp.corner + rp.du * (wp.float64(c) + wp.float64(0.5)) + rp.dv * (wp.float64(r) + wp.float64(0.5))
    o = rp.eye
    d = rp.forward
    t = wp.vec2d(wp.float64(0.0), wp.float64(1.0e300))
    if rp.parallel != 0:
        o = rp.eye + plane
        t = wp.vec2d(wp.float64(-1.0e300), wp.float64(1.0e300))
    else:
        d = wp.normalize(plane)
    return o, d, t


@wp.func
def ray_lattice(o: wp.vec3d, d: wp.vec3d, t: wp.vec2d, rp: RayParams, jitter: wp.float64):
    """Clip ``t`` to the index box and place the lattice: (p0, dstep, n_samples, view, t_first)."""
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


@wp.func
def ray_setup(r: int, c: int, rp: RayParams, jitter: wp.float64):
    """Index-space first sample, step vector and sample count for pixel (r, c).

    Returns (p0, dstep, n_samples, view, t_first): view is the unit world direction towards the
    eye, t_first the ray parameter (mm) of the first sample. (Clip planes and the crop box narrow
    ``t`` between the two halves: :mod:`warpvol.march.clip`.)
    """
    o, d, t = ray_world(r, c, rp)
    return ray_lattice(o, d, t, rp, jitter)

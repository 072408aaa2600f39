"""Ray set-up: clip to the index box and place the sample lattice (float64, per pixel)."""

from __future__ import annotations

import warp as wp

from .interval import clip_interval
from .params import RayParams


@wp.func
def pixel_plane(r: int, c: int, rp: RayParams) -> wp.vec3d:
    """Pixel (r, c)'s centre on the image plane, relative to the eye (world mm): a perspective
    ray's direction, a parallel ray's offset from the eye."""
    return rp.corner + rp.du * (wp.float64(c) + wp.float64(0.5)) + rp.dv * (wp.float64(r) + wp.float64(0.5))


@wp.func
def ray_world(r: int, c: int, rp: RayParams):
    """World origin, unit world direction and the unclipped parameter interval of pixel (r, c)."""
    plane = pixel_plane(r, c, rp)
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
def lattice(o: wp.vec3d, d: wp.vec3d, t: wp.vec2d, w2i: wp.mat33d, origin: wp.vec3d, box_lo: wp.vec3d,
            box_hi: wp.vec3d, step: wp.float64, max_samples: int, jitter: wp.float64):
    """Clip ``t`` to the index box and place the lattice ``tau_k = (k + jitter) * step``, k integer,
    on world ray ``o + tau d``: (p0, dstep, n_samples, view, t_first). Every ray kind (a camera's,
    :func:`ray_setup`; a detector's, :mod:`warpvol.march.detector`) places its samples here."""
    oi = w2i * (o - origin)
    di = w2i * d
    t = clip_interval(oi[0], di[0], box_lo[0], box_hi[0], t)
    t = clip_interval(oi[1], di[1], box_lo[1], box_hi[1], t)
    t = clip_interval(oi[2], di[2], box_lo[2], box_hi[2], t)
    n = int(0)
    p0 = wp.vec3(0.0)
    dstep = wp.vec3(0.0)
    ts = wp.float64(0.0)
    if t[0] <= t[1]:
        k0 = wp.ceil(t[0] / step - jitter)
        k1 = wp.floor(t[1] / step - jitter)
        if k1 >= k0:
            n = int(wp.min(k1 - k0 + wp.float64(1.0), wp.float64(max_samples)))
            ts = (k0 + jitter) * step
            p0 = wp.vec3(oi + di * ts)
            dstep = wp.vec3(di * step)
    view = -wp.vec3(d)
    return p0, dstep, n, view, ts


@wp.func
def ray_lattice(o: wp.vec3d, d: wp.vec3d, t: wp.vec2d, rp: RayParams, jitter: wp.float64):
    """Clip ``t`` to the index box and place the lattice: (p0, dstep, n_samples, view, t_first)."""
    return lattice(o, d, t, rp.w2i, rp.origin, rp.box_lo, rp.box_hi, rp.step, rp.max_samples, jitter)


@wp.func
def ray_setup(r: int, c: int, rp: RayParams, jitter: wp.float64):
    """Index-space first sample, step vector and sample count for pixel (r, c).

    Returns (p0, dstep, n_samples, view, t_first): view is the unit world direction towards the
    eye, t_first the ray parameter (mm) of the first sample. (Clip planes and the crop box narrow
    ``t`` between the two halves: :mod:`warpvol.march.clip`.)
    """
    o, d, t = ray_world(r, c, rp)
    return ray_lattice(o, d, t, rp, jitter)

"""Clip planes and the crop box in the kernel: the ray's interval narrowed before the march.

A plane keeps ``dot(n, x) + w >= 0``: along the ray ``x = o + t d`` that is one half-line of
``t``. The crop box is a slab test in the box's own frame (``M (x - c)`` within ``±h``). Both
only shrink ``[t0, t1]``, the interval :func:`warpvol.march.rays.ray_lattice` then clips to the
index box and fills with lattice samples: what is cut away is never sampled, and the lattice
(anchored at the eye) is unchanged, so skipping and jitter work as without clipping.

:func:`clipped_setup` is generated per configuration with the plane count fixed
(``wp.static``), so a kernel without planes or a box holds none of this code.
"""

# No ``from __future__ import annotations``: Warp reads the annotations.

from functools import lru_cache

import warp as wp

from .detector import DetectorParams, detector_lattice, detector_world
from .interval import clip_interval
from .mesh import mesh_hit
from .params import RayParams
from .rays import ray_lattice, ray_world


@wp.func
def half_space(o: wp.vec3d, d: wp.vec3d, row: wp.vec4d, t: wp.vec2d) -> wp.vec2d:
    """``t`` narrowed to where ``dot(n, o + t d) + w >= 0``; a ray parallel to the plane is in or out."""
    n = wp.vec3d(row[0], row[1], row[2])
    s0 = wp.dot(n, o) + row[3]
    dn = wp.dot(n, d)
    if dn == wp.float64(0.0):
        if s0 < wp.float64(0.0):
            return wp.vec2d(wp.float64(1.0), wp.float64(0.0))
        return t
    tc = -s0 / dn
    if dn > wp.float64(0.0):
        return wp.vec2d(wp.max(t[0], tc), t[1])
    return wp.vec2d(t[0], wp.min(t[1], tc))


@wp.func
def crop(o: wp.vec3d, d: wp.vec3d, m: wp.mat33d, c: wp.vec3d, h: wp.vec3d, t: wp.vec2d) -> wp.vec2d:
    ob = m * (o - c)
    db = m * d
    t = clip_interval(ob[0], db[0], -h[0], h[0], t)
    t = clip_interval(ob[1], db[1], -h[1], h[1], t)
    return clip_interval(ob[2], db[2], -h[2], h[2], t)


@lru_cache(maxsize=None)  # one per (planes, box, meshes, rays) of the RenderConfigs built: a handful
def clipped_setup(n_planes: int, box: bool, meshes: bool = False, rays: str = "camera"):
    """``ray_setup`` with ``n_planes`` planes and (if ``box``) the crop box cut out of each ray; with
    ``meshes`` the ray also ends at the nearest mesh hit and the setup returns two more values, the
    hit's shaded RGBA (what the volume's pixel is composited over) and where the ray ends (for the
    sort-last slab that owns the hit, march/slab.py). ``rays="detector"``: the same cut of a
    detector's rays (:mod:`warpvol.march.detector`, no meshes)."""
    if rays == "detector":
        if meshes:
            raise ValueError("detector rays (DRRs) have no meshes")
        ParamsT, world, place = DetectorParams, detector_world, detector_lattice
    else:
        ParamsT, world, place = RayParams, ray_world, ray_lattice

    @wp.func
    def cut(o: wp.vec3d, d: wp.vec3d, t: wp.vec2d, rp: ParamsT) -> wp.vec2d:
        for q in range(wp.static(n_planes)):
            t = half_space(o, d, rp.clip_planes[q], t)
        if wp.static(box):
            t = crop(o, d, rp.box_m, rp.box_c, rp.box_h, t)
        return t

    if meshes:
        @wp.func
        def setup(r: int, c: int, rp: RayParams, jitter: wp.float64):
            o, d, t = ray_world(r, c, rp)
            t, under = wp.static(mesh_hit())(o, d, rp, cut(o, d, t, rp))
            p0, dstep, n, view, ts = ray_lattice(o, d, t, rp, jitter)
            return p0, dstep, n, view, ts, under, t[1]
    else:
        @wp.func
        def setup(r: int, c: int, rp: ParamsT, jitter: wp.float64):
            o, d, t = wp.static(world)(r, c, rp)
            return wp.static(place)(o, d, cut(o, d, t, rp), rp, jitter)

    return setup

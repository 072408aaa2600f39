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

import numpy as np
import warp as wp

from ..clip import MAX_CLIP_PLANES
from .interval import clip_interval

Planes = wp.types.matrix(shape=(MAX_CLIP_PLANES, 4), dtype=wp.float64)


#: The ray parameters' clip fields (:class:`warpvol.march.params.RayParams` takes them in; a nested
#: struct would break ``RayParams.numpy_value()``, which graph replays write rays with).
CLIP_FIELDS = {
    "clip_planes": Planes,  # row q: (nx, ny, nz, w), kept where dot(n, x) + w >= 0
    "box_m": wp.mat33d,  # world → box frame (rows: the box axes)
    "box_c": wp.vec3d,  # box centre, world mm
    "box_h": wp.vec3d,  # half sizes, mm
}


def fill_clip(rp, planes, box, meshes=None) -> None:
    """Write ``planes`` (ClipPlane tuple), ``box`` (CropBox or None) and ``meshes`` (a
    :class:`~warpvol.march.mesh.DeviceMeshes` or None) into the ray parameters ``rp``."""
    rows = np.zeros((MAX_CLIP_PLANES, 4))
    for q, plane in enumerate(planes):
        n = np.asarray(plane.normal)
        rows[q, :3], rows[q, 3] = n, -float(n @ np.asarray(plane.point))
    rp.clip_planes = Planes(*map(float, rows.reshape(-1)))
    if box is not None:
        rp.box_m = wp.mat33d(*map(float, np.asarray(box.axes).reshape(-1)))
        rp.box_c = wp.vec3d(*box.center)
        rp.box_h = wp.vec3d(*box.half_size)
    if meshes is not None:
        meshes.fill(rp)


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


@lru_cache(maxsize=None)  # one per (planes, box, meshes) of the RenderConfigs built: a handful
def clipped_setup(n_planes: int, box: bool, meshes: bool = False):
    """``ray_setup`` with ``n_planes`` planes and (if ``box``) the crop box cut out of each ray; with
    ``meshes`` the ray also ends at the nearest mesh hit and the setup returns a sixth value, the
    hit's shaded RGBA (what the volume's pixel is composited over)."""
    from .mesh import mesh_hit  # noqa: PLC0415
    from .params import RayParams  # noqa: PLC0415  (params takes in CLIP_FIELDS: imported after it)
    from .rays import ray_lattice, ray_world  # noqa: PLC0415

    @wp.func
    def cut(o: wp.vec3d, d: wp.vec3d, t: wp.vec2d, rp: RayParams) -> wp.vec2d:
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
            return p0, dstep, n, view, ts, under
    else:
        @wp.func
        def setup(r: int, c: int, rp: RayParams, jitter: wp.float64):
            o, d, t = ray_world(r, c, rp)
            return ray_lattice(o, d, cut(o, d, t, rp), rp, jitter)

    return setup

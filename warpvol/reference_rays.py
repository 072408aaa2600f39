"""The NumPy reference's rays (:mod:`warpvol.reference`): every pixel's ray clipped, in float64,
to the box of the voxel centres by its own slab test, by the settings' clip planes and crop box
(world space), and at the nearest mesh triangle (brute force, Möller–Trumbore; shaded two-sided
Blinn-Phong, as the march shades its samples), then laid on the
sample lattice ``(k + jitter) * step`` from the eye. None of the kernels' code is used.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .conventions import index_box
from .volume import Volume

__all__ = ["clip_rays", "clip_to_scene", "mesh_hits", "ray_samples"]


def clip_to_scene(origins, dirs, t0, t1, planes=(), box=None):
    """``[t0, t1]`` (H, W) narrowed by clip planes and a crop box, in world space, float64.

    A plane keeps ``dot(x - point, normal) >= 0``; the box keeps ``|axes (x - center)| <= half_size``
    on each of its axes. Returns ``(t0, t1, empty)``, ``empty`` where nothing is left.
    """
    t0, t1 = np.array(t0, dtype=np.float64), np.array(t1, dtype=np.float64)
    empty = np.zeros(t0.shape, dtype=bool)

    def keep(s0, ds, lo, hi):  # lo <= s0 + t ds <= hi
        zero = ds == 0.0
        nonlocal t0, t1, empty
        empty |= zero & ((s0 < lo) | (s0 > hi))
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - s0) / ds, (hi - s0) / ds
        t0 = np.where(zero, t0, np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(zero, t1, np.minimum(t1, np.maximum(ta, tb)))

    for plane in planes:
        n = np.asarray(plane.normal)
        keep((origins - np.asarray(plane.point)) @ n, dirs @ n, 0.0, np.inf)
    if box is not None:
        for axis, h in zip(np.asarray(box.axes), box.half_size):
            keep((origins - np.asarray(box.center)) @ axis, dirs @ axis, -h, h)
    return t0, t1, empty | (t0 > t1)


def mesh_hits(origins, dirs, meshes, parallel: bool, lighting):
    """Each ray's nearest triangle of ``meshes`` (float64 Möller–Trumbore, every triangle) and its colour.

    Perspective rays start at the eye (``t > 0``); parallel rays see the whole line. Returns
    ``(t, rgba)``: the hit distance (H, W), inf where the ray misses, and the hit's opaque
    two-sided Blinn-Phong colour (H, W, 4) with vertex normals interpolated (0 where it misses).
    """
    shape = origins.shape[:-1]
    o, d = origins.reshape(-1, 3), dirs.reshape(-1, 3)
    best = np.full(len(o), np.inf)
    normal, rgb, mat = np.zeros((len(o), 3)), np.zeros((len(o), 3)), np.zeros((len(o), 4))
    for m in meshes:
        for lo in range(0, m.n_faces, 512):
            f = m.faces[lo:lo + 512]
            p0, p1, p2 = (m.points[f[:, k]][None] for k in range(3))
            e1, e2 = p1 - p0, p2 - p0
            pv = np.cross(d[:, None], e2)
            det = np.sum(e1 * pv, axis=-1)
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / det
                tv = o[:, None] - p0
                u = np.sum(tv * pv, axis=-1) * inv
                qv = np.cross(tv, e1)
                v = np.sum(d[:, None] * qv, axis=-1) * inv
                t = np.sum(e2 * qv, axis=-1) * inv
            ok = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (parallel | (t > 0))
            t = np.where(ok, t, np.inf)
            k = np.argmin(t, axis=1)
            tk = t[np.arange(len(o)), k]
            closer = tk < best
            if not closer.any():
                continue
            i, fk = np.nonzero(closer)[0], k[closer]
            uk, vk = u[i, fk], v[i, fk]
            fi = f[fk]
            n = ((1 - uk - vk)[:, None] * m.normals[fi[:, 0]] + uk[:, None] * m.normals[fi[:, 1]]
                 + vk[:, None] * m.normals[fi[:, 2]])
            best[i], normal[i] = tk[closer], n / np.linalg.norm(n, axis=1, keepdims=True)
            rgb[i], mat[i] = m.color, (m.ambient, m.diffuse, m.specular, m.specular_power)
    hit = np.isfinite(best)
    light = type("MeshLight", (), {"ambient": mat[:, :1], "diffuse": mat[:, 1:2], "specular": mat[:, 2:3],
                                   "specular_power": mat[:, 3:4], "direction": lighting.direction})
    rgba = np.zeros((len(o), 4))
    rgba[:, :3] = _blinn_phong(rgb, normal, -d, light) * hit[:, None]
    rgba[:, 3] = hit
    return best.reshape(shape), rgba.reshape(shape + (4,))


def clip_rays(volume: Volume, camera: Camera, width: int, height: int, clip=((), None), t_max=None):
    """Every pixel's ray clipped to the index box (:func:`warpvol.conventions.index_box`), float64,
    by ``clip`` = ``(clip_planes, crop_box)`` (:func:`clip_to_scene`) and at ``t_max`` (H, W), a
    mesh hit.

    Returns:
        ``(oi, di, t0, t1, hit)``: index-space origin and direction per pixel (H, W, 3); the
        interval ``[t0, t1]`` (H, W) in mm along the unit world direction inside the box,
        measured from the eye (perspective, ``t >= 0``) or from the image plane (parallel, any
        ``t``), 0 where the ray misses; ``hit`` (H, W) bool where the interval is not empty.
    """
    origins, dirs = camera.rays(width, height)
    m = volume.world_to_index[:3, :3]
    oi = (origins - np.asarray(volume.origin)) @ m.T
    di = dirs @ m.T
    lo, hi = index_box(volume.dims)
    t0 = np.full((height, width), -np.inf if camera.parallel_projection else 0.0)
    t1 = np.full((height, width), np.inf)
    outside = np.zeros((height, width), dtype=bool)
    for a in range(3):  # slab test per axis; a ray parallel to a slab is in it or misses
        o, d = oi[..., a], di[..., a]
        zero = d == 0.0
        outside |= zero & ((o < lo[a]) | (o > hi[a]))
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[a] - o) / d
            tb = (hi[a] - o) / d
        t0 = np.where(zero, t0, np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(zero, t1, np.minimum(t1, np.maximum(ta, tb)))
    if clip[0] or clip[1] is not None:
        t0, t1, cut = clip_to_scene(origins, dirs, t0, t1, *clip)
        outside |= cut
    if t_max is not None:
        t1 = np.minimum(t1, t_max)
    hit = ~outside & (t0 <= t1)
    return oi, di, np.where(hit, t0, 0.0), np.where(hit, t1, 0.0), hit


def ray_samples(volume: Volume, camera: Camera, width: int, height: int, step: float, jitter=None,
                clip=((), None), t_max=None):
    """Each pixel's first sample, step vector and sample count on the lattice ``(k + j) * step``.

    Args:
        step: Sample spacing in mm.
        jitter: (H, W) lattice offsets ``j`` in [0, 1), or None for 0.
        clip: ``(clip_planes, crop_box)`` of the settings.
        t_max: (H, W) mesh hit distances the rays end at (None: no meshes).

    Returns:
        ``(p0, dstep, n, view)``: first sample (H, W, 3) and step vector (H, W, 3) in index
        space, sample count (H, W) int64, unit world vector towards the eye (H, W, 3).
    """
    oi, di, t0, t1, hit = clip_rays(volume, camera, width, height, clip, t_max)
    j = np.zeros((height, width)) if jitter is None else np.asarray(jitter, dtype=np.float64)
    k0 = np.ceil(t0 / step - j)
    k1 = np.floor(t1 / step - j)
    n = np.where(hit & (k1 >= k0), k1 - k0 + 1, 0).astype(np.int64)
    ts = np.where(n > 0, (k0 + j) * step, 0.0)
    _, dirs = camera.rays(width, height)
    return oi + di * ts[..., None], di * step, n, -dirs


def _blinn_phong(rgb, grad, view, lighting):
    """Two-sided Blinn-Phong (VTK's), clamped to [0, 1]; ambient + diffuse where grad is 0."""
    L = lighting
    g = np.linalg.norm(grad, axis=-1, keepdims=True)
    flat = g[..., 0] < 1e-12
    nrm = np.where(g > 0, grad / np.where(g > 0, g, 1.0), 0.0)
    lvec = view if L.direction is None else np.broadcast_to(np.asarray(L.direction), view.shape)
    h = lvec + view
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    ndl = np.abs(np.sum(nrm * lvec, axis=-1, keepdims=True))
    ndh = np.abs(np.sum(nrm * h, axis=-1, keepdims=True))
    lit = rgb * (L.ambient + L.diffuse * ndl) + L.specular * ndh**L.specular_power
    return np.clip(np.where(flat[..., None], rgb * (L.ambient + L.diffuse), lit), 0.0, 1.0)

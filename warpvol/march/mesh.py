"""Meshes in the kernel: each ray's nearest mesh hit caps the march, and its shaded colour lies
under the volume's pixel (:mod:`warpvol.scene.mesh` is the host side).

The query is Warp's BVH ray cast (``wp.mesh_query_ray``) from the eye (perspective) or from
behind every mesh (parallel rays, whose parameter starts at the image plane and may be negative),
in float32 world mm. The hit's colour is Blinn-Phong, two-sided, with the vertex normals
interpolated across the triangle (barycentric ``u, v`` as Warp reports them:
``p = u p0 + v p1 + (1 - u - v) p2``), the light a headlight unless the settings give a direction.
"""

# No ``from __future__ import annotations``: Warp reads the annotations.

import numpy as np
import warp as wp

from .params import RayParams


class DeviceMeshes:
    """One upload of a tuple of :class:`warpvol.Mesh` (kept alive with it); :meth:`fill` writes it into
    the ray parameters."""

    def __init__(self, meshes, lighting, device):
        pts = np.concatenate([m.points for m in meshes]).astype(np.float32)
        offsets = np.cumsum([0] + [len(m.points) for m in meshes])[:-1]
        faces = np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]).astype(np.int32).reshape(-1)
        rgb = np.concatenate([np.tile(m.color, (m.n_faces, 1)) for m in meshes]).astype(np.float32)
        mat = np.concatenate([np.tile((m.ambient, m.diffuse, m.specular, m.specular_power), (m.n_faces, 1))
                              for m in meshes]).astype(np.float32)
        normals = np.concatenate([m.normals for m in meshes]).astype(np.float32)
        self.points = wp.array(pts, dtype=wp.vec3, device=device)
        self.indices = wp.array(faces, dtype=wp.int32, device=device)
        self.mesh = wp.Mesh(points=self.points, indices=self.indices)
        self.normals = wp.array(normals, dtype=wp.vec3, device=device)
        self.rgb = wp.array(rgb, dtype=wp.vec3, device=device)
        self.material = wp.array(mat, dtype=wp.vec4, device=device)
        p64 = np.concatenate([m.points for m in meshes])
        centre = 0.5 * (p64.min(axis=0) + p64.max(axis=0))
        self.centre = wp.vec3d(*map(float, centre))
        self.radius = wp.float64(float(np.linalg.norm(p64 - centre, axis=1).max()))
        self.headlight = int(lighting.direction is None)
        self.light = wp.vec3(0.0, 0.0, 1.0) if lighting.direction is None else wp.vec3(*lighting.direction)

    def fill(self, rp) -> None:
        rp.mesh_id = self.mesh.id
        rp.mesh_indices, rp.mesh_normals, rp.mesh_rgb = self.indices, self.normals, self.rgb
        rp.mesh_material, rp.mesh_centre, rp.mesh_radius = self.material, self.centre, self.radius
        rp.mesh_light, rp.mesh_headlight = self.light, self.headlight


class MeshUploads:
    """What fills a frame's ray clip struct: its clip planes and crop box, plus its meshes uploaded
    once per (meshes, light direction) and kept while the frames use them. One per volume source
    (in core and streamed alike)."""

    def __init__(self, device):
        self.device = device
        self._last = (None, None)  # ((meshes, light direction), DeviceMeshes) of the last frame with meshes

    def clipping(self, s) -> tuple:
        """``s.clipping`` (planes, box), and the uploaded meshes of ``s`` when it has any."""
        if not s.meshes:
            return s.clipping
        key = (s.meshes, s.lighting.direction)
        if self._last[0] != key:
            self._last = (key, DeviceMeshes(s.meshes, s.lighting, self.device))
        return s.clipping + (self._last[1],)


_FUNCS = []


def mesh_hit():
    """The ``wp.func`` ``mesh_hit(o, d, rp, t) -> (t, under)``: ``t`` capped at the nearest mesh hit,
    and the hit's shaded RGBA (0 where the ray misses). Made on first use."""
    if _FUNCS:
        return _FUNCS[0]
    @wp.func
    def shade_hit(rp: RayParams, face: int, u: float, v: float, fallback: wp.vec3, view: wp.vec3) -> wp.vec4:
        i0 = rp.mesh_indices[face * 3]
        i1 = rp.mesh_indices[face * 3 + 1]
        i2 = rp.mesh_indices[face * 3 + 2]
        n = rp.mesh_normals[i0] * u + rp.mesh_normals[i1] * v + rp.mesh_normals[i2] * (1.0 - u - v)
        if wp.length(n) > 1.0e-12:
            n = wp.normalize(n)
        else:
            n = fallback
        light = rp.mesh_light
        if rp.mesh_headlight != 0:
            light = view
        h = wp.normalize(light + view)
        m = rp.mesh_material[face]
        spec = m[2] * wp.pow(wp.abs(wp.dot(n, h)), m[3])
        c = rp.mesh_rgb[face] * (m[0] + m[1] * wp.abs(wp.dot(n, light))) + wp.vec3(spec, spec, spec)
        c = wp.min(wp.max(c, wp.vec3(0.0)), wp.vec3(1.0))
        return wp.vec4(c[0], c[1], c[2], 1.0)

    @wp.func
    def hit(o: wp.vec3d, d: wp.vec3d, rp: RayParams, t: wp.vec2d):
        back = wp.float64(0.0)
        if rp.parallel != 0:  # parallel rays: start behind every mesh
            back = wp.length(o - rp.mesh_centre) + rp.mesh_radius + wp.float64(1.0)
        q = wp.mesh_query_ray(rp.mesh_id, wp.vec3(o - d * back), wp.vec3(d), 1.0e30)
        under = wp.vec4(0.0)
        if q.result:
            t = wp.vec2d(t[0], wp.min(t[1], wp.float64(q.t) - back))
            under = shade_hit(rp, q.face, q.u, q.v, q.normal, -wp.vec3(d))
        return t, under

    _FUNCS.append(hit)
    return hit

"""Meshes in the kernel: each ray's nearest mesh hit caps the march, and its shaded colour lies
under the volume's pixel (:mod:`warpvol.mesh` is the host side).

The query is Warp's BVH ray cast (``wp.mesh_query_ray``) from the eye (perspective) or from
behind every mesh (parallel rays, whose parameter starts at the image plane and may be negative),
in float32 world mm. The hit's colour is Blinn-Phong, two-sided, with the vertex normals
interpolated across the triangle (barycentric ``u, v`` as Warp reports them:
``p = u p0 + v p1 + (1 - u - v) p2``), the light a headlight unless the settings give a direction.
"""

# No ``from __future__ import annotations``: Warp reads the annotations.

import numpy as np
import warp as wp


@wp.struct
class MeshParams:
    """The scene's meshes on the device, concatenated into one ``wp.Mesh``."""

    id: wp.uint64
    indices: wp.array(dtype=wp.int32)  # 3 per triangle
    normals: wp.array(dtype=wp.vec3)  # unit, per vertex
    rgb: wp.array(dtype=wp.vec3)  # per triangle
    material: wp.array(dtype=wp.vec4)  # per triangle: ambient, diffuse, specular, specular power
    centre: wp.vec3d  # bounding sphere of all points, world mm
    radius: wp.float64
    light: wp.vec3  # unit vector towards the light, unless headlight
    headlight: int


class DeviceMeshes:
    """One upload of a tuple of :class:`warpvol.Mesh` (kept alive with it): ``.params`` is the struct."""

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
        mp = MeshParams()
        mp.id = self.mesh.id
        mp.indices, mp.normals, mp.rgb, mp.material = self.indices, self.normals, self.rgb, self.material
        mp.centre = wp.vec3d(*map(float, centre))
        mp.radius = wp.float64(float(np.linalg.norm(p64 - centre, axis=1).max()))
        mp.headlight = int(lighting.direction is None)
        mp.light = wp.vec3(0.0, 0.0, 1.0) if lighting.direction is None else wp.vec3(*lighting.direction)
        self.params = mp


@wp.func
def shade_hit(mp: MeshParams, face: int, u: float, v: float, fallback: wp.vec3, view: wp.vec3) -> wp.vec4:
    i0 = mp.indices[face * 3]
    i1 = mp.indices[face * 3 + 1]
    i2 = mp.indices[face * 3 + 2]
    n = mp.normals[i0] * u + mp.normals[i1] * v + mp.normals[i2] * (1.0 - u - v)
    if wp.length(n) > 1.0e-12:
        n = wp.normalize(n)
    else:
        n = fallback
    light = mp.light
    if mp.headlight != 0:
        light = view
    h = wp.normalize(light + view)
    m = mp.material[face]
    spec = m[2] * wp.pow(wp.abs(wp.dot(n, h)), m[3])
    c = mp.rgb[face] * (m[0] + m[1] * wp.abs(wp.dot(n, light))) + wp.vec3(spec, spec, spec)
    c = wp.min(wp.max(c, wp.vec3(0.0)), wp.vec3(1.0))
    return wp.vec4(c[0], c[1], c[2], 1.0)


@wp.func
def mesh_hit(o: wp.vec3d, d: wp.vec3d, parallel: int, mp: MeshParams, t: wp.vec2d):
    """``t`` capped at the nearest mesh hit, and the hit's shaded RGBA (0 where the ray misses)."""
    back = wp.float64(0.0)
    if parallel != 0:
        back = wp.length(o - mp.centre) + mp.radius + wp.float64(1.0)
    q = wp.mesh_query_ray(mp.id, wp.vec3(o - d * back), wp.vec3(d), 1.0e30)
    under = wp.vec4(0.0)
    if q.result:
        t = wp.vec2d(t[0], wp.min(t[1], wp.float64(q.t) - back))
        under = shade_hit(mp, q.face, q.u, q.v, q.normal, -wp.vec3(d))
    return t, under

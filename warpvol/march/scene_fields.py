"""The ray parameters' scene fields: clip planes, crop box and meshes.

:class:`warpvol.march.params.RayParams` takes these fields in (a nested struct would break
``RayParams.numpy_value()``, which graph replays write rays with); the device code that reads
them is in :mod:`warpvol.march.clip` and :mod:`warpvol.march.mesh`, which build on RayParams.
They live here, below both, so that the struct and its readers import in one direction.
"""

# No ``from __future__ import annotations``: Warp reads the annotations.

import numpy as np
import warp as wp

from ..scene.clip import MAX_CLIP_PLANES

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


#: The ray parameters' mesh fields (:class:`warpvol.march.params.RayParams` takes them in).
MESH_FIELDS = {
    "mesh_id": wp.uint64,  # the scene's meshes, concatenated into one wp.Mesh
    "mesh_indices": wp.array(dtype=wp.int32),  # 3 per triangle
    "mesh_normals": wp.array(dtype=wp.vec3),  # unit, per vertex
    "mesh_rgb": wp.array(dtype=wp.vec3),  # per triangle
    "mesh_material": wp.array(dtype=wp.vec4),  # per triangle: ambient, diffuse, specular, specular power
    "mesh_centre": wp.vec3d,  # bounding sphere of all points, world mm
    "mesh_radius": wp.float64,
    "mesh_light": wp.vec3,  # unit vector towards the light, unless headlight
    "mesh_headlight": int,
}

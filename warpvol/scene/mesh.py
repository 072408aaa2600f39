"""Opaque triangle meshes inside a volume (issue #23 item 2), host side.

A :class:`Mesh` is a triangle surface in world mm with one colour and a Blinn-Phong material.
``RenderSettings(meshes=[...])`` puts meshes in the scene: each ray is traced against them with
Warp's BVH ray query (``wp.mesh_query_ray``, :mod:`warpvol.march.mesh`) before the march, the
march stops at the nearest hit, and the volume's pixel is composited over the mesh's shaded
colour. So a mesh inside a semi-transparent volume is seen through the tissue in front of it, and
hides what lies behind it, from every side. Warp renders the meshes itself (no second graphics
stack, no depth buffer read back from OpenGL): one code path on the CPU and the GPU, and the
depth is exact along each ray rather than a rasterised, quantised buffer.

Meshes are drawn whole: clip planes and the crop box cut the volume only (as PyVista's
``add_volume_clip_plane`` does). Only opaque meshes are supported.

Sources: points and triangles (:class:`Mesh`), a ``pyvista.PolyData`` (:meth:`Mesh.from_pyvista`,
any polygons are triangulated), or an isosurface of a volume (:meth:`Mesh.isosurface`, VTK's
flying edges through PyVista's ``contour``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Mesh", "meshes_from"]


def _colour(value) -> tuple[float, float, float]:
    if isinstance(value, str):
        from matplotlib.colors import to_rgb  # noqa: PLC0415

        try:
            return tuple(float(c) for c in to_rgb(value))
        except ValueError as exc:
            raise ValueError(f"mesh color {value!r} is not a colour name; give (r, g, b) in 0..1") from exc
    c = np.asarray(value, dtype=np.float64).reshape(-1)
    if c.shape != (3,) or not np.all((c >= 0) & (c <= 1)):
        raise ValueError(f"mesh color must be (r, g, b) in 0..1 or a colour name, got {value!r}")
    return tuple(float(x) for x in c)


@dataclass(frozen=True, eq=False)
class Mesh:
    """An opaque triangle mesh in world coordinates.

    Equality and hashing are by identity (a mesh is uploaded once per renderer and reused while
    the same object is in the settings): build it once and keep it.

    Args:
        points: (N, 3) vertex positions, world mm (the volume's patient space).
        faces: (M, 3) vertex indices of the triangles.
        color: RGB in 0..1 or a colour name.
        ambient, diffuse, specular, specular_power: Blinn-Phong material (two-sided, lit by the
            settings' light: a headlight unless ``light_direction`` is set).

    Attributes:
        normals: (N, 3) unit vertex normals (area-weighted face normals), interpolated across each
            triangle for smooth shading.
    """

    points: np.ndarray
    faces: np.ndarray
    color: tuple = (0.9, 0.75, 0.3)
    ambient: float = 0.15
    diffuse: float = 0.8
    specular: float = 0.2
    specular_power: float = 20.0

    def __post_init__(self):
        from .. import limits  # noqa: PLC0415

        p = np.array(self.points, dtype=np.float64)
        f = np.asarray(self.faces)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 3 or not np.all(np.isfinite(p)):
            raise ValueError(f"mesh points must be an (N, 3) array of finite world positions (mm), N >= 3, got "
                             f"shape {p.shape}")
        if not limits.fits_float32(float(np.abs(p).max())):
            raise ValueError("mesh points must fit float32 (Warp's meshes hold float32 positions)")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) < 1 or f.dtype.kind not in "iu":
            raise ValueError(f"mesh faces must be an (M, 3) integer array of triangles, M >= 1, got shape {f.shape} "
                             f"{f.dtype}; Mesh.from_pyvista triangulates polygons")
        if f.min() < 0 or f.max() >= len(p):
            raise ValueError(f"mesh faces index vertices 0..{len(p) - 1}, got {f.min()}..{f.max()}")
        f = f.astype(np.int32)
        object.__setattr__(self, "color", _colour(self.color))
        for name in ("ambient", "diffuse", "specular"):
            object.__setattr__(self, name, limits.float32(f"mesh {name}", getattr(self, name), lo=0.0))
        object.__setattr__(self, "specular_power", limits.positive("mesh specular_power", self.specular_power))
        e1, e2 = p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]
        fn = np.cross(e1, e2)  # length: twice the area, so the sum below is area-weighted
        if not np.any(np.linalg.norm(fn, axis=1) > 0):
            raise ValueError("every triangle of the mesh is degenerate (zero area)")
        vn = np.zeros_like(p)
        for k in range(3):
            np.add.at(vn, f[:, k], fn)
        length = np.linalg.norm(vn, axis=1, keepdims=True)
        vn = np.where(length > 0, vn / np.where(length > 0, length, 1.0), 0.0)
        for name, arr in (("points", p), ("faces", f), ("normals", vn)):
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def bounds(self) -> tuple:
        """``(xmin, xmax, ymin, ymax, zmin, zmax)`` world mm."""
        lo, hi = self.points.min(axis=0), self.points.max(axis=0)
        return tuple(float(v) for pair in zip(lo, hi) for v in pair)

    @classmethod
    def from_pyvista(cls, polydata, **kwargs) -> Mesh:
        """A Mesh of a ``pyvista.PolyData`` (triangulated; lines and vertices dropped); ``kwargs``: colour
        and material."""
        if not (hasattr(polydata, "is_all_triangles") and hasattr(polydata, "faces")):
            raise TypeError(f"Mesh.from_pyvista needs a pyvista.PolyData, got {type(polydata).__name__}; for other "
                            "datasets pass dataset.extract_surface()")
        tri = polydata if polydata.is_all_triangles else polydata.triangulate()
        faces = np.asarray(tri.faces).reshape(-1, 4)
        if len(faces) == 0 or not np.all(faces[:, 0] == 3):
            raise ValueError("the PolyData holds no triangles after triangulation (only lines or points?)")
        return cls(np.asarray(tri.points, dtype=np.float64), faces[:, 1:], **kwargs)

    @classmethod
    def isosurface(cls, volume, value: float, **kwargs) -> Mesh:
        """The isosurface of ``volume`` at ``value`` (data units) as a Mesh, in world mm: VTK's flying
        edges (PyVista ``contour``) on the volume's grid, so it lies where warpvol's trilinear field
        crosses ``value`` on each voxel edge."""
        from ..inputs import as_volume  # noqa: PLC0415

        vol = as_volume(volume, "Mesh.isosurface")
        surface = vol.to_pyvista().contour([float(value)])
        if surface.n_cells == 0:
            lo, hi = vol.value_range
            raise ValueError(f"the volume has no isosurface at {value!r} (its values span {lo:g}..{hi:g})")
        return cls.from_pyvista(surface, **kwargs)


def meshes_from(value) -> tuple[Mesh, ...]:
    """The ``meshes`` setting as a tuple of :class:`Mesh` (a PolyData is converted with the defaults)."""
    if value is None:
        return ()
    if isinstance(value, Mesh) or hasattr(value, "is_all_triangles"):
        value = (value,)
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"meshes must be a list of warpvol.Mesh or pyvista.PolyData, got {value!r}") from None
    out = []
    for i, m in enumerate(items):
        if isinstance(m, Mesh):
            out.append(m)
        elif hasattr(m, "is_all_triangles"):
            out.append(Mesh.from_pyvista(m))
        else:
            raise ValueError(f"meshes[{i}] must be a warpvol.Mesh or a pyvista.PolyData, got {type(m).__name__}")
    return tuple(out)

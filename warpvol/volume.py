"""The :class:`Volume`: a regular 3-D grid of scalars placed in world space.

Geometry follows VTK's ``vtkImageData`` so that renders line up with PyVista: voxel
``(i, j, k)`` (x, y, z index) sits at the world point ``origin + direction @ (spacing * (i, j, k))``
and the volume spans ``origin`` … ``origin + direction @ ((dims - 1) * spacing)``. Voxel values
are point samples at those positions; between them the volume is trilinear.

A Volume is immutable: its arrays are read-only and its fields cannot be reassigned
(``vol.data = new`` raises ``dataclasses.FrozenInstanceError``), also after pickling or
copying, so cached summaries (:attr:`Volume.value_range`) and a :class:`~warpvol.Renderer`'s
uploaded copy can never go stale. Make a changed volume with :meth:`Volume.with_data` or
``dataclasses.replace``. Only :attr:`Volume.metadata` (a plain dict of notes) may be edited.
"""

from __future__ import annotations

from dataclasses import FrozenInstanceError, dataclass, field, replace
from typing import Any

import numpy as np

#: Data types kept as they are; anything else is converted to float32.
NATIVE_DTYPES = (np.uint8, np.int16, np.uint16, np.float32)


def _vec3(name: str, value, *, positive: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have 3 components (x, y, z), got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0 on every axis, got {value!r}")
    arr.flags.writeable = False
    return arr


def _frozen_data(data) -> np.ndarray:
    """Check voxel data and return it C-contiguous, of a native dtype and read-only.

    A writable input is copied so that no one else can change it; a read-only one is kept.
    """
    if data is None or isinstance(data, (str, bytes)):
        raise TypeError(f"Volume data must be a 3-D numeric array (nz, ny, nx), got {type(data).__name__}")
    if isinstance(data, np.ma.MaskedArray):
        masked = int(np.count_nonzero(np.ma.getmaskarray(data)))
        if masked:
            raise ValueError(
                f"Volume data is a masked array with {masked} masked voxel(s); a volume has no mask, so they would "
                "be drawn with whatever values lie under the mask. Fill them first, e.g. data.filled(data.min()) "
                "(transparent under most transfer functions)"
            )
        data = np.ma.getdata(data)  # nothing masked: the values are the data
    original = data
    if not isinstance(data, np.ndarray):
        from .limits import check_lazy_array  # noqa: PLC0415  (limits imports nothing of warpvol)

        check_lazy_array(data, "Volume")
    data = np.asarray(data)
    if data.ndim != 3:
        raise ValueError(f"Volume data must be 3-D (nz, ny, nx), got shape {data.shape}")
    if min(data.shape) < 1:
        raise ValueError(f"Volume data must have at least one voxel on every axis, got shape {data.shape}")
    if data.dtype.kind not in "uif" and data.dtype != np.bool_:
        raise TypeError(f"Volume data must be numeric, got dtype {data.dtype}")
    if not any(data.dtype == d for d in NATIVE_DTYPES):
        with np.errstate(over="ignore"):
            converted = data.astype(np.float32)
        if data.dtype.kind == "f" and np.count_nonzero(np.isinf(converted)) > np.count_nonzero(np.isinf(data)):
            big = float(np.nanmax(np.where(np.isinf(data), np.nan, np.abs(data))))
            raise ValueError(
                f"Volume data holds values up to |{big:g}|, beyond float32's {np.finfo(np.float32).max:g}; "
                "rescale the data (e.g. to other units) first"
            )
        data = converted  # a fresh array: nothing else refers to it
    elif not data.dtype.isnative:
        data = data.astype(data.dtype.newbyteorder("="))
    elif not data.flags.c_contiguous:
        data = np.ascontiguousarray(data)
    elif _writable_somewhere(data) and (isinstance(original, np.ndarray) or not data.flags.owndata):
        data = data.copy()  # the caller may still write to it, or to an array it views
    data.flags.writeable = False
    return data


def frozen_geometry(spacing, origin, direction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(spacing, origin, direction) checked and as read-only float64 arrays (direction: identity when None)."""
    spacing = _vec3("spacing", spacing, positive=True)
    origin = _vec3("origin", origin)
    given = direction
    direction = np.eye(3) if given is None else np.asarray(given, dtype=np.float64)
    if direction.shape != (3, 3) or not np.all(np.isfinite(direction)):
        raise ValueError(f"direction must be a finite 3x3 matrix, got {given!r}")
    if abs(np.linalg.det(direction)) < 1e-9:
        raise ValueError(f"direction must be invertible, got {direction.tolist()}")
    direction = direction.copy()
    direction.flags.writeable = False
    return spacing, origin, direction


#: World coordinates (mm) of a volume's box must stay within this: float32 (which the kernels'
#: geometry is held in) reaches 3.4e38, and the cameras that frame the box sit a few box
#: diagonals away, so the box itself gets a 16th of that, rounded down to a number one can read.
WORLD_LIMIT_MM = 1e37


def check_world_geometry(vol) -> None:
    """Refuse geometry whose world coordinates, or world → index scale, float32 cannot hold."""
    from .limits import FLOAT32_MAX, fits_float32  # noqa: PLC0415

    sp = ", ".join(f"{x:g}" for x in vol.spacing)
    org = ", ".join(f"{x:g}" for x in vol.origin)
    with np.errstate(over="ignore", invalid="ignore"):
        reach = float(np.max(np.abs(vol.bounds + tuple(vol.origin))))
        w2i = np.linalg.inv(vol.direction @ np.diag(vol.spacing))
    if not reach <= WORLD_LIMIT_MM:
        raise ValueError(
            f"spacing ({sp}) mm and origin ({org}) mm put the volume's box {reach:.3g} mm from the world origin; "
            f"world coordinates must stay within ±{WORLD_LIMIT_MM:g} mm (the renderer's geometry is float32); "
            "check the spacing and origin (and their units)"
        )
    if not all(fits_float32(float(x)) for x in w2i.reshape(-1)):
        raise ValueError(
            f"spacing ({sp}) mm is too small: 1 / spacing overflows float32 (the spacing must be at least about "
            f"{1 / FLOAT32_MAX:.2g} mm); check the spacing and its units"
        )


#: How far (in voxels of the first grid) two grids' voxel centres may lie apart and still be one
#: grid: absolute in voxels, so it does not grow with the origin (np.allclose's relative tolerance
#: let 0.9 voxel pass at an origin of 1e5 mm). Looser than ITK's 1e-6 spacing, as a NIfTI header's
#: float32 origin is rounded by up to 2.4e-4 mm at 4000 mm.
GRID_TOLERANCE_VOXELS = 1e-3


def grid_offset_voxels(a, b) -> float:
    """The largest distance, in voxels of ``a`` along each of its index axes, between a voxel
    centre of ``b`` and the same-index voxel centre of ``a`` (spacing, origin and direction all
    count; the maps are affine, so the grid's corners bound it). ``inf`` for another shape."""
    if tuple(a.shape) != tuple(b.shape):
        return float("inf")
    la, lb = a.direction @ np.diag(a.spacing), b.direction @ np.diag(b.spacing)
    n = np.asarray(a.dims, dtype=np.float64) - 1.0
    corners = np.array([[x, y, z] for x in (0.0, n[0]) for y in (0.0, n[1]) for z in (0.0, n[2])])
    # the world difference first (origins subtracted before anything meets their size), then into a's voxels
    diff = (np.asarray(b.origin) - np.asarray(a.origin))[None, :] + corners @ (lb - la).T
    return float(np.max(np.abs(np.linalg.solve(la, diff.T))))


def _writable_somewhere(data: np.ndarray) -> bool:
    """True when ``data`` or any array it is a view of can be written to."""
    while isinstance(data, np.ndarray):
        if data.flags.writeable:
            return True
        data = data.base
    return False


class GridGeometry:
    """Where a regular grid's voxels lie in world space, from ``shape`` (nz, ny, nx), ``spacing``,
    ``origin`` and ``direction``: shared by :class:`Volume` and each level of a
    :class:`~warpvol.MultiscaleVolume`, so both follow one set of VTK ``ImageData`` conventions."""

    @property
    def dims(self) -> tuple[int, int, int]:
        """Grid dimensions (nx, ny, nz), as VTK and PyVista report them."""
        nz, ny, nx = self.shape
        return (nx, ny, nz)

    @property
    def index_to_world(self) -> np.ndarray:
        """4×4 matrix taking homogeneous index (i, j, k, 1) to world (x, y, z, 1) in mm."""
        m = np.eye(4)
        m[:3, :3] = self.direction @ np.diag(self.spacing)
        m[:3, 3] = self.origin
        return m

    @property
    def world_to_index(self) -> np.ndarray:
        """4×4 inverse of :attr:`index_to_world`."""
        return np.linalg.inv(self.index_to_world)

    @property
    def extent_mm(self) -> np.ndarray:
        """Edge lengths (x, y, z) in mm of the box spanned by the voxel centres."""
        return (np.asarray(self.dims) - 1) * self.spacing

    @property
    def center(self) -> np.ndarray:
        """World position (x, y, z) in mm of the centre of the volume's box."""
        half = 0.5 * (np.asarray(self.dims, dtype=np.float64) - 1)
        return (self.index_to_world @ np.append(half, 1.0))[:3]

    @property
    def bounds(self) -> tuple[float, float, float, float, float, float]:
        """World-aligned bounds (xmin, xmax, ymin, ymax, zmin, zmax) in mm, PyVista's order."""
        corners = np.array([[i, j, k, 1.0] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        corners[:, :3] *= np.asarray(self.dims) - 1
        pts = (self.index_to_world @ corners.T).T[:, :3]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])

    @property
    def length(self) -> float:
        """Diagonal of the bounding box in mm (PyVista's ``length``)."""
        b = np.asarray(self.bounds).reshape(3, 2)
        return float(np.linalg.norm(b[:, 1] - b[:, 0]))


@dataclass(eq=False)
class Volume(GridGeometry):
    """A scalar volume on a regular grid.

    Args:
        data: Voxel values, shape (nz, ny, nx) (slowest axis first, as NumPy and DICOM stacks are
            laid out). uint8, int16, uint16 and float32 are kept as they are; other dtypes are
            converted to float32. Stored read-only and C-contiguous: a writable array is copied
            (so later writes to the caller's array cannot change the volume; this costs one copy
            of the data), a read-only contiguous array of a native dtype is kept as it is
            (what the loaders hand over, so loading makes no extra copy). Writing into
            ``volume.data[...]`` raises NumPy's "assignment destination is read-only"; to change
            values, build a new array and use :meth:`with_data` (e.g.
            ``vol.with_data(np.clip(vol.data, -1000, 2000))``); assigning ``volume.data`` is
            refused (a Volume is immutable).
        spacing: Voxel spacing (x, y, z) in mm.
        origin: World position (x, y, z) in mm of voxel (0, 0, 0).
        direction: 3×3 matrix whose columns are the world directions of the i, j, k index axes
            (VTK's ``DirectionMatrix``); identity when omitted. Must be invertible.
        modality: Free text such as ``"CT"`` or ``"MR"``; selects the default preset.
        metadata: Anything else worth keeping (series UID, description, source path, ...).
    """

    data: np.ndarray
    spacing: Any = (1.0, 1.0, 1.0)
    origin: Any = (0.0, 0.0, 0.0)
    direction: Any = None
    modality: str | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "data", _frozen_data(self.data))
        object.__setattr__(self, "_range", None)
        for name, value in zip(("spacing", "origin", "direction"), frozen_geometry(self.spacing, self.origin,
                                                                                  self.direction)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "metadata", dict(self.metadata))
        check_world_geometry(self)
        object.__setattr__(self, "_frozen", True)

    def __setattr__(self, name, value):
        # Frozen after __post_init__ (the generated __init__ assigns the fields before it).
        if self.__dict__.get("_frozen"):
            raise FrozenInstanceError(
                f"cannot assign to Volume.{name}: a Volume is immutable (a Renderer keeps its uploaded copy); "
                f"make a new one with vol.with_data(new_array) or dataclasses.replace(vol, {name}=...)"
            )
        object.__setattr__(self, name, value)

    def __delattr__(self, name):
        raise FrozenInstanceError(f"cannot delete Volume.{name}: a Volume is immutable")

    def __setstate__(self, state):
        # copy.deepcopy and unpickling hand over fresh, writable arrays: freeze them, and
        # recompute the cached range from the data itself rather than trust the pickled one.
        state = dict(state)
        data = state.get("data")
        if isinstance(data, np.ndarray) and data.flags.writeable:
            if data.flags.owndata:
                data.flags.writeable = False  # nobody else holds it: no copy needed
            else:
                state["data"] = _frozen_data(data)  # e.g. a view of a writable out-of-band buffer
        for name in ("spacing", "origin", "direction"):
            if isinstance(state.get(name), np.ndarray):
                arr = np.array(state[name], dtype=np.float64)
                arr.flags.writeable = False
                state[name] = arr
        state["_range"] = None
        state["_frozen"] = True
        self.__dict__.update(state)

    def with_data(self, data) -> Volume:
        """A new Volume with the same geometry, modality and metadata (a copy) and ``data``.

        Args:
            data: New voxel values, shape (nz, ny, nx), checked and stored as the constructor
                does (a writable array is copied). The shape may differ from the current one:
                spacing, origin and direction are kept, so the extent follows the new shape.

        Returns:
            The new volume; ``self`` is unchanged.
        """
        return replace(self, data=data, metadata=dict(self.metadata))

    # -- geometry (the rest: GridGeometry) --------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        """Array shape (nz, ny, nx)."""
        return tuple(int(n) for n in self.data.shape)

    # -- values -----------------------------------------------------------------------------
    @property
    def value_range(self) -> tuple[float, float]:
        """(min, max) of the finite voxel values, in data units (HU for CT)."""
        if self._range is None:
            d = self.data
            if d.dtype.kind == "f":
                finite = d[np.isfinite(d)]
                rng = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
            else:
                rng = (float(d.min()), float(d.max()))
            object.__setattr__(self, "_range", rng)  # a cache of read-only data, not a change
        return self._range

    @property
    def dtype(self) -> np.dtype:
        return self.data.dtype

    def __repr__(self) -> str:
        lo, hi = self.value_range
        sp = ", ".join(f"{s:.4g}" for s in self.spacing)
        return (
            f"Volume(dims={self.dims}, spacing=({sp}) mm, dtype={self.data.dtype}, "
            f"range=[{lo:.6g}, {hi:.6g}], modality={self.modality!r})"
        )

    def describe(self) -> str:
        """Multi-line human-readable summary (what ``warpvol info`` prints).

        Returns:
            Lines for dims (x × y × z), spacing and extent in mm, origin, direction (when not
            the identity), dtype, value range, modality, DICOM series, memory size and source.
        """
        nx, ny, nz = self.dims
        lo, hi = self.value_range
        sx, sy, sz = self.spacing
        ex, ey, ez = self.extent_mm
        lines = [
            f"dims       {nx} × {ny} × {nz} (x × y × z), {nx * ny * nz:,} voxels",
            f"spacing    {sx:.4g} × {sy:.4g} × {sz:.4g} mm",
            f"extent     {ex:.4g} × {ey:.4g} × {ez:.4g} mm",
            "origin     ({:.4g}, {:.4g}, {:.4g}) mm".format(*self.origin),
        ]
        if not np.allclose(self.direction, np.eye(3)):
            cols = ", ".join("({:.4g}, {:.4g}, {:.4g})".format(*self.direction[:, a]) for a in range(3))
            lines.append(f"direction  i, j, k axes along {cols}")
        lines += [
            f"dtype      {self.dtype}",
            f"range      {lo:.6g} … {hi:.6g}",
            f"modality   {self.modality or 'unknown'}",
        ]
        meta = self.metadata
        if meta.get("SeriesInstanceUID"):
            desc = meta.get("SeriesDescription")
            lines.append(f"series     {meta['SeriesInstanceUID']}" + (f" ({desc})" if desc else ""))
        if meta.get("resampled"):
            lines.append("resampled  yes (the slices were not on a regular grid)")
        lines.append(f"memory     {_format_bytes(self.data.nbytes)}")
        if meta.get("source"):
            lines.append(f"source     {meta['source']}")
        return "\n".join(lines)

    # -- PyVista interop --------------------------------------------------------------------
    def to_pyvista(self, name: str = "values"):
        """Return a ``pyvista.ImageData`` with the same geometry and the values as point data."""
        import pyvista as pv  # noqa: PLC0415  (heavy import, only when asked)

        grid = pv.ImageData(dimensions=self.dims, spacing=tuple(self.spacing), origin=tuple(self.origin))
        if not np.allclose(self.direction, np.eye(3)):
            grid.direction_matrix = self.direction
        # VTK point order is x fastest, which is C order of a (z, y, x) array.
        grid.point_data[name] = self.data.reshape(-1)
        grid.point_data.active_scalars_name = name
        return grid

    @classmethod
    def from_pyvista(cls, grid, scalars: str | None = None, modality: str | None = None) -> Volume:
        """Build a Volume from a ``pyvista.ImageData`` (point scalars, or cell scalars as points)."""
        import pyvista as pv  # noqa: PLC0415

        if not isinstance(grid, pv.ImageData):
            raise TypeError(f"from_pyvista needs a pyvista.ImageData, got {type(grid).__name__}")
        nx, ny, nz = grid.dimensions
        if scalars is None:
            scalars = grid.active_scalars_name
            if scalars is None:
                names = list(grid.point_data.keys()) or list(grid.cell_data.keys())
                if not names:
                    raise ValueError("the ImageData holds no scalar arrays")
                scalars = names[0]
        if scalars in grid.point_data:
            values = np.asarray(grid.point_data[scalars])
            shape = (nz, ny, nx)
        elif scalars in grid.cell_data:
            # Cell data: one value per cell; treat cell centres as the grid points.
            values = np.asarray(grid.cell_data[scalars])
            shape = (max(nz - 1, 1), max(ny - 1, 1), max(nx - 1, 1))
        else:
            raise ValueError(f"no array named {scalars!r}; have {list(grid.point_data.keys())}")
        if values.ndim != 1:
            raise ValueError(f"array {scalars!r} has {values.shape[1]} components; a scalar volume needs 1")
        direction = np.asarray(grid.direction_matrix, dtype=np.float64)
        origin = np.asarray(grid.origin, dtype=np.float64)
        if scalars in grid.cell_data:
            origin = origin + direction @ (0.5 * np.asarray(grid.spacing))
        return cls(
            values.reshape(shape),
            spacing=grid.spacing,
            origin=origin,
            direction=direction,
            modality=modality,
            metadata={"scalars": scalars},
        )


def _format_bytes(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")

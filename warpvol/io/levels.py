"""One level of a :class:`~warpvol.MultiscaleVolume`: its grid, chunking and where it lies.

Here, below :mod:`warpvol.multiscale` and the OME-Zarr reader that makes the levels, so that the
store code and the volume that reads through it import in one direction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from warpvol.volume import GridGeometry, check_world_geometry, frozen_geometry

__all__ = ["Level"]


@dataclass(frozen=True, eq=False)
class Level(GridGeometry):
    """One level of a :class:`MultiscaleVolume` (0 is the finest): its grid and where it lies.

    Attributes:
        index: Level number, 0 the finest.
        path: The level's array inside the store (e.g. ``"0"``), as error messages name it.
        shape: (nz, ny, nx) voxels.
        dtype: Voxel type, as stored.
        chunk_shape: (cz, cy, cx): one brick, the store's chunk (the inner chunk of a sharded
            store): the unit that is read and decoded.
        shard_shape: (sz, sy, sx) of a sharded (zarr v3) store's files, else None.
        fill_value: What a chunk that was never written reads as.
        scale, translation: OME-Zarr's (z, y, x) transformation of the level, in mm.
        spacing, origin, direction: (x, y, z) mm and the 3×3 direction matrix, as in
            :class:`~warpvol.Volume`: voxel (i, j, k) lies at ``origin + direction @ (spacing * (i, j, k))``.
    """

    index: int
    path: str
    shape: tuple
    dtype: np.dtype
    chunk_shape: tuple
    shard_shape: tuple | None
    fill_value: Any
    scale: tuple
    translation: tuple
    spacing: Any
    origin: Any
    direction: Any = None

    def __post_init__(self):
        for name in ("shape", "chunk_shape"):
            value = tuple(int(n) for n in getattr(self, name))
            if len(value) != 3 or min(value) < 1:
                raise ValueError(f"{name} must be 3 positive sizes (z, y, x), got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        spacing, origin, direction = frozen_geometry(self.spacing, self.origin, self.direction)
        for name, value in (("spacing", spacing), ("origin", origin), ("direction", direction)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "dtype", np.dtype(self.dtype))
        check_world_geometry(self)

    @property
    def grid_shape(self) -> tuple[int, int, int]:
        """Bricks per axis (z, y, x): ``ceil(shape / chunk_shape)``."""
        return tuple(-(-n // c) for n, c in zip(self.shape, self.chunk_shape))

    @property
    def nbricks(self) -> int:
        gz, gy, gx = self.grid_shape
        return gz * gy * gx

    @property
    def nbytes(self) -> int:
        """Bytes of the whole level in memory."""
        return int(np.prod(self.shape, dtype=np.int64)) * self.dtype.itemsize

    def brick_bounds(self, index, apron: int = 0) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        """(start, stop) voxel indices (z, y, x) of brick ``index`` grown by ``apron``, clipped to the level."""
        index = self._brick_index(index)
        apron = int(apron)
        if apron < 0:
            raise ValueError(f"apron must be >= 0 voxels, got {apron}")
        start = tuple(max(b * c - apron, 0) for b, c in zip(index, self.chunk_shape))
        stop = tuple(min((b + 1) * c + apron, n) for b, c, n in zip(index, self.chunk_shape, self.shape))
        return start, stop

    def _brick_index(self, index) -> tuple[int, int, int]:
        try:
            idx = tuple(int(i) for i in index)
        except TypeError:
            idx = ()
        if len(idx) != 3 or any(not 0 <= i < g for i, g in zip(idx, self.grid_shape)):
            raise IndexError(f"brick index {index!r} is outside level {self.index}'s brick grid "
                             f"{self.grid_shape} (z, y, x)")
        return idx

    def __repr__(self) -> str:
        sp = ", ".join(f"{s:.4g}" for s in self.spacing)
        return (f"Level({self.index}, path={self.path!r}, dims={self.dims}, spacing=({sp}) mm, dtype={self.dtype}, "
                f"chunks={self.chunk_shape[::-1]} (x, y, z), bricks={self.nbricks})")


def _nbytes_text(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def _range_of(values: np.ndarray) -> tuple[float, float]:
    if values.dtype.kind == "f":
        finite = values[np.isfinite(values)]
        return (float(finite.min()), float(finite.max())) if finite.size else (float("nan"), float("nan"))
    return float(values.min()), float(values.max())

"""Where a worker's voxels come from: picklable descriptions that the worker reads itself.

A task carries a source, never the voxels of a store or a dask array: the worker that runs it
opens the store (or computes its slice of the array) and reads only its slab's box. A re-run
on another worker (after a fault) reads the slab again the same way.

* :class:`StoreSource`: an OME-Zarr store by path (each worker process opens it once).
* :class:`ArraySource`: a dask or zarr array indexed (z, y, x), sliced then computed in-process.
* :class:`MemorySource`: voxels the driver already holds (a :class:`~warpvol.Volume`), cut per
  slab on the driver; for volumes that fit the driver, and for tests.

Every read is recorded in this process's :data:`READ_LOG` (token, start, stop): what the tests
hold "a worker reads only its slab" to.
"""

from __future__ import annotations

import os
import uuid

import numpy as np

__all__ = ["READ_LOG", "ArraySource", "MemorySource", "StoreSource", "VolumeSource", "level_of_volume", "read_log"]

#: (source token, start, stop) of every read in this process, (z, y, x) voxels, half-open.
READ_LOG: list = []

_OPEN_STORES: dict = {}  # (path, strict) -> MultiscaleVolume, one per worker process


def read_log() -> list:
    """This process's reads (for ``client.run(read_log)``)."""
    return list(READ_LOG)


def clear_read_log() -> None:
    READ_LOG.clear()


def _record(token, start, stop):
    READ_LOG.append((token, tuple(int(s) for s in start), tuple(int(s) for s in stop)))


class StoreSource:
    """An OME-Zarr image by path; level 0 is rendered."""

    def __init__(self, path, strict: bool | None = None):
        self.path = os.fspath(path)
        self.strict = strict
        self.token = f"store:{os.path.abspath(self.path)}:{strict}"

    def open(self):
        key = (self.path, self.strict)
        if key not in _OPEN_STORES:
            from ..multiscale import open_multiscale  # noqa: PLC0415

            _OPEN_STORES[key] = open_multiscale(self.path, strict=self.strict)
        return _OPEN_STORES[key]

    def read(self, start, stop) -> np.ndarray:
        _record(self.token, start, stop)
        return self.open().read_region(0, start, stop)

    def whole(self):
        ms = self.open()
        lev = ms.level(0)
        _record(self.token, (0, 0, 0), lev.shape)
        return ms.to_volume(0)


class ArraySource:
    """A dask or zarr array (z, y, x) and the level geometry it is drawn with."""

    def __init__(self, array, level, token: str | None = None):
        self.array = array
        self.level = level
        if token is None:
            try:
                from dask.base import tokenize  # noqa: PLC0415

                token = tokenize(array)
            except Exception:  # noqa: BLE001  (a zarr array without dask: a fresh token per source)
                token = uuid.uuid4().hex
        self.token = f"array:{token}"

    def read(self, start, stop) -> np.ndarray:
        _record(self.token, start, stop)
        part = self.array[tuple(slice(a, b) for a, b in zip(start, stop))]
        if hasattr(part, "compute"):
            # In this process: a task inside a worker must not send more tasks to the cluster.
            part = part.compute(scheduler="synchronous")
        return np.asarray(part)

    def whole(self):
        from ..volume import Volume  # noqa: PLC0415

        lev = self.level
        data = self.read((0, 0, 0), lev.shape)
        return Volume(data, spacing=lev.spacing, origin=lev.origin, direction=lev.direction)


class MemorySource:
    """Voxels cut on the driver: the box ``start..stop`` of a volume (a slab and its apron)."""

    def __init__(self, data: np.ndarray, start, stop, token: str):
        self.data = np.ascontiguousarray(data)
        self.start, self.stop = tuple(start), tuple(stop)
        self.token = f"memory:{token}"

    def read(self, start, stop) -> np.ndarray:
        if tuple(start) != self.start or tuple(stop) != self.stop:
            raise ValueError(f"this source holds voxels {self.start}..{self.stop}, not {tuple(start)}..{tuple(stop)}")
        _record(self.token, start, stop)
        return self.data


class VolumeSource:
    """A whole in-memory :class:`~warpvol.Volume` (frame-parallel movies scatter one to every worker)."""

    def __init__(self, volume, token: str | None = None):
        self.volume = volume
        self.token = f"volume:{token or uuid.uuid4().hex}"

    def whole(self):
        _record(self.token, (0, 0, 0), self.volume.shape)
        return self.volume


def level_of_volume(volume, brick):
    """A :class:`~warpvol.Level` with ``volume``'s geometry and bricks of ``brick`` voxels (an int,
    or (x, y, z)), so an in-memory volume is split like a store's level 0."""
    from ..multiscale import Level  # noqa: PLC0415

    b = (int(brick),) * 3 if np.isscalar(brick) else tuple(int(v) for v in brick)
    if len(b) != 3 or min(b) < 1:
        raise ValueError(f"brick must be a positive voxel count or (x, y, z) counts, got {brick!r}")
    sp = np.asarray(volume.spacing, dtype=np.float64)
    og = np.asarray(volume.origin, dtype=np.float64)
    return Level(index=0, path="(memory)", shape=tuple(volume.shape), dtype=volume.data.dtype,
                 chunk_shape=tuple(min(c, n) for c, n in zip(b[::-1], volume.shape)), shard_shape=None, fill_value=0,
                 scale=tuple(sp[::-1]), translation=tuple(og[::-1]), spacing=sp, origin=og,
                 direction=np.asarray(volume.direction))


def brick_ranges_of(data: np.ndarray, chunk) -> np.ndarray:
    """(gz, gy, gx, 2) min/max of every brick of an in-memory array (finite values; NaN if none)."""
    grid = tuple(-(-n // c) for n, c in zip(data.shape, chunk))
    out = np.full(grid + (2,), np.nan)
    for bz in range(grid[0]):
        for by in range(grid[1]):
            for bx in range(grid[2]):
                b = data[bz * chunk[0]:(bz + 1) * chunk[0], by * chunk[1]:(by + 1) * chunk[1],
                         bx * chunk[2]:(bx + 1) * chunk[2]]
                fin = b[np.isfinite(b)] if b.dtype.kind == "f" else b
                if fin.size:
                    out[bz, by, bx] = (float(fin.min()), float(fin.max()))
    return out

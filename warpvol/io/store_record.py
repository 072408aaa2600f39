"""The record :func:`~warpvol.save_ome_zarr` keeps of each level's stored files, and the checks
against it: a store edited after conversion (stale brick ranges) and chunks damaged on disk.

Per level, ``warpvol/levels/K/files`` is an int64 array over the level's storage units (its
shards, or its chunks when not sharded), ``(..., 3)``: the file's size in bytes, its
modification time (ns) and the CRC-32 of its bytes, written once the level is complete; size -1
where no file was stored (every chunk in it was the fill value).

- **Edits** (:func:`changed_units`): when the brick list is first read, each unit's file is
  stat'ed (a local store: size and modification time; any other zarr Store: size) and compared
  with the record; no chunk is read. A unit whose file changed, or that appeared where none was
  stored, holds bricks whose stored min/max and "written" flag no longer describe them: the
  caller treats them as unknown (read when a ray needs them, never skipped as empty) or, with
  ``strict=True``, refuses the store. A recorded file that is gone is *lost*, as before.
- **Damage**: OME-Zarr 0.5 stores get zarr v3's ``crc32c`` codec on every chunk (tensorstore
  and zarr-python verify it on each read). zarr v2 (0.4) has no checksum tensorstore reads, so
  there the record's CRC-32 of each chunk file is compared on the first read of each chunk
  (:meth:`StoreRecord.verify`, one extra read of its compressed bytes).

What is not seen: an edit that keeps a file's size and modification time (to the file system's
resolution); on a store that is not on a local disk, an edit that keeps the size.
"""

from __future__ import annotations

import asyncio
import os
import threading
import zlib
from itertools import product
from pathlib import Path

import numpy as np

__all__ = ["StoreRecord", "changed_units", "record_level", "unit_shape"]

#: The ``checksum`` of a level's brick entry: how damage is caught.
CODEC, RECORD = "crc32c", "record"


def unit_shape(lev) -> tuple[int, int, int]:
    """(z, y, x) voxels of one stored file: the shard, or the chunk when not sharded."""
    return tuple(lev.shard_shape) if lev.shard_shape is not None else tuple(lev.chunk_shape)


def _unit_grid(shape, unit) -> tuple[int, int, int]:
    return tuple(-(-n // u) for n, u in zip(shape, unit))


def record_level(arr, level_dir: Path, shape, unit) -> np.ndarray:
    """The ``files`` record of a level just written: (size, mtime_ns, crc32) per storage unit."""
    grid = _unit_grid(shape, unit)
    out = np.full(grid + (3,), -1, dtype=np.int64)
    for u in product(*(range(g) for g in grid)):
        path = level_dir / arr.metadata.encode_chunk_key(u)
        if path.is_file():
            st = path.stat()
            out[u] = (st.st_size, st.st_mtime_ns, zlib.crc32(path.read_bytes()))
    return out


def _stats(arr, local_dir: Path | None, keys: list[str]) -> list[tuple[int, int | None]]:
    """(size or -1 when absent, mtime_ns or None) of each key's file."""
    if local_dir is not None:
        out = []
        for key in keys:
            try:
                st = os.stat(local_dir / key)
                out.append((st.st_size, st.st_mtime_ns))
            except FileNotFoundError:
                out.append((-1, None))
        return out
    from zarr.core.sync import sync  # noqa: PLC0415

    async def sizes():
        return await asyncio.gather(*[arr.store_path.store.getsize(f"{arr.store_path.path}/{k}".lstrip("/"))
                                      for k in keys], return_exceptions=True)

    return [(-1, None) if isinstance(s, BaseException) else (int(s), None) for s in sync(sizes())]


def changed_units(arr, local_dir: Path | None, lev, record: np.ndarray, lead: int = 0):
    """(changed, lost): bool arrays over the level's storage units. ``changed``: the file differs
    from the record (size, or modification time on a local disk) or exists where none was stored;
    ``lost``: recorded but gone."""
    grid = record.shape[:3]
    units = list(product(*(range(g) for g in grid)))
    keys = [arr.metadata.encode_chunk_key((0,) * lead + u) for u in units]
    changed = np.zeros(grid, dtype=bool)
    lost = np.zeros(grid, dtype=bool)
    for u, (size, mtime) in zip(units, _stats(arr, local_dir, keys)):
        want_size, want_mtime = int(record[u][0]), int(record[u][1])
        if size < 0:
            lost[u] = want_size >= 0
        elif want_size < 0 or size != want_size or (mtime is not None and mtime != want_mtime):
            changed[u] = True
    return changed, lost


def units_to_bricks(mask: np.ndarray, lev) -> np.ndarray:
    """A per-storage-unit mask spread over the level's brick grid."""
    per = [u // c for u, c in zip(unit_shape(lev), lev.chunk_shape)]
    out = mask
    for axis, p in enumerate(per):
        out = np.repeat(out, p, axis=axis)
    gz, gy, gx = lev.grid_shape
    return np.ascontiguousarray(out[:gz, :gy, :gx])


class StoreRecord:
    """A level's record and what its check found; :meth:`verify` compares a chunk's bytes with it."""

    def __init__(self, lev, record: np.ndarray, changed: np.ndarray, checksum: str, read_bytes, key_of):
        self.lev = lev
        self.record = record
        self.changed = changed  # per storage unit
        self.stale = units_to_bricks(changed, lev)  # per brick: its stored min/max and flag are not trusted
        self.checksum = checksum
        self._read_bytes = read_bytes  # key -> bytes of the file (None when absent)
        self._key_of = key_of  # unit index -> key
        self._verified: set = set()
        self._lock = threading.Lock()

    def verify(self, start, stop) -> None:
        """With ``checksum == "record"``: the CRC-32 of each unchanged chunk file under the box must be
        the recorded one (each checked once); raises ValueError naming the chunk otherwise."""
        if self.checksum != RECORD:
            return
        unit = unit_shape(self.lev)
        for u in product(*(range(a // c, -(-b // c)) for a, b, c in zip(start, stop, unit))):
            with self._lock:
                if u in self._verified:
                    continue
            size, _, crc = (int(v) for v in self.record[u])
            if size >= 0 and not self.changed[u]:
                blob = self._read_bytes(self._key_of(u))
                if blob is not None and zlib.crc32(blob) != crc:
                    raise ChunkDigestError(self._key_of(u), f"its bytes' CRC-32 is {zlib.crc32(blob):08x}, the "
                                                            f"store's record says {crc & 0xFFFFFFFF:08x}")
            with self._lock:
                self._verified.add(u)


class ChunkDigestError(ValueError):
    """A chunk file whose bytes are not those recorded at conversion (bit rot, a damaged copy)."""

    def __init__(self, key: str, why: str):
        super().__init__(why)
        self.key = key

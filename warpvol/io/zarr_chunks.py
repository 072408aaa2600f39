"""Chunk I/O for :class:`~warpvol.MultiscaleVolume`: tensorstore for stores on a local disk,
zarr-python for other zarr Stores, and ``array[...]`` for a wrapped dask or zarr array.

Every reader takes a list of boxes ``(start, stop, required)`` of one level and returns their
voxels. ``required`` means the chunks under the box must be in the store: tensorstore opens the
array with ``fill_missing_data_reads=False`` and so refuses a missing chunk (an inner chunk of a
shard too); zarr-python checks the chunk's (or its shard's) key exists. A read that fails is
retried chunk by chunk to name the chunk: every error is a :class:`StoreError` with the store,
level, array path and chunk key. tensorstore reads bricks about twice as fast as zarr-python
(bench/bench_zarr.py) and names the failing file itself.
"""

from __future__ import annotations

from itertools import product
from pathlib import Path

import numpy as np

from .omezarr import StoreError

__all__ = ["ArrayReader", "TensorstoreReader", "ZarrReader", "is_chunked_array", "read_brick_arrays"]


def _boxes_chunks(lev, start, stop):
    """The chunk (z, y, x) indices a box touches."""
    return product(*(range(a // c, -(-b // c)) for a, b, c in zip(start, stop, lev.chunk_shape)))


class _Reader:
    """What the readers share: the chunk key of a brick and the per-chunk retry that names it."""

    location: str
    #: True when a required chunk that is missing always raises (even an inner chunk of a shard).
    refuses_missing_chunks = False

    def chunk_key(self, lev, index) -> str:
        return "/".join(map(str, index))

    def _one(self, lev, start, stop, required):
        raise NotImplementedError

    def _many(self, lev, boxes):
        return [self._one(lev, s, e, r) for s, e, r in boxes]

    def read(self, lev, boxes, *, listed: bool = True) -> list[np.ndarray]:
        """The voxels of each box; ``listed``: the required chunks are those a brick list says hold data."""
        try:
            out = self._many(lev, boxes)
        except StoreError:
            raise
        except Exception as exc:  # noqa: BLE001  (codecs and stores raise many types; all are reported)
            self._name_chunk(lev, boxes, exc, listed)
            raise
        return [np.ascontiguousarray(o, dtype=o.dtype.newbyteorder("=")) for o in out]

    def _name_chunk(self, lev, boxes, exc: Exception, listed: bool) -> None:
        """Find the first chunk whose read fails and raise a StoreError naming it."""
        for start, stop, required in boxes:
            for b in _boxes_chunks(lev, start, stop):
                cs, ce = lev.brick_bounds(b)
                s = tuple(max(x, a) for x, a in zip(cs, start))
                e = tuple(min(y, z) for y, z in zip(ce, stop))
                try:
                    self._one(lev, s, e, required)
                except Exception as inner:  # noqa: BLE001
                    raise self._error(lev, b, inner, listed) from inner
        raise self._error(lev, None, exc, listed) from exc

    def _error(self, lev, index, exc: Exception, listed: bool) -> StoreError:
        text = " ".join(str(exc).split()) or type(exc).__name__
        key = None if index is None else self.chunk_key(lev, index)
        if ("NOT_FOUND" in text or isinstance(exc, KeyError | FileNotFoundError)) and listed:
            why = ("missing, but the store's brick list says it holds data: the chunk is lost (copy the store "
                   "again or re-convert; strict=False reads it as the fill value)")
        elif "NOT_FOUND" in text or isinstance(exc, KeyError | FileNotFoundError):
            why = ("missing: with strict=True every chunk must be present, and this store has no brick list to "
                   "tell a chunk never written (the fill value, by design) from a lost one (strict=None reads it "
                   "as the fill value; warpvol convert writes the list)")
        else:
            why = "cannot be read or decoded (a truncated or damaged chunk file)"
        where = f"chunk {key}" if key else "a chunk"
        return StoreError(f"{self.location}: level {lev.index} (array {lev.path!r}), {where} {why}: {text}",
                          array_path=lev.path, chunk_key=key)


class TensorstoreReader(_Reader):
    """Reads a local store's levels with tensorstore, opened on first use."""

    refuses_missing_chunks = True  # fill_missing_data_reads=False

    def __init__(self, info, cache_bytes: int):
        import tensorstore as ts  # noqa: PLC0415

        self._ts = ts
        self.location = info.location
        self._root = info.local_root
        self._driver = "zarr3" if info.version == "0.5" else "zarr"
        self._lead = (0,) * info.squeeze
        self._context = ts.Context({"cache_pool": {"total_bytes_limit": int(cache_bytes)}})
        self._arrays = {}
        self._keys = {}
        self._group = info.group

    def _array(self, lev, required: bool):
        key = (lev.index, required)
        if key not in self._arrays:
            spec = {"driver": self._driver, "kvstore": {"driver": "file", "path": str(self._root / lev.path)},
                    "fill_missing_data_reads": not required}
            try:
                self._arrays[key] = self._ts.open(spec, read=True, context=self._context).result()
            except Exception as exc:  # noqa: BLE001
                raise StoreError(f"{self.location}: level {lev.index} (array {lev.path!r}) cannot be opened: {exc}",
                                 array_path=lev.path) from exc
        return self._arrays[key]

    def _one(self, lev, start, stop, required):
        return self._many(lev, [(start, stop, required)])[0]

    def _many(self, lev, boxes):
        futures = [self._array(lev, r)[self._lead + tuple(slice(a, b) for a, b in zip(s, e))].read()
                   for s, e, r in boxes]  # all in flight at once
        return [f.result() for f in futures]

    def chunk_key(self, lev, index) -> str:
        return _zarr_chunk_key(self._group[lev.path], lev, index, len(self._lead))


def _zarr_chunk_key(arr, lev, index, lead: int) -> str:
    """``path/key`` of brick ``index``: its chunk's key, or its shard's key and the chunk's place in it."""
    index = tuple(int(i) for i in index)
    if lev.shard_shape is None:
        return f"{lev.path}/{arr.metadata.encode_chunk_key((0,) * lead + index)}"
    per = [s // c for s, c in zip(lev.shard_shape, lev.chunk_shape)]
    shard = tuple(i // p for i, p in zip(index, per))
    inner = tuple(i % p for i, p in zip(index, per))
    return f"{lev.path}/{arr.metadata.encode_chunk_key((0,) * lead + shard)} (inner chunk {inner} of the shard)"


class ZarrReader(_Reader):
    """Reads levels through zarr-python (any zarr Store: memory, fsspec, zip, ...)."""

    def __init__(self, lookup, location: str, squeeze: int = 0):
        self._lookup = lookup  # level -> zarr.Array
        self.location = location
        self._lead = (0,) * squeeze

    def _one(self, lev, start, stop, required):
        arr = self._lookup(lev)
        if required:
            self._require(arr, lev, start, stop)
        return arr[self._lead + tuple(slice(a, b) for a, b in zip(start, stop))]

    def _require(self, arr, lev, start, stop) -> None:
        from zarr.core.sync import sync  # noqa: PLC0415  (Store.exists is a coroutine)

        per = [1, 1, 1] if lev.shard_shape is None else [s // c for s, c in zip(lev.shard_shape, lev.chunk_shape)]
        seen = set()
        for b in _boxes_chunks(lev, start, stop):
            unit = tuple(i // p for i, p in zip(b, per))  # the chunk, or the shard holding it
            if unit in seen:
                continue
            seen.add(unit)
            key = arr.metadata.encode_chunk_key(self._lead + unit)
            if not sync((arr.store_path / key).exists()):
                raise FileNotFoundError(f"no key {key!r} in {arr.store_path}")

    def chunk_key(self, lev, index) -> str:
        return _zarr_chunk_key(self._lookup(lev), lev, index, len(self._lead))


class ArrayReader(_Reader):
    """Reads a wrapped chunked array (dask, zarr) with ``array[...]``; missing chunks are the array's business."""

    def __init__(self, array, location: str):
        self._array = array
        self.location = location

    def _one(self, lev, start, stop, required):
        got = self._array[tuple(slice(a, b) for a, b in zip(start, stop))]
        return np.asarray(got.compute() if hasattr(got, "compute") else got)


def read_brick_arrays(group, lev, entry: dict, location: str, *, strict=None, local_root=None, lead: int = 0):
    """(range (gz, gy, gx, 2) float64, written (gz, gy, gx) bool, StoreRecord or None) of a level,
    from the arrays the ``warpvol`` attribute names; read-only. Their shape must be the level's
    brick grid. With a ``files`` record, the level's files are compared with it first
    (:mod:`warpvol.io.store_record`): bricks in a changed file are *stale* (``record.stale``), not
    written as far as the list knows (so never required), and their ranges are not to be trusted;
    with ``strict=True`` a changed file is refused."""
    out = []
    for name, tail, dtype in (("range", (2,), np.float64), ("written", (), np.bool_)):
        out.append(_brick_array(group, lev, entry[name], name, lev.grid_shape + tail, dtype, location))
    record = None
    if entry.get("files"):
        record = _record(group, lev, entry, location, strict, local_root, lead)
        if record.stale.any():
            written = out[1] & ~record.stale
            written.flags.writeable = False
            out[1] = written
    return out[0], out[1], record


def _brick_array(group, lev, path, name, shape, dtype, location):
    try:
        values = np.asarray(group[path][...])
    except Exception as exc:  # noqa: BLE001
        raise StoreError(f"{location}: the brick {name} array {path!r} of level {lev.index} cannot be read: "
                         f"{exc}", array_path=path) from exc
    if values.shape != shape:
        what = "level's storage-unit grid" if name == "files" else "level's brick grid"
        raise StoreError(f"{location}: the brick {name} array {path!r} has shape {values.shape}; level "
                         f"{lev.index}'s {what} needs {shape}", array_path=path)
    values = values.astype(dtype)
    values.flags.writeable = False
    return values


def _record(group, lev, entry, location, strict, local_root, lead):
    """The level's StoreRecord, its files compared with it (a stat each: no chunk is read)."""
    import warnings  # noqa: PLC0415

    from zarr.core.buffer import default_buffer_prototype  # noqa: PLC0415
    from zarr.core.sync import sync  # noqa: PLC0415

    from .store_record import StoreRecord, changed_units, unit_shape  # noqa: PLC0415

    arr = group[lev.path]
    grid = tuple(-(-n // u) for n, u in zip(lev.shape, unit_shape(lev)))
    files = _brick_array(group, lev, entry["files"], "files", grid + (3,), np.int64, location)
    local = None if local_root is None else Path(local_root) / lev.path
    changed, _ = changed_units(arr, local, lev, files, lead)

    def key_of(u):
        return arr.metadata.encode_chunk_key((0,) * lead + tuple(u))

    def read_bytes(key):
        if local is not None:
            try:
                return (local / key).read_bytes()
            except FileNotFoundError:
                return None
        got = sync((arr.store_path / key).get(prototype=default_buffer_prototype()))
        return None if got is None else got.to_bytes()

    record = StoreRecord(lev, files, changed, entry.get("checksum", "crc32c"), read_bytes, key_of)
    if changed.any():
        keys = [f"{lev.path}/{key_of(u)}" for u in zip(*np.nonzero(changed))]
        text = (f"{location}: level {lev.index} (array {lev.path!r}): {len(keys)} of {changed.size} chunk files "
                f"changed or damaged after conversion (size or modification time differs from the store's record, "
                f"e.g. {', '.join(keys[:3])}): the stored min/max of their {int(record.stale.sum())} bricks may be "
                "stale. Re-run warpvol convert (wv.save_ome_zarr) on the source to rebuild the store")
        if strict is True:
            raise StoreError(text + "; strict=None reads those bricks as unknown (never skipped as empty)",
                             array_path=lev.path, chunk_key=keys[0])
        warnings.warn(text + "; until then those bricks are read, never skipped as empty (strict=True refuses "
                      "the store)", stacklevel=4)
    return record


def is_chunked_array(obj) -> bool:
    """True for a zarr.Array or a dask array (what :func:`warpvol.multiscale.wrap_array` takes)."""
    module = type(obj).__module__ or ""
    return module.split(".")[0] in ("zarr", "dask") and hasattr(obj, "chunks") and hasattr(obj, "shape") \
        and getattr(obj, "ndim", None) is not None and type(obj).__name__ != "Group"

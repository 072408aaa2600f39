"""The :class:`MultiscaleVolume`: a volume kept in a chunked store, read one brick at a time.

A MultiscaleVolume holds metadata only: per level (0 the finest) the shape, dtype, chunk shape
and geometry (a :class:`Level`, in :class:`~warpvol.Volume`'s VTK ``ImageData`` conventions).
Voxels are read when asked for: one brick (one chunk of the store, the unit it decodes) with
:meth:`~MultiscaleVolume.read_brick`, a box with :meth:`~MultiscaleVolume.read_region`, a whole
level as a :class:`~warpvol.Volume` with :meth:`~MultiscaleVolume.to_volume`.

Bricks that were never written read as the store's fill value, as Zarr does by design; a
chunk that the store's brick list (written by :func:`warpvol.save_ome_zarr`) says holds data
but is missing is *lost* and raises :class:`~warpvol.StoreError` (see ``strict``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import product
from typing import Any

import numpy as np

from .io._common import frozen
from .io.brick_checks import check_lost, check_range, verify_record
from .io.levels import Level, _nbytes_text, _range_of  # noqa: F401  (_nbytes_text: streaming's name for it)
from .io.omezarr import read_store
from .io.zarr_chunks import ArrayReader, TensorstoreReader, ZarrReader, is_chunked_array, read_brick_arrays
from .limits import fits_in_memory
from .volume import Volume

__all__ = ["Level", "MultiscaleVolume", "open_multiscale"]


@dataclass(eq=False)
class _BrickList:
    """Per level, the brick ranges and written flags: stored (read once) or computed (cached)."""

    stored: dict = field(default_factory=dict)  # level -> {"range": path, "written": path}
    arrays: dict = field(default_factory=dict)  # level -> (range (gz, gy, gx, 2) float64, written bool)
    computed: dict = field(default_factory=dict)  # (level, brick) -> (lo, hi)
    records: dict = field(default_factory=dict)  # level -> io.store_record.StoreRecord (or None)
    local_root: Any = None  # the store's folder on a local disk (its files are stat'ed against the record)
    lead: int = 0  # leading length-1 axes of the store's arrays


class MultiscaleVolume:
    """A volume at several resolutions in a chunked store; nothing is read until asked for.

    Made by :func:`open_multiscale` (or ``wv.load("scan.ome.zarr")``); not built directly.

    Args (of :func:`open_multiscale`, kept here):
        strict: How a chunk that is not in the store is read. ``None`` (the default): checked
            against the store's brick list when it has one (a chunk listed as written but missing
            is lost: :class:`~warpvol.StoreError`; one never written reads as the fill value),
            as Zarr does (the fill value) when it has none. ``True``: as ``None``, and with no
            brick list every chunk must be present; bricks read are also checked against their
            stored min/max. ``False``: every missing chunk reads as the fill value.

    Attributes:
        levels: The :class:`Level` s, finest first.
        modality, metadata: As :class:`~warpvol.Volume`'s (``metadata["source"]`` names the store).
    """

    def __init__(self, levels, reader, *, modality=None, metadata=None, strict: bool | None = None,
                 bricks: dict | None = None, store=None):
        if not levels:
            raise ValueError("a MultiscaleVolume needs at least one level")
        if strict not in (None, True, False):
            raise ValueError(f"strict must be None, True or False, got {strict!r}")
        self.levels = tuple(levels)
        self.modality = modality
        self.metadata = dict(metadata or {})
        self.strict = strict
        self._reader = reader
        self._store = store  # the zarr group the brick arrays are read from
        self._bricks = _BrickList(stored=dict(bricks or {}))

    # -- geometry: level 0's, so Camera.orbit(ms) frames it as it frames a Volume ---------------
    def __len__(self) -> int:
        return len(self.levels)

    @property
    def nlevels(self) -> int:
        return len(self.levels)

    def level(self, level: int) -> Level:
        """The :class:`Level` numbered ``level`` (0 the finest; negative counts from the coarsest)."""
        try:
            return self.levels[int(level)]
        except (IndexError, TypeError, ValueError):
            raise IndexError(f"level {level!r} does not exist: this volume has levels 0..{len(self.levels) - 1}") \
                from None

    def __getattr__(self, name):
        # shape, dims, dtype, spacing, origin, direction, bounds, center, length, index_to_world, ...
        if name in ("shape", "dims", "dtype", "spacing", "origin", "direction", "bounds", "center", "length",
                    "extent_mm", "index_to_world", "world_to_index", "chunk_shape", "grid_shape"):
            return getattr(self.levels[0], name)
        raise AttributeError(f"'MultiscaleVolume' object has no attribute {name!r}")

    # -- reading voxels ------------------------------------------------------------------------
    def read_region(self, level: int, start, stop) -> np.ndarray:
        """Voxels ``[start, stop)`` (z, y, x indices) of ``level`` as a new array of the level's dtype."""
        lev = self.level(level)
        start = tuple(int(s) for s in start)
        stop = tuple(int(s) for s in stop)
        if len(start) != 3 or len(stop) != 3 or any(not 0 <= a < b <= n for a, b, n in zip(start, stop, lev.shape)):
            raise IndexError(f"region {start}..{stop} is not a non-empty box inside level {lev.index}'s shape "
                             f"{lev.shape} (z, y, x)")
        written = self.brick_written(lev.index)  # (the store's record is checked here, once per level)
        record = self._bricks.records.get(lev.index)
        if record is not None:
            self._verify(lev, record, start, stop)
        if self.strict is False:  # Zarr's reading: the fill value for whatever is missing
            return self._reader.read(lev, [(start, stop, False)])[0]
        if written is None:
            # No brick list: required means "every chunk present", for strict=True only.
            return self._reader.read(lev, [(start, stop, self.strict is True)], listed=False)[0]
        lo = [a // c for a, c in zip(start, lev.chunk_shape)]
        hi = [-(-b // c) for b, c in zip(stop, lev.chunk_shape)]
        sub = written[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
        if sub.all() or not sub.any():
            boxes = [(start, stop, bool(sub.all()))]
        else:  # some chunks hold data, some were never written: each is read as what it is
            boxes = []
            for b in product(*(range(a, z) for a, z in zip(lo, hi))):
                s = tuple(max(i * c, a) for i, c, a in zip(b, lev.chunk_shape, start))
                e = tuple(min((i + 1) * c, z) for i, c, z in zip(b, lev.chunk_shape, stop))
                boxes.append((s, e, bool(written[b])))
        pieces = self._reader.read(lev, boxes)
        if not self._reader.refuses_missing_chunks:
            self._check_lost(lev, boxes, pieces, written)
        if len(pieces) == 1:
            return pieces[0]
        out = np.empty(tuple(b - a for a, b in zip(start, stop)), dtype=lev.dtype)
        for (s, e, _), piece in zip(boxes, pieces):
            out[tuple(slice(a - o, b - o) for a, b, o in zip(s, e, start))] = piece
        return out

    def _verify(self, lev: Level, record, start, stop) -> None:
        verify_record(self, lev, record, start, stop)

    def _check_lost(self, lev: Level, boxes, pieces, written) -> None:
        check_lost(self, lev, boxes, pieces)

    def read_brick(self, level: int, index, *, apron: int = 0, pad: bool = False) -> np.ndarray:
        """The voxels of brick ``index`` (its (z, y, x) position in :attr:`Level.grid_shape`).

        Args:
            level: Level number.
            index: Brick (z, y, x) index.
            apron: Voxels of the neighbouring bricks to add on every side (for trilinear
                filtering and central-difference gradients at the brick's faces).
            pad: False: the brick and apron clipped to the level (shape
                ``stop - start`` of :meth:`Level.brick_bounds`). True: always
                ``chunk_shape + 2 * apron``; outside the level the nearest voxel inside is
                repeated (clamp to edge, as the renderer samples at the volume's boundary).
        """
        lev = self.level(level)
        start, stop = lev.brick_bounds(index, apron)
        data = self.read_region(lev.index, start, stop)
        if self.strict is True:
            self._check_range(lev, lev._brick_index(index), data, apron)
        if not pad:
            return data
        index = lev._brick_index(index)
        want_lo = [b * c - apron for b, c in zip(index, lev.chunk_shape)]
        want_hi = [(b + 1) * c + apron for b, c in zip(index, lev.chunk_shape)]
        widths = [(a - w, h - b) for a, b, w, h in zip(start, stop, want_lo, want_hi)]
        return np.pad(data, widths, mode="edge") if any(map(any, widths)) else data

    def _check_range(self, lev: Level, index, data: np.ndarray, apron: int) -> None:
        check_range(self, lev, index, data, apron)

    def to_volume(self, level: int = 0) -> Volume:
        """Level ``level`` read whole into a :class:`~warpvol.Volume` (in-core rendering of any level).

        Raises:
            MemoryError: the level is larger than half the memory available now; pick a coarser one.
        """
        lev = self.level(level)
        if not fits_in_memory(lev.nbytes):
            raise MemoryError(f"level {lev.index} of {self.metadata.get('source')} is {_nbytes_text(lev.nbytes)}, "
                              f"more than half the memory available; {self._fitting_hint()}")
        data = frozen(self.read_region(lev.index, (0, 0, 0), lev.shape))
        meta = dict(self.metadata, level=lev.index)
        return Volume(data, spacing=lev.spacing, origin=lev.origin, direction=lev.direction, modality=self.modality,
                      metadata=meta)

    def _fitting_hint(self) -> str:
        fit = [lev.index for lev in self.levels if fits_in_memory(lev.nbytes)]
        sizes = ", ".join(f"{lev.index}: {lev.dims} {_nbytes_text(lev.nbytes)}" for lev in self.levels)
        pick = f"level {fit[0]} fits (to_volume({fit[0]}), or load(..., level={fit[0]}))" if fit else "none fits"
        return f"levels {sizes}; {pick}"

    # -- per-brick min / max ----------------------------------------------------------------------
    def brick_written(self, level: int) -> np.ndarray | None:
        """The store's brick list for ``level``: (gz, gy, gx) bool, True where the chunk holds data
        (False: never written, reads as the fill value, or stale: :meth:`stale_bricks`, read as it
        is); None when the store has none."""
        got = self._stored_arrays(self.level(level).index)
        return None if got is None else got[1]

    def _stored_ranges(self, level: int):
        return self._stored_arrays(level)

    def _stored_arrays(self, level: int):
        if level in self._bricks.arrays:
            return self._bricks.arrays[level]
        entry = self._bricks.stored.get(level)
        if entry is None:
            return None
        ranges, written, record = read_brick_arrays(
            self._store, self.levels[level], entry, self.metadata.get("source"), strict=self.strict,
            local_root=self._bricks.local_root, lead=self._bricks.lead)
        self._bricks.records[level] = record
        self._bricks.arrays[level] = (ranges, written)
        return ranges, written

    def stale_bricks(self, level: int) -> np.ndarray | None:
        """(gz, gy, gx) bool: bricks in files changed since conversion (their stored min/max is not
        trusted: computed from the data when asked for); None when the store keeps no record."""
        lev = self.level(level)
        if self._stored_arrays(lev.index) is None:
            return None
        record = self._bricks.records.get(lev.index)
        return None if record is None else record.stale

    def has_stored_ranges(self, level: int) -> bool:
        """True when the store holds ``level``'s per-brick min/max (written at conversion)."""
        return self.level(level).index in self._bricks.stored

    def brick_range(self, level: int, index) -> tuple[float, float]:
        """(min, max) of brick ``index``'s finite values (NaN, NaN when none is): stored at
        conversion, else computed from the brick on first request and cached."""
        lev = self.level(level)
        index = lev._brick_index(index)
        stored = self._stored_arrays(lev.index)
        stale = self.stale_bricks(lev.index)
        if stored is not None and (stale is None or not stale[index]):
            lo, hi = stored[0][index]
            return float(lo), float(hi)
        key = (lev.index, index)
        if key not in self._bricks.computed:
            self._bricks.computed[key] = _range_of(self.read_brick(lev.index, index))
        return self._bricks.computed[key]

    def brick_ranges(self, level: int) -> np.ndarray:
        """(gz, gy, gx, 2) float64 min/max of every brick of ``level`` (stored, or computed: that
        reads the whole level once, a brick at a time)."""
        ranges, known = self.known_brick_ranges(level, compute=True)
        return ranges

    def known_brick_ranges(self, level: int, *, compute: bool) -> tuple[np.ndarray, np.ndarray]:
        """(ranges as :meth:`brick_ranges`, known (gz, gy, gx) bool). Stored ranges are known except
        for stale bricks (:meth:`stale_bricks`); the others are computed from the data with
        ``compute`` (reading those bricks), else NaN and not known."""
        lev = self.level(level)
        stored = self._stored_arrays(lev.index)
        stale = self.stale_bricks(lev.index)
        if stored is not None and (stale is None or not stale.any()):
            return stored[0], np.ones(lev.grid_shape, dtype=bool)
        out = np.full(lev.grid_shape + (2,), np.nan) if stored is None else np.array(stored[0])
        todo = np.ones(lev.grid_shape, dtype=bool) if stored is None else stale
        if compute:
            for b in zip(*np.nonzero(todo)):
                out[b] = self.brick_range(lev.index, b)
        out.flags.writeable = False
        return out, ~todo if not compute else np.ones(lev.grid_shape, dtype=bool)

    @property
    def value_range(self) -> tuple[float, float]:
        """(min, max) of level 0's finite values, from its brick ranges (see :meth:`brick_ranges`)."""
        r = self.brick_ranges(0)
        if np.all(np.isnan(r)):
            return (0.0, 0.0)
        return float(np.nanmin(r[..., 0])), float(np.nanmax(r[..., 1]))

    # -- text ------------------------------------------------------------------------------------
    def __repr__(self) -> str:
        base = self.levels[0]
        sp = ", ".join(f"{s:.4g}" for s in base.spacing)
        return (f"MultiscaleVolume(levels={len(self.levels)}, dims={base.dims}, spacing=({sp}) mm, "
                f"dtype={base.dtype}, chunks={base.chunk_shape[::-1]}, modality={self.modality!r})")

    def describe(self) -> str:
        """Multi-line summary (what ``warpvol info`` prints): levels, geometry, bricks, store."""
        base = self.levels[0]
        lines = [f"levels     {len(self.levels)} (OME-Zarr {self.metadata.get('ome_zarr_version', '?')})"]
        for lev in self.levels:
            nx, ny, nz = lev.dims
            shard = "" if lev.shard_shape is None else f", shards {'×'.join(map(str, lev.shard_shape[::-1]))}"
            ranges = ", min/max stored" if self.has_stored_ranges(lev.index) else ""
            lines.append(f"  {lev.index}: {nx} × {ny} × {nz}, spacing "
                         f"{' × '.join(f'{s:.4g}' for s in lev.spacing)} mm, bricks "
                         f"{'×'.join(map(str, lev.chunk_shape[::-1]))} ({lev.nbricks}){shard}{ranges}, "
                         f"{_nbytes_text(lev.nbytes)}")
        lines += ["origin     ({:.4g}, {:.4g}, {:.4g}) mm".format(*base.origin)]
        if not np.allclose(base.direction, np.eye(3)):
            cols = ", ".join("({:.4g}, {:.4g}, {:.4g})".format(*base.direction[:, a]) for a in range(3))
            lines.append(f"direction  i, j, k axes along {cols}")
        lines += [f"dtype      {base.dtype}", f"modality   {self.modality or 'unknown'}"]
        if self.metadata.get("source"):
            lines.append(f"source     {self.metadata['source']}")
        return "\n".join(lines)


def open_multiscale(source, *, strict: bool | None = None, cache_bytes: int = 256 << 20, spacing=None, origin=None,
                    direction=None, modality: str | None = None) -> MultiscaleVolume:
    """Open an OME-Zarr image (or wrap one chunked array) as a :class:`MultiscaleVolume`; reads metadata only.

    Args:
        source: A path to an OME-Zarr 0.4 / 0.5 image (``scan.ome.zarr``), a zarr ``Store`` or
            ``Group`` holding one; or one chunked array (a ``zarr.Array`` or a dask array,
            indexed (z, y, x)): a MultiscaleVolume of one level whose bricks are its chunks.
        strict: How missing chunks are read (see :class:`MultiscaleVolume`).
        cache_bytes: Decoded chunks kept in memory (tensorstore's cache; a local store only), so
            that bricks read with an apron do not decode their neighbours again.
        spacing, origin, direction, modality: For an array only (a store carries its own):
            (x, y, z) mm, the 3×3 direction matrix, and the modality.

    Raises:
        ImportError: the zarr extra is missing (``pip install 'warpvol[zarr]'``).
        StoreError: not an OME-Zarr image warpvol can read; the message names the store and array.
    """
    geometry = {"spacing": spacing, "origin": origin, "direction": direction}
    if is_chunked_array(source):
        return wrap_array(source, strict=strict, modality=modality, **geometry)
    given = sorted(k for k, v in dict(geometry, modality=modality).items() if v is not None)
    if given:
        raise ValueError(f"{', '.join(given)} cannot be given with an OME-Zarr store: it carries its own geometry")
    return open_store(source, strict=strict, cache_bytes=cache_bytes)


def open_store(source, *, strict, cache_bytes: int):
    """A MultiscaleVolume of an OME-Zarr image (path, Store or Group); metadata only is read."""
    info = read_store(source)
    if info.local_root is not None:
        reader = TensorstoreReader(info, cache_bytes)
    else:
        group = info.group
        reader = ZarrReader(lambda lev: group[lev.path], info.location, info.squeeze)
    ms = MultiscaleVolume(info.levels, reader, modality=info.modality, metadata=info.metadata, strict=strict,
                          bricks=info.bricks, store=info.group)
    ms._bricks.local_root, ms._bricks.lead = info.local_root, info.squeeze  # where the record's files are
    return ms


def _regular_chunks(array) -> tuple[int, int, int]:
    chunks = array.chunks
    if chunks and isinstance(chunks[0], tuple):  # dask: per-axis chunk lengths
        sizes = []
        for axis, lengths in enumerate(chunks):
            if any(n != lengths[0] for n in lengths[:-1]) or lengths[-1] > lengths[0]:
                raise ValueError(f"the dask array's chunks along axis {axis} are irregular ({lengths[:6]}...); "
                                 "rechunk it to one size per axis first: array.rechunk((64, 64, 64))")
            sizes.append(int(lengths[0]))
        return tuple(sizes)
    return tuple(int(c) for c in chunks)


def wrap_array(array, *, strict, spacing=None, origin=None, direction=None, modality=None):
    """A one-level MultiscaleVolume over a zarr.Array or dask array indexed (z, y, x); reads nothing."""
    if array.ndim != 3:
        raise ValueError(f"a chunked array must be 3-D (z, y, x), got shape {tuple(array.shape)}")
    spacing = (1.0, 1.0, 1.0) if spacing is None else spacing
    origin = (0.0, 0.0, 0.0) if origin is None else origin
    sp = np.asarray(spacing, dtype=np.float64).reshape(-1)
    og = np.asarray(origin, dtype=np.float64).reshape(-1)
    shards = getattr(array, "shards", None)
    zarr_array = type(array).__module__.split(".")[0] == "zarr"
    fill = getattr(array, "fill_value", None)
    lev = Level(index=0, path=str(getattr(array, "path", "") or "") or "(array)", shape=tuple(array.shape),
                dtype=array.dtype, chunk_shape=_regular_chunks(array), shard_shape=shards, fill_value=fill or 0,
                scale=tuple(sp[::-1]) if sp.shape == (3,) else (1.0,) * 3,
                translation=tuple(og[::-1]) if og.shape == (3,) else (0.0,) * 3,
                spacing=spacing, origin=origin, direction=direction)
    location = f"{type(array).__module__.split('.')[0]} array"
    if zarr_array:
        location = str(array.store_path)
        reader = ZarrReader(lambda _lev: array, location)
    else:
        reader = ArrayReader(array, location)
    return MultiscaleVolume([lev], reader, modality=modality, strict=strict,
                            metadata={"source": location, "wrapped": type(array).__qualname__})

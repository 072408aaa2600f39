"""The checks a :class:`~warpvol.MultiscaleVolume` makes of what it reads against the store's brick
list and record (kept out of :mod:`warpvol.multiscale`): a chunk lost, changed or damaged is a
:class:`~warpvol.StoreError` naming it, never a silently wrong brick."""

from __future__ import annotations

from itertools import product

import numpy as np

from .levels import _range_of
from .omezarr import StoreError


def verify_record(ms, lev, record, start, stop) -> None:
    """The chunk files under the box have the bytes the store's record says (a 0.4 store's only
    checksum: :meth:`~warpvol.io.store_record.StoreRecord.verify`)."""
    from .store_record import ChunkDigestError  # noqa: PLC0415

    try:
        record.verify(start, stop)
    except ChunkDigestError as exc:
        key = f"{lev.path}/{exc.key}"
        raise StoreError(
            f"{ms.metadata.get('source')}: level {lev.index} (array {lev.path!r}), chunk {key} cannot be read "
            f"or decoded (a damaged chunk file: {exc}); copy the store again or re-convert",
            array_path=lev.path, chunk_key=key) from exc


def check_lost(ms, lev, boxes, pieces) -> None:
    """A whole chunk listed as written that reads back as nothing but the fill value was lost
    (a writer skips only chunks that are all fill value): what a reader without per-chunk
    existence checks (an inner chunk of a shard, read through zarr-python) would not see."""
    for (s, e, required), piece in zip(boxes, pieces):
        if not required:
            continue
        for b in product(*(range(a // c, -(-z // c)) for a, z, c in zip(s, e, lev.chunk_shape))):
            cs, ce = lev.brick_bounds(b)
            if all(a <= x and y <= z for a, x, y, z in zip(s, cs, ce, e)):
                chunk = piece[tuple(slice(x - a, y - a) for a, x, y in zip(s, cs, ce))]
                if np.all(chunk == lev.fill_value):
                    key = ms._reader.chunk_key(lev, b)
                    raise StoreError(
                        f"{ms.metadata.get('source')}: level {lev.index} (array {lev.path!r}), chunk {key}: "
                        f"the store's brick list says it holds data, but it reads back as the fill value "
                        f"{lev.fill_value!r} everywhere: the chunk is lost (copy the store again or re-convert)",
                        array_path=lev.path, chunk_key=key)


def check_range(ms, lev, index, data: np.ndarray, apron: int) -> None:
    """strict=True: a brick read holds the values its stored min/max says."""
    ranges = ms._stored_ranges(lev.index)
    if ranges is None:
        return
    start, stop = lev.brick_bounds(index, apron)
    cs, ce = lev.brick_bounds(index)
    own = data[tuple(slice(a - o, b - o) for a, b, o in zip(cs, ce, start))]
    got = _range_of(own)
    want = tuple(ranges[0][index])
    if not all(g == w or (np.isnan(g) and np.isnan(w)) for g, w in zip(got, want)):
        key = ms._reader.chunk_key(lev, index)
        raise StoreError(
            f"{ms.metadata.get('source')}: level {lev.index} (array {lev.path!r}), chunk {key}: values "
            f"{got[0]:g}..{got[1]:g}, but the store's brick list says {want[0]:g}..{want[1]:g}: the chunk was "
            "changed or damaged after conversion", array_path=lev.path, chunk_key=key)

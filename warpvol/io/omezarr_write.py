"""Write a :class:`~warpvol.Volume` as an OME-Zarr image with a pyramid: :func:`save_ome_zarr`.

Layout (0.5, zarr v3; 0.4 is the same on zarr v2, without shards)::

    scan.ome.zarr/            group: attributes "ome" (multiscales, validated by ome-zarr-models)
      0/ 1/ 2/ ...            and "warpvol" (direction, modality, metadata, pyramid, brick arrays)
      warpvol/levels/K/range    (gz, gy, gx, 2) min/max of each chunk's finite values (float64)
      warpvol/levels/K/written  (gz, gy, gx) bool: the chunk holds data (False: all fill value, not stored)
      warpvol/levels/K/files    per shard (or chunk) file: size, mtime_ns, CRC-32 (warpvol.io.store_record)

Every chunk of a 0.5 store ends in zarr v3's ``crc32c`` checksum; a 0.4 store's chunks are checked
against the ``files`` record instead (zarr v2 has no checksum tensorstore reads).

The pyramid: each level halves (by the mean of each 2-voxel pair, ``pyramid="mean"``, or by
keeping every other voxel, ``"decimate"``) the axes whose spacing is under twice the level's
finest, so anisotropic scans get closer to isotropic first; an axis of one voxel is never
halved; an odd length rounds up (the last voxel's pair is itself). A mean level's voxel lies at
the centre of the voxels it averages: translation grows by half the finer spacing.

The store is written to ``<path>.partial`` and renamed when complete, so a name ending in
``.ome.zarr`` is never a half-written store.
"""

from __future__ import annotations

import json
import math
import shutil
from itertools import product
from pathlib import Path

import numpy as np

from .omezarr import WARPVOL_KEY, WARPVOL_LAYOUT, read_store, require_zarr
from .store_record import CODEC, RECORD, record_level

__all__ = ["PYRAMIDS", "pyramid_factors", "save_ome_zarr"]

#: How each level is made from the one before.
PYRAMIDS = ("mean", "decimate")


def _triple(name: str, value, default) -> tuple[int, int, int]:
    value = default if value is None else value
    items = (value,) * 3 if isinstance(value, (int, np.integer)) else tuple(value)
    if len(items) != 3 or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1 for v in items):
        raise ValueError(f"{name} must be a positive integer or 3 of them (z, y, x), got {value!r}")
    return tuple(int(v) for v in items)


def pyramid_factors(shape, spacing_zyx, chunks, levels="auto") -> list[tuple[int, int, int]]:
    """Per level after the first, the (z, y, x) factor (1 or 2) it is reduced by.

    An axis is halved when it is longer than one voxel and its spacing is under twice the
    smallest of the level. ``levels="auto"`` goes on until the level fits in one chunk;
    an int asks for that many levels in all (1: no pyramid).
    """
    shape, spacing = list(shape), list(spacing_zyx)
    out = []
    while True:
        if levels == "auto":
            if all(n <= c for n, c in zip(shape, chunks)):
                return out
        elif len(out) + 1 >= levels:
            return out
        finest = min(s for s, n in zip(spacing, shape) if n > 1) if any(n > 1 for n in shape) else None
        f = tuple(2 if n > 1 and s < 2 * finest else 1 for n, s in zip(shape, spacing)) if finest else (1, 1, 1)
        if f == (1, 1, 1):
            if levels == "auto":
                return out
            raise ValueError(f"levels={levels}: a {tuple(shape)} level cannot be halved again; at most "
                             f"{len(out) + 1} levels for this volume")
        out.append(f)
        shape = [-(-n // k) for n, k in zip(shape, f)]
        spacing = [s * k for s, k in zip(spacing, f)]


def _reduce(data: np.ndarray, factors, how: str) -> np.ndarray:
    """One pyramid step: 2× mean (rounded to the dtype for integers) or 2× decimation."""
    if how == "decimate":
        return np.ascontiguousarray(data[tuple(slice(None, None, f) for f in factors)])
    pad = [(0, (-n) % f) for n, f in zip(data.shape, factors)]
    src = np.pad(data, pad, mode="edge") if any(p for _, p in pad) else data
    shape = []
    for n, f in zip(src.shape, factors):
        shape += [n // f, f]
    acc = src.reshape(shape).mean(axis=(1, 3, 5), dtype=np.float64)
    if data.dtype.kind in "iu":
        info = np.iinfo(data.dtype)
        return np.clip(np.rint(acc), info.min, info.max).astype(data.dtype)
    return acc.astype(data.dtype)


def _json_safe(meta: dict) -> dict:
    """The metadata entries JSON holds as they are (strings, numbers, bools, lists of them)."""
    out = {}
    for key, value in meta.items():
        try:
            if json.loads(json.dumps(value, allow_nan=False)) == value:
                out[str(key)] = value
        except (TypeError, ValueError):
            continue
    return out


def _attrs(version: str, levels_meta, name: str, extra: dict) -> dict:
    """The group attributes: OME multiscales built and validated by ome-zarr-models, plus ``warpvol``."""
    if version == "0.5":
        from ome_zarr_models.v05.axes import Axis  # noqa: PLC0415
        from ome_zarr_models.v05.image import ImageAttrs  # noqa: PLC0415
        from ome_zarr_models.v05.multiscales import Dataset, Multiscale  # noqa: PLC0415
    else:
        from ome_zarr_models.v04.axes import Axis  # noqa: PLC0415
        from ome_zarr_models.v04.image import ImageAttrs  # noqa: PLC0415
        from ome_zarr_models.v04.multiscales import Dataset, Multiscale  # noqa: PLC0415
    axes = [Axis(name=a, type="space", unit="millimeter") for a in "zyx"]
    datasets = tuple(Dataset.build(path=p, scale=list(s), translation=list(t)) for p, s, t in levels_meta)
    kw = {"version": "0.4"} if version == "0.4" else {}
    ms = Multiscale(axes=axes, datasets=datasets, name=name, type=extra["pyramid"], **kw)
    ome = (ImageAttrs(multiscales=[ms], version="0.5") if version == "0.5" else ImageAttrs(multiscales=[ms]))
    ome = ome.model_dump(mode="json", by_alias=True, exclude_none=True)
    return {"ome": ome, WARPVOL_KEY: extra} if version == "0.5" else {**ome, WARPVOL_KEY: extra}


def check_target(path, overwrite: bool) -> Path:
    out = Path(path)
    if not out.name.lower().endswith(".zarr"):
        raise ValueError(f"{str(path)!r}: an OME-Zarr store's name must end in .zarr (e.g. scan.ome.zarr)")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"{str(path)!r}: the folder {str(out.parent)!r} does not exist; create it first")
    if out.exists():
        if not overwrite:
            raise FileExistsError(f"{out} exists; pass overwrite=True (warpvol convert --overwrite) to replace it")
        from .zarr_tree import foreign_entries  # noqa: PLC0415

        foreign = foreign_entries(out) if out.is_dir() and not out.is_symlink() else None
        if foreign is None:
            raise FileExistsError(f"{out} exists and is not a zarr store: not replacing it (remove it yourself)")
        if foreign:  # replacing the store would delete them with it
            names = ", ".join(str(f.relative_to(out)) for f in foreign)
            raise FileExistsError(f"{out} holds files that are not part of its zarr store ({names}); not replacing "
                                  "it: move them out of the folder, or write to another name")
    return out


def save_ome_zarr(volume, path, *, levels="auto", version: str = "0.5", chunks=64, shards="auto",
                  pyramid: str = "mean", overwrite: bool = False, progress=True) -> Path:
    """Write ``volume`` as an OME-Zarr image with a pyramid and per-brick min/max.

    Args:
        volume: A :class:`~warpvol.Volume` (or anything :func:`warpvol.as_volume` takes).
        path: The store to write, a folder name ending in ``.zarr`` (``scan.ome.zarr``).
        levels: ``"auto"`` (halve until a level fits in one chunk) or the number of levels (1: none).
        version: ``"0.5"`` (zarr v3, sharding allowed) or ``"0.4"`` (zarr v2).
        chunks: Chunk (brick) edge in voxels, an int or (z, y, x); clipped to the level's shape.
        shards: 0.5 only: ``"auto"`` (4 chunks per shard edge: 64 files fewer per 64 chunks),
            None (no sharding), or the shard shape (a multiple of ``chunks``).
        pyramid: ``"mean"`` (2× box mean: intensities) or ``"decimate"`` (every other voxel: labels).
        overwrite: Replace an existing zarr store at ``path``; a folder that is not one, or that
            holds files besides the store's metadata and chunks, is refused (those files named).
        progress: A tqdm bar on stderr (True), none (False), or ``progress(done, total, stage)``.

    Returns:
        ``path``. Geometry round-trips exactly: level 0's OME scale and translation are the
        spacing and origin (z, y, x), the direction is in the ``warpvol`` attribute (other
        viewers see the volume axis-aligned, at the right position and spacing).
    """
    zarr = require_zarr()
    from warpvol.inputs import as_volume  # noqa: PLC0415

    if version not in ("0.4", "0.5"):
        raise ValueError(f"version must be '0.5' (zarr v3) or '0.4' (zarr v2), got {version!r}")
    if pyramid not in PYRAMIDS:
        raise ValueError(f"pyramid must be one of {', '.join(PYRAMIDS)}, got {pyramid!r}")
    if not (levels == "auto" or (isinstance(levels, (int, np.integer)) and not isinstance(levels, bool)
                                 and levels >= 1)):
        raise ValueError(f"levels must be 'auto' or an integer >= 1, got {levels!r}")
    chunks = _triple("chunks", chunks, 64)
    if shards == "auto":
        shards = None if version == "0.4" else tuple(4 * c for c in chunks)
    elif shards is not None:
        if version == "0.4":
            raise ValueError("shards need OME-Zarr 0.5 (zarr v3); zarr v2 (0.4) has no sharding")
        shards = _triple("shards", shards, None)
        if any(s % c for s, c in zip(shards, chunks)):
            raise ValueError(f"shards {shards} must be a multiple of chunks {chunks} on every axis")
    vol = as_volume(volume, "save_ome_zarr")
    out = check_target(path, overwrite)
    factors = pyramid_factors(vol.shape, vol.spacing[::-1], chunks, levels)
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)  # our own leftover of an interrupted write (the name is ours alone)
    try:
        _write(zarr, vol, partial, version, chunks, shards, factors, pyramid, progress)
        read_store(partial)  # what we wrote reads back as a valid image (ome-zarr-models, level checks)
        if out.exists():
            shutil.rmtree(out)
        partial.rename(out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return out


def _write(zarr, vol, root: Path, version, chunks, shards, factors, how, progress) -> None:
    fmt = 3 if version == "0.5" else 2
    group = zarr.open_group(str(root), mode="w", zarr_format=fmt)
    data = np.asarray(vol.data)
    scale = np.asarray(vol.spacing[::-1], dtype=np.float64)
    translation = np.asarray(vol.origin[::-1], dtype=np.float64)
    shapes = [data.shape]
    for f in factors:
        shapes.append(tuple(-(-n // k) for n, k in zip(shapes[-1], f)))
    lev_chunks = [tuple(min(c, n) for c, n in zip(chunks, s)) for s in shapes]
    lev_units = [lev_chunks[k] if shards is None else
                 tuple(min(-(-sh // c) * c, -(-n // c) * c) for sh, c, n in zip(shards, lev_chunks[k], s))
                 for k, s in enumerate(shapes)]
    total = sum(math.prod(-(-n // u) for n, u in zip(s, un)) for s, un in zip(shapes, lev_units))
    bar = _progress(progress, total, root, "chunk" if shards is None else "shard")
    meta, bricks, done = [], {}, 0
    try:
        for k, shape in enumerate(shapes):
            if k:
                f = factors[k - 1]
                data = _reduce(data, f, how)
                if how == "mean":
                    translation = translation + 0.5 * (np.asarray(f) - 1) * scale
                scale = scale * np.asarray(f)
            assert data.shape == shape
            meta.append((str(k), scale.tolist(), translation.tolist()))
            kw = {"dimension_names": ["z", "y", "x"]} if fmt == 3 else \
                {"chunk_key_encoding": {"name": "v2", "separator": "/"}}
            if shards is not None:
                kw["shards"] = lev_units[k]
            if fmt == 3:  # a CRC-32C in every chunk: tensorstore and zarr-python refuse one that changed on disk
                from zarr.codecs import Crc32cCodec, ZstdCodec  # noqa: PLC0415

                kw["compressors"] = [ZstdCodec(), Crc32cCodec()]
            arr = group.create_array(str(k), shape=shape, chunks=lev_chunks[k], dtype=data.dtype, fill_value=0, **kw)
            grid = tuple(-(-n // c) for n, c in zip(shape, lev_chunks[k]))
            ranges = np.full(grid + (2,), np.nan)
            written = np.zeros(grid, dtype=bool)
            unit = lev_units[k]
            for u in product(*(range(-(-n // x)) for n, x in zip(shape, unit))):
                box = tuple(slice(i * x, min((i + 1) * x, n)) for i, x, n in zip(u, unit, shape))
                block = data[box]
                arr[box] = block  # a whole shard (or chunk) at a time: nothing is read back
                _chunk_stats(block, [b.start for b in box], lev_chunks[k], ranges, written)
                done += 1
                bar(done, total, f"level {k}")
            sub = group.require_group(f"warpvol/levels/{k}")
            files = record_level(arr, root / str(k), shape, unit)  # the level's files are complete now
            for name, values in (("range", ranges), ("written", written), ("files", files)):
                sub.create_array(name, shape=values.shape, chunks=values.shape, dtype=values.dtype,
                                 fill_value={"b": False, "f": np.nan}.get(values.dtype.kind, -1))[...] = values
            bricks[str(k)] = {name: f"warpvol/levels/{k}/{name}" for name in ("range", "written", "files")}
            bricks[str(k)]["checksum"] = CODEC if fmt == 3 else RECORD
    finally:
        bar(None, total, "done")
    extra = {"layout": WARPVOL_LAYOUT, "direction": np.asarray(vol.direction).tolist(), "modality": vol.modality,
             "pyramid": how, "metadata": _json_safe(vol.metadata), "bricks": bricks}
    group.attrs.update(_attrs(version, meta, root.name[: -len(".partial")], extra))


def _chunk_stats(block: np.ndarray, start, chunks, ranges: np.ndarray, written: np.ndarray) -> None:
    """Min/max of the finite values and 'holds data' (any voxel not the fill value 0) of each chunk in ``block``."""
    for off in product(*(range(0, n, c) for n, c in zip(block.shape, chunks))):
        piece = block[tuple(slice(o, o + c) for o, c in zip(off, chunks))]
        b = tuple((s + o) // c for s, o, c in zip(start, off, chunks))
        values = piece[np.isfinite(piece)] if piece.dtype.kind == "f" else piece
        if values.size:
            ranges[b] = (values.min(), values.max())
        written[b] = bool(np.any(piece != 0))


def _progress(progress, total: int, root: Path, unit: str):
    if callable(progress):
        return lambda done, n, stage: progress(done, n, stage) if done is not None else None
    if not progress:
        return lambda done, n, stage: None
    from tqdm import tqdm  # noqa: PLC0415

    bar = tqdm(total=total, desc=f"writing {root.name[: -len('.partial')]}", unit=unit, leave=False)

    def update(done, n, stage):
        if done is None:
            bar.close()
            return
        bar.set_postfix_str(stage, refresh=False)
        bar.update(done - bar.n)

    return update

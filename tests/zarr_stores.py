"""Stores for the OME-Zarr tests, generated in tmp_path: a written volume, and foreign stores
built with zarr-python alone (no warpvol writer: no ``warpvol`` attribute, no brick list)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import warpvol as wv


def rotated_volume(shape=(13, 22, 37), dtype=np.float32, seed=0) -> wv.Volume:
    """Odd sizes, anisotropic spacing, a rotation with a flip, an empty corner (a never-written chunk)."""
    rng = np.random.default_rng(seed)
    if np.dtype(dtype).kind == "f":
        data = rng.normal(100.0, 30.0, shape).astype(dtype)
    else:
        info = np.iinfo(dtype)
        data = rng.integers(max(info.min, -2000), min(info.max, 4000), shape).astype(dtype)
    data[:8, :8, :16] = 0
    c, s = np.cos(0.3), np.sin(0.3)
    direction = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, -1.0]])
    return wv.Volume(data, spacing=(0.7, 0.9, 2.1), origin=(-12.5, 3.25, 40.0), direction=direction,
                     modality="MR", metadata={"SeriesDescription": "test", "n": 3, "skip": object()})


def foreign_store(path: Path, data: np.ndarray, *, scale=(2.0, 0.5, 0.5), translation=(1.0, -2.0, 3.0),
                  lead: tuple = (), unit="millimeter", version="0.5", chunks=(4, 8, 8), levels=1,
                  global_scale=None) -> Path:
    """An OME-Zarr image as other tools write it: ``lead`` extra leading axes (("t", 1), ("c", 1), ...)."""
    import zarr

    fmt = 3 if version == "0.5" else 2
    group = zarr.open_group(str(path), mode="w", zarr_format=fmt)
    names = [n for n, _ in lead] + ["z", "y", "x"]
    types = {"t": "time", "c": "channel"}
    axes = [{"name": n, "type": types.get(n, "space")} for n in names]
    for a in axes[len(lead):]:
        if unit is not None:
            a["unit"] = unit
    datasets, arr = [], data
    for k in range(levels):
        if k:
            arr = arr[::2, ::2, ::2]
        s = [1.0] * len(lead) + [v * 2**k for v in scale]
        t = [0.0] * len(lead) + list(translation)
        datasets.append({"path": f"s{k}", "coordinateTransformations": [{"type": "scale", "scale": s},
                                                                       {"type": "translation", "translation": t}]})
        full = np.ascontiguousarray(np.broadcast_to(arr, tuple(n for _, n in lead) + arr.shape))
        kw = {"dimension_names": names} if fmt == 3 else {"chunk_key_encoding": {"name": "v2", "separator": "/"}}
        a = group.create_array(f"s{k}", shape=full.shape, chunks=(1,) * len(lead) + tuple(chunks), dtype=full.dtype,
                               fill_value=0, **kw)
        a[...] = full
    ms = {"axes": axes, "datasets": datasets, "name": "foreign"}
    if global_scale is not None:
        ms["coordinateTransformations"] = [{"type": "scale", "scale": list(global_scale)}]
    if fmt == 3:
        group.attrs["ome"] = {"version": "0.5", "multiscales": [ms]}
    else:
        ms["version"] = "0.4"
        group.attrs["multiscales"] = [ms]
    return path


def edit_json(path: Path, fn) -> None:
    doc = json.loads(path.read_text())
    fn(doc)
    path.write_text(json.dumps(doc))


def group_attrs_file(store: Path) -> tuple[Path, bool]:
    """(the file holding the group's attributes, whether they sit under 'attributes' (v3))."""
    if (store / "zarr.json").exists():
        return store / "zarr.json", True
    return store / ".zattrs", False


def multiscales(doc: dict, v3: bool) -> dict:
    return (doc["attributes"]["ome"] if v3 else doc)["multiscales"][0]


def chunk_files(store: Path, level: str = "0") -> list[Path]:
    """The chunk (or shard) files of a level, in sorted order."""
    root = store / level
    return sorted(p for p in root.rglob("*") if p.is_file() and p.name not in ("zarr.json", ".zarray", ".zattrs"))


def declared_store(path: Path, shape=(65536,) * 3, chunks=(64, 64, 64), levels=10, dtype="uint16") -> Path:
    """An OME-Zarr 0.5 image whose metadata declares ``shape`` voxels and a 2x pyramid, with no chunk
    written: a few hundred bytes on disk."""
    import zarr

    group = zarr.open_group(str(path), mode="w", zarr_format=3)
    datasets = []
    for k in range(levels):
        lev_shape = tuple(max(n >> k, 1) for n in shape)
        group.create_array(str(k), shape=lev_shape, chunks=tuple(min(c, n) for c, n in zip(chunks, lev_shape)),
                           dtype=dtype, fill_value=0, dimension_names=["z", "y", "x"])
        datasets.append({"path": str(k), "coordinateTransformations": [
            {"type": "scale", "scale": [float(2**k)] * 3},
            {"type": "translation", "translation": [0.5 * (2**k - 1)] * 3}]})
    axes = [{"name": a, "type": "space", "unit": "millimeter"} for a in "zyx"]
    group.attrs["ome"] = {"version": "0.5", "multiscales": [{"axes": axes, "datasets": datasets, "name": "declared"}]}
    return path


def level_tagged_store(tmp_path: Path, n: int = 64, chunks: int = 16):
    """(volume, multiscale, tf): an n³ store whose bricks read back as 100 * level + 1 everywhere, so a
    maximum projection shows which level drew each pixel; the tf maps 0..400 linearly."""
    vol = wv.Volume(np.ones((n, n, n), np.uint16))
    ms = wv.open_multiscale(wv.save_ome_zarr(vol, tmp_path / "c.ome.zarr", chunks=chunks, progress=False))

    def read_brick(level, index, *, apron=0, pad=False):
        return np.full(tuple(c + 2 * apron for c in ms.levels[level].chunk_shape), 100 * level + 1, np.uint16)

    ms.read_brick = read_brick
    return vol, ms, wv.TransferFunction.from_pyvista("gray", clim=(0.0, 400.0), opacity="linear")

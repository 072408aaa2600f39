"""OME-Zarr (NGFF) images: what a store says about its levels, checked before any chunk is read.

:func:`read_store` opens a store's group with zarr-python 3, validates its ``multiscales``
metadata with ome-zarr-models (OME-Zarr 0.4 on zarr v2, 0.5 on zarr v3, sharded or not) and
turns each dataset into a :class:`~warpvol.multiscale.Level`. Only metadata documents are read
here (the group's and each level array's); chunks are read by :mod:`warpvol.io.zarr_chunks`.

Geometry: OME-Zarr places voxel ``(z, y, x)`` of a level at ``scale * index + translation`` per
axis (z, y, x order), the voxel centre, which is VTK's convention too. OME-Zarr has no rotation,
so a store written by warpvol keeps the volume's direction matrix in its ``warpvol`` attribute
(:data:`WARPVOL_KEY`); there, level ``k``'s origin is ``origin_0 + direction @ (t_k - t_0)``
(reversed to x, y, z) with ``origin_0 = t_0``. Lengths are converted to mm from the axes' units.

Refused, with the store, array path and field named: groups that are not OME-Zarr images,
versions other than 0.4 / 0.5, time or channel axes longer than 1 (length-1 ones are dropped),
anything but three space axes in (z, y, x) order, levels whose dtype, shape, scale or position do
not fit level 0, and a ``warpvol`` attribute that does not parse.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .levels import Level

__all__ = ["WARPVOL_KEY", "StoreError", "StoreInfo", "is_zarr_path", "read_store", "require_zarr"]

#: Group attribute holding what OME-Zarr cannot say: direction, modality, metadata, brick lists.
WARPVOL_KEY = "warpvol"
#: Version of the ``warpvol`` attribute's layout this code writes and reads.
WARPVOL_LAYOUT = 1

#: OME-Zarr length units (the spec's UDUNITS-2 names) → mm.
UNIT_MM = {
    "angstrom": 1e-7, "attometer": 1e-15, "centimeter": 10.0, "decimeter": 100.0, "exameter": 1e21,
    "femtometer": 1e-12, "foot": 304.8, "gigameter": 1e12, "hectometer": 1e5, "inch": 25.4,
    "kilometer": 1e6, "megameter": 1e9, "meter": 1e3, "micrometer": 1e-3, "mile": 1609344.0,
    "millimeter": 1.0, "nanometer": 1e-6, "parsec": 3.0856775814913673e19, "petameter": 1e18,
    "picometer": 1e-9, "terameter": 1e15, "yard": 914.4, "yoctometer": 1e-21, "yottameter": 1e27,
    "zeptometer": 1e-18, "zettameter": 1e24,
}


class StoreError(ValueError):
    """A Zarr store that is not a readable OME-Zarr image, or a chunk of it that is lost or damaged.

    Attributes:
        array_path: The array inside the store (e.g. ``"0"``), when the problem is in one.
        chunk_key: The chunk's storage key (e.g. ``"c/1/0/2"``), when the problem is in one.
    """

    def __init__(self, message: str, *, array_path: str | None = None, chunk_key: str | None = None):
        super().__init__(message)
        self.array_path = array_path
        self.chunk_key = chunk_key


def require_zarr():
    """Import zarr-python (3.x), or raise ImportError saying how to get it."""
    if sys.version_info < (3, 11):
        raise ImportError(
            f"OME-Zarr needs Python >= 3.11 (zarr-python 3, tensorstore and ome-zarr-models require it); this is "
            f"Python {sys.version.split()[0]}. Use Python 3.11+ and pip install 'warpvol[zarr]'"
        )
    try:
        import ome_zarr_models  # noqa: F401, PLC0415
        import zarr  # noqa: PLC0415
    except ImportError as exc:
        raise ImportError(f"OME-Zarr needs the zarr extra ({exc.name} is missing): pip install 'warpvol[zarr]'") from exc
    if int(zarr.__version__.split(".")[0]) < 3:
        raise ImportError(f"OME-Zarr needs zarr-python 3, found {zarr.__version__}: pip install 'warpvol[zarr]'")
    return zarr


def is_zarr_path(path: Path) -> bool:
    """True for a folder that holds Zarr metadata (``zarr.json``, ``.zgroup``, ``.zarray``) or ends in ``.zarr``."""
    path = Path(path)
    if path.name.lower().endswith(".zarr"):
        return True
    return path.is_dir() and any((path / name).is_file() for name in ("zarr.json", ".zgroup", ".zarray"))


@dataclass
class StoreInfo:
    """What :func:`read_store` found: the levels, where they live, and the ``warpvol`` attribute."""

    group: object  # zarr.Group of the image
    location: str  # for messages: the path, or the store's repr
    version: str  # "0.4" or "0.5"
    levels: list  # [warpvol.multiscale.Level]
    local_root: Path | None  # the image group's folder when on a local disk (tensorstore reads it)
    squeeze: int = 0  # leading length-1 (time / channel) axes indexed away
    modality: str | None = None
    metadata: dict = field(default_factory=dict)
    bricks: dict = field(default_factory=dict)  # level index -> {"range": path, "written": path, "files": ...}


def _open_group(source):
    """(zarr.Group, location for messages, local folder or None) of a path, Store or Group."""
    zarr = require_zarr()
    if isinstance(source, zarr.Group):
        group = source
    elif isinstance(source, zarr.Array):
        raise StoreError(f"{source.store_path}: a zarr array, not an OME-Zarr image group; open it with "
                         "wv.open_multiscale(array, spacing=...) to give its geometry")
    else:
        if isinstance(source, (str, os.PathLike)):
            path = Path(source)
            if not path.exists():
                raise FileNotFoundError(f"no such OME-Zarr store: {path}")
            if (path / ".zarray").is_file() or _is_v3_array(path):
                raise StoreError(f"{path}: a zarr array, not an OME-Zarr image group (open its parent folder, or pass "
                                 "zarr.open_array(path) to wv.open_multiscale with spacing=...)")
            source = str(path)
        try:
            group = zarr.open_group(source, mode="r")
        except (FileNotFoundError, KeyError, ValueError, TypeError) as exc:
            raise StoreError(f"{source}: not a zarr group ({type(exc).__name__}: {exc}); expected an OME-Zarr image "
                             "(a folder with zarr.json, or .zgroup and .zattrs)") from exc
    store = group.store_path.store
    root = getattr(store, "root", None)
    local = Path(root) / group.store_path.path if root is not None and type(store).__name__ == "LocalStore" else None
    location = str(local) if local is not None else f"{store}/{group.store_path.path}".rstrip("/")
    return group, location, local


def _is_v3_array(path: Path) -> bool:
    meta = path / "zarr.json"
    return meta.is_file() and '"array"' in meta.read_text(errors="replace")[:4096]


def _ome_attrs(group, location: str) -> tuple[dict, str]:
    """(the multiscales-holding dict, OME-Zarr version) of an image group."""
    attrs = dict(group.attrs)
    fmt = group.metadata.zarr_format
    if "bioformats2raw.layout" in attrs or "bioformats2raw.layout" in attrs.get("ome", {}):
        raise StoreError(f"{location}: a bioformats2raw collection, not one image; open one image in it, "
                         f"e.g. {location}/0")
    ome = attrs.get("ome") if fmt == 3 else attrs
    if not isinstance(ome, dict) or "multiscales" not in ome:
        what = "no 'ome' attribute with 'multiscales'" if fmt == 3 else "no 'multiscales' attribute"
        if fmt == 3 and "multiscales" in attrs:
            what = "'multiscales' outside the 'ome' attribute (OME-Zarr 0.4 layout on zarr v3; 0.5 puts it in 'ome')"
        raise StoreError(f"{location}: not an OME-Zarr image: {what} (plates, wells and label groups are not "
                         "images: open an image inside them)")
    if fmt == 3:
        version = str(ome.get("version"))
    else:
        ms = ome["multiscales"]
        version = str(ms[0].get("version")) if isinstance(ms, list) and ms and isinstance(ms[0], dict) else "None"
    expected = {3: "0.5", 2: "0.4"}[fmt]
    if version != expected:
        raise StoreError(f"{location}: OME-Zarr version {version} on zarr v{fmt} is not supported; warpvol reads "
                         f"0.4 (zarr v2) and 0.5 (zarr v3) (convert it, e.g. with ngff-zarr or warpvol convert)")
    return ome, version


def _validated(group, version: str, location: str):
    """The ome-zarr-models Image of ``group``; its validation errors, shortened, as a StoreError."""
    import pydantic  # noqa: PLC0415

    if version == "0.5":
        from ome_zarr_models.v05.image import Image  # noqa: PLC0415
    else:
        from ome_zarr_models.v04.image import Image  # noqa: PLC0415
    try:
        return Image.from_zarr(group)
    except pydantic.ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or 'attributes'}: {e['msg']}" for e in exc.errors()[:4])
        raise StoreError(f"{location}: invalid OME-Zarr {version} metadata: {problems}") from exc
    except (ValueError, KeyError, FileNotFoundError, TypeError) as exc:
        raise StoreError(f"{location}: invalid OME-Zarr {version} image: {exc}") from exc


def _transform(transforms, ndim: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(scale, translation) of a coordinateTransformations list (identity when None)."""
    scale, translation = np.ones(ndim), np.zeros(ndim)
    for t in transforms or ():
        if getattr(t, "path", None) is not None:
            raise StoreError(f"{where}: a {t.type} transformation stored at path {t.path!r} is not supported")
        if t.type == "scale":
            scale = scale * np.asarray(t.scale, dtype=np.float64)
        elif t.type == "translation":
            translation = translation + np.asarray(t.translation, dtype=np.float64)
    return scale, translation


def _axes(axes, shapes: dict, location: str) -> tuple[int, np.ndarray, list]:
    """(leading axes to drop, per-space-axis mm factor (z, y, x), notes) after checking the axes."""
    names = [a.name for a in axes]
    kinds = [(a.type or ("space" if a.name.lower() in "xyz" else None)) for a in axes]
    space = [i for i, k in enumerate(kinds) if k == "space"]
    if len(space) != 3 or space != list(range(len(axes) - 3, len(axes))):
        raise StoreError(f"{location}: axes {names} have {len(space)} space axes; warpvol renders 3-D images, "
                         "whose last three axes are space (z, y, x)")
    spatial = [names[i].lower() for i in space]
    if set(spatial) == {"x", "y", "z"} and spatial != ["z", "y", "x"]:
        raise StoreError(f"{location}: space axes in the order {spatial}; warpvol reads (z, y, x), the order "
                         "OME-Zarr writers use: transpose the arrays when converting")
    for i in range(len(axes) - 3):
        for path, shape in shapes.items():
            if shape[i] != 1:
                raise StoreError(f"{location}: axis {names[i]!r} ({kinds[i] or 'untyped'}) has length {shape[i]} in "
                                 f"array {path!r}; {kinds[i] or 'non-space'} axes are not supported yet: "
                                 f"select one {names[i]} (e.g. write it as its own image)",
                                 array_path=path)
    factors, notes = [], []
    for i in space:
        unit = axes[i].unit
        if unit is None:
            factors.append(1.0)
            notes.append(f"axis {names[i]!r} has no unit: read as mm")
        elif isinstance(unit, str) and unit in UNIT_MM:
            factors.append(UNIT_MM[unit])
        else:
            raise StoreError(f"{location}: axis {names[i]!r} has unit {unit!r}, not a length unit of OME-Zarr")
    return len(axes) - 3, np.asarray(factors), notes


def _warpvol_attr(attrs: dict, location: str, nlevels: int) -> dict:
    """The ``warpvol`` attribute, checked: direction (3×3), modality, metadata, brick arrays."""
    raw = attrs.get(WARPVOL_KEY)
    if raw is None:
        return {}
    where = f"{location}: attribute {WARPVOL_KEY!r}"
    if not isinstance(raw, dict) or raw.get("layout") != WARPVOL_LAYOUT:
        raise StoreError(f"{where} is not layout {WARPVOL_LAYOUT} (written by another warpvol version?)")
    out = {"modality": raw.get("modality"), "metadata": raw.get("metadata") or {}, "bricks": {},
           "pyramid": raw.get("pyramid")}
    try:
        direction = np.asarray(raw.get("direction", np.eye(3).tolist()), dtype=np.float64)
    except (TypeError, ValueError):
        direction = np.full((1,), np.nan)
    if direction.shape != (3, 3) or not np.all(np.isfinite(direction)) or abs(np.linalg.det(direction)) < 1e-9:
        raise StoreError(f"{where}: 'direction' must be an invertible 3x3 matrix, got {raw.get('direction')!r}")
    out["direction"] = direction
    bricks = raw.get("bricks", {})
    if not isinstance(bricks, dict):
        raise StoreError(f"{where}: 'bricks' must map level index to its arrays, got {bricks!r}")
    for key, entry in bricks.items():
        if not (str(key).isdigit() and int(key) < nlevels and isinstance(entry, dict)
                and isinstance(entry.get("range"), str) and isinstance(entry.get("written"), str)):
            raise StoreError(f"{where}: bricks[{key!r}] must name a level below {nlevels} and its 'range' and "
                             f"'written' arrays, got {entry!r}")
        if not (isinstance(entry.get("files", ""), str) and entry.get("checksum", "crc32c") in ("crc32c", "record")):
            raise StoreError(f"{where}: bricks[{key!r}]: 'files' must name an array and 'checksum' be 'crc32c' or "
                             f"'record', got {entry!r}")
        out["bricks"][int(key)] = entry
    return out


def read_store(source) -> StoreInfo:
    """Open ``source`` (a path, zarr Store or zarr Group) and describe its levels; reads metadata only.

    Raises:
        ImportError: zarr-python 3 / ome-zarr-models missing (with the pip command).
        FileNotFoundError: no such path.
        StoreError: not an OME-Zarr 0.4 / 0.5 image, or one warpvol cannot render (see the module doc).
    """
    group, location, local = _open_group(source)
    _, version = _ome_attrs(group, location)
    image = _validated(group, version, location)
    multiscale = image.ome_attributes.multiscales[0]
    arrays = {}
    for ds in multiscale.datasets:
        try:
            arrays[ds.path] = group[ds.path]
        except (KeyError, FileNotFoundError, ValueError) as exc:
            raise StoreError(f"{location}: level array {ds.path!r} cannot be opened: {exc}", array_path=ds.path) from exc
    squeeze, unit_mm, notes = _axes(multiscale.axes, {p: a.shape for p, a in arrays.items()}, location)
    g_scale, g_translation = _transform(multiscale.coordinateTransformations, len(multiscale.axes), location)
    extra = _warpvol_attr(dict(group.attrs), location, len(arrays))
    direction = extra.get("direction", np.eye(3))
    levels, t0 = [], None
    for k, ds in enumerate(multiscale.datasets):
        arr = arrays[ds.path]
        where = f"{location}: level {k} (array {ds.path!r})"
        scale, translation = _transform(ds.coordinateTransformations, len(multiscale.axes), where)
        scale = (g_scale * scale)[squeeze:] * unit_mm
        translation = (g_scale * translation + g_translation)[squeeze:] * unit_mm
        if t0 is None:
            t0 = translation
        shards = getattr(arr, "shards", None)
        origin = t0[::-1] + direction @ (translation - t0)[::-1]
        try:
            level = Level(index=k, path=ds.path, shape=tuple(arr.shape[squeeze:]), dtype=np.dtype(arr.dtype),
                          chunk_shape=tuple(arr.chunks[squeeze:]),
                          shard_shape=None if shards is None else tuple(shards[squeeze:]),
                          fill_value=_fill(arr.fill_value, arr.dtype), scale=tuple(scale),
                          translation=tuple(translation), spacing=scale[::-1], origin=origin, direction=direction)
        except (ValueError, TypeError) as exc:
            raise StoreError(f"{where}: {exc}", array_path=ds.path) from exc
        levels.append(level)
    check_levels(levels, location)
    metadata = dict(extra.get("metadata", {}))
    metadata.update(source=location, ome_zarr_version=version, zarr_format=group.metadata.zarr_format)
    if extra.get("pyramid"):
        metadata["pyramid"] = extra["pyramid"]
    if notes:
        metadata["notes"] = notes
    return StoreInfo(group=group, location=location, version=version, levels=levels, local_root=local,
                     squeeze=squeeze, modality=extra.get("modality"), metadata=metadata, bricks=extra.get("bricks", {}))


def _fill(value, dtype):
    if value is None:
        return 0
    value = np.asarray(value).astype(dtype).item()
    return value


def check_levels(levels: list, location: str) -> None:
    """Refuse a pyramid whose levels do not describe the same box as level 0.

    Per axis, each level's scale is at least the one before, its shape at most the one before,
    its extent (shape × scale) within one of its own voxels of level 0's: what any 2×
    (or n×) pyramid with floor or ceiling sizes satisfies; and its place: the first voxel's
    lower face (``translation - scale / 2``) within half of its own voxel of level 0's (a mean
    pyramid keeps it, decimation or a writer that keeps translation 0 moves it by
    ``(scale_k - scale_0) / 2``), so a level moved off level 0's box is refused, not drawn there.
    """
    base = levels[0]
    for prev, lev in zip(levels, levels[1:]):
        where = f"{location}: level {lev.index} (array {lev.path!r})"
        if lev.dtype != base.dtype:
            raise StoreError(f"{where} has dtype {lev.dtype}, level 0 has {base.dtype}; all levels must share one",
                             array_path=lev.path)
        for axis, name in enumerate("zyx"):
            s, p = lev.scale[axis], prev.scale[axis]
            n, m = lev.shape[axis], prev.shape[axis]
            e, e0 = n * s, base.shape[axis] * base.scale[axis]
            if s < p * (1 - 1e-9) or n > m or not math.isclose(e, e0, rel_tol=1e-9, abs_tol=s * (1 + 1e-9)):
                raise StoreError(
                    f"{where}: on axis {name}, shape {n} at scale {s:g} spans {e:g} mm; level {prev.index} has shape "
                    f"{m} at scale {p:g} and level 0 spans {e0:g} mm. Each level must cover level 0's box with "
                    "voxels no smaller and no more numerous than the level before: the store's shapes or scales "
                    "are inconsistent", array_path=lev.path)
            lo, lo0 = lev.translation[axis] - s / 2, base.translation[axis] - base.scale[axis] / 2
            if not abs(lo - lo0) <= s / 2 * (1 + 1e-9) + 1e-12 * max(abs(lo0), 1.0):
                raise StoreError(
                    f"{where}: on axis {name}, its first voxel's lower face is at {lo:g} mm (translation "
                    f"{lev.translation[axis]:g}, scale {s:g}), level 0's at {lo0:g} mm: {lo - lo0:+g} mm, more than "
                    f"half a level-{lev.index} voxel ({s / 2:g} mm) off. Each level must lie on level 0's box: the "
                    "store's translations are inconsistent (fix the level's translation, or re-convert)",
                    array_path=lev.path)

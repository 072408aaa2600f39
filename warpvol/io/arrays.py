"""NumPy arrays (``.npy``, ``.npz``) and headerless raw files (``.raw``, ``.raw.gz``).

These carry no geometry: ``spacing``/``origin`` come from the caller (default 1 mm, 0). A raw
file needs ``shape`` and ``dtype`` and must hold exactly that many bytes; a ``.npy`` file must
hold exactly what its header describes (``np.load`` alone accepts trailing bytes).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from warpvol.volume import Volume

from ._common import frozen, gunzip


def read_raw(path: Path, *, shape=None, dtype=None, spacing=None, origin=None) -> Volume:
    """Headerless raw voxels, x fastest; ``.raw.gz`` is one gzip stream of the same bytes."""
    if shape is None or dtype is None:
        raise ValueError(f"raw file {path} has no header: pass shape=(nz, ny, nx) and dtype= (e.g. 'uint8')")
    shape = tuple(int(n) for n in shape)
    if len(shape) != 3 or min(shape) < 1:
        raise ValueError(f"shape must be 3 positive sizes (nz, ny, nx), got {shape}")
    dt = np.dtype(dtype)
    if path.name.lower().endswith(".gz"):
        blob = gunzip(path)
    else:
        blob = path.read_bytes()
    expected = math.prod(shape) * dt.itemsize
    if len(blob) != expected:
        raise ValueError(
            f"{path} holds {len(blob)} bytes but shape {shape} of {dt} needs {expected}; "
            "check shape= and dtype= (or the file is truncated)"
        )
    data = np.frombuffer(blob, dtype=dt).reshape(shape)  # read-only: its buffer is immutable bytes
    if not dt.isnative:
        data = frozen(data.astype(dt.newbyteorder("=")))
    return _volume(data, path, spacing, origin)


def read_npy(path: Path, *, spacing=None, origin=None) -> Volume:
    """A 3-D ``.npy`` array (z, y, x); its byte count must match its header exactly."""
    with open(path, "rb") as fh:
        try:
            shape, dt = _npy_header(fh)
        except Exception as exc:  # ValueError, EOFError, SyntaxError from the header dict ...
            raise ValueError(f"{path} is not a valid .npy file: its header is damaged ({exc})") from exc
        start = fh.tell()
    if dt.hasobject:
        raise ValueError(f"{path} holds Python objects (dtype {dt}); a volume needs numeric data")
    need = math.prod(shape) * dt.itemsize
    have = path.stat().st_size - start
    if have != need:
        raise ValueError(
            f"{path}: the .npy header promises shape {shape} of {dt} ({need} bytes), but {have} bytes follow it: "
            f"{'truncated' if have < need else 'the header is wrong'}; re-save the array"
        )
    data = np.load(path, allow_pickle=False)
    return _volume(frozen(data), path, spacing, origin)


def read_npz(path: Path, *, key=None, spacing=None, origin=None) -> Volume:
    """One array of a ``.npz`` archive: ``key``, else ``"volume"``, else the first."""
    try:
        archive = np.load(path, allow_pickle=False)
    except Exception as exc:  # zipfile raises BadZipFile, NotImplementedError, OSError, ... on damage
        raise ValueError(f"{path} is not a valid .npz archive (truncated or damaged?): {exc}") from exc
    with archive:
        names = list(archive.files)
        if not names:
            raise ValueError(f"{path} holds no arrays")
        if key is None:
            key = "volume" if "volume" in names else names[0]
        elif key not in names:
            raise ValueError(f"{path} has no array {key!r}; it holds {names}")
        try:
            data = archive[key]  # the zip's CRC and sizes are checked while inflating
        except Exception as exc:  # BadZipFile (CRC), zlib.error, NotImplementedError, ValueError ...
            raise ValueError(f"{path}: array {key!r} is damaged (truncated?): {exc}") from exc
    return _volume(frozen(data), path, spacing, origin)


def _npy_header(fh):
    fmt = np.lib.format
    version = fmt.read_magic(fh)
    if version == (1, 0):
        shape, _, dt = fmt.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, _, dt = fmt.read_array_header_2_0(fh)
    else:  # version 3.0 (utf-8 field names) has no public reader of its own
        shape, _, dt = fmt._read_array_header(fh, version)  # noqa: SLF001
    return shape, dt


def _volume(data: np.ndarray, path: Path, spacing, origin) -> Volume:
    if data.ndim != 3:
        raise ValueError(f"{path}: expected a 3-D array (nz, ny, nx), got shape {data.shape}")
    return Volume(
        data,
        spacing=(1.0, 1.0, 1.0) if spacing is None else spacing,
        origin=(0.0, 0.0, 0.0) if origin is None else origin,
        metadata={"source": str(path)},
    )

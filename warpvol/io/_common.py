"""Helpers shared by the readers: the error type, LPS conversion and read-only hand-over."""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

# DICOM patient space is LPS; RAS/LAS spaces flip these axes to get there.
_TO_LPS = {"RAS": np.diag([-1.0, -1.0, 1.0]), "LAS": np.diag([1.0, -1.0, 1.0]), "LPS": np.eye(3)}


class GeometryError(ValueError):
    """The slices of a DICOM series do not form a regular grid (tilt, uneven gaps, orientation)."""


def to_lps(space: str) -> np.ndarray:
    """3×3 matrix taking coordinates of ``space`` ("RAS", "LAS", "LPS") to LPS; identity if unknown."""
    return _TO_LPS.get(space, np.eye(3))


def frozen(data: np.ndarray) -> np.ndarray:
    """Mark a freshly read array read-only so :class:`~warpvol.volume.Volume` keeps it without a copy.

    Only for arrays no one else holds a writable reference to (a reader's own buffer).
    """
    data = np.ascontiguousarray(data)
    view = data
    while isinstance(view, np.ndarray):  # the reader's own buffers under a view go read-only too
        view.flags.writeable = False
        view = view.base
    return data


def extension(path: Path) -> str:
    """Lower-case file name ending, with the double endings ``.nii.gz`` and ``.raw.gz`` kept whole."""
    name = path.name.lower()
    for ext in (".nii.gz", ".raw.gz"):
        if name.endswith(ext):
            return ext
    return path.suffix.lower()


def gunzip(path: Path, blob: bytes | None = None, *, what: str = "the gzip data") -> bytes:
    """Decompress a whole gzip stream (``blob``, else the file), refusing anything incomplete.

    Every member must end with its trailer (so its CRC and length are checked); a stream cut
    short anywhere, or followed by bytes that are not gzip, raises ``ValueError`` naming ``path``.
    """
    if blob is None:
        with open(path, "rb") as fh:
            blob = fh.read()
    if not blob:
        raise ValueError(f"{path}: {what} is empty (0 bytes); the file is truncated")
    parts = []
    while blob:
        inflater = zlib.decompressobj(zlib.MAX_WBITS | 16)
        try:
            parts.append(inflater.decompress(blob))
            parts.append(inflater.flush())
        except zlib.error as exc:
            raise ValueError(f"{path}: {what} is damaged ({exc}); the file is corrupt, re-export it") from exc
        if not inflater.eof:
            raise ValueError(f"{path}: {what} ends early (the file is truncated); re-export or re-download it")
        blob = inflater.unused_data
    return b"".join(parts)

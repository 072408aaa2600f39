"""NRRD (``.nrrd`` attached, ``.nhdr`` detached) through pynrrd, with the data checked whole.

pynrrd parses the header and reads the data, and refuses a wrong value count. On top of that the
header must be ASCII, a detached data file must exist, and a gzip stream must end with its
trailer and match its CRC (pynrrd accepts a stream cut inside the trailer). Geometry: ``space
directions`` and ``space origin`` (else ``spacings``), taken from the declared space (RAS, LAS
or LPS) to LPS.
"""

from __future__ import annotations

import re
import zlib
from pathlib import Path

import numpy as np

from warpvol.volume import Volume

from ._common import frozen, to_lps

_SPACES = {
    "left-posterior-superior": "LPS", "lps": "LPS",
    "right-anterior-superior": "RAS", "ras": "RAS",
    "left-anterior-superior": "LAS", "las": "LAS",
}  # fmt: skip
_FIX = "the file is truncated or damaged; re-export it"
_MAX_HEADER_LINES = 1000


def read_nrrd(path: Path) -> Volume:
    """Read a 3-D scalar NRRD (raw or gzip encoding, attached or detached data)."""
    import nrrd as pynrrd  # noqa: PLC0415  (the pynrrd package)

    with open(path, "rb") as fh:
        _check_header_text(path, fh)
        fh.seek(0)
        try:
            header = pynrrd.read_header(fh)
        except Exception as exc:  # NRRDError, ValueError, StopIteration on odd headers
            raise ValueError(f"{path}: not a valid NRRD header: {exc or type(exc).__name__}") from exc
        _check_fields(path, header)
        data_file = header.get("data file", header.get("datafile"))
        if data_file is not None and not (path.parent / data_file).is_file():
            raise FileNotFoundError(
                f"{path}: 'data file: {data_file}', but {path.parent / data_file} does not exist; "
                "keep the data file beside the header (or fix the 'data file' field)"
            )
        data_start = fh.tell()
        try:
            data = pynrrd.read_data(header, fh, str(path), index_order="C")
        except Exception as exc:  # NRRDError on a wrong size, zlib.error on damaged gzip, ...
            where = path.parent / data_file if data_file else path
            raise ValueError(f"cannot read the NRRD data in {where}: {exc}; {_FIX}") from exc
    if header["encoding"] in ("gzip", "gz"):
        _check_gzip_trailer(path.parent / data_file if data_file else path, data_start if not data_file else 0,
                            header, data)
    data = data.astype(data.dtype.newbyteorder("="), copy=False)
    spacing, origin, direction = _geometry(path, header)
    return Volume(frozen(data), spacing=spacing, origin=origin, direction=direction)


def _check_header_text(path: Path, fh) -> None:
    """The header (up to its blank line) is ASCII; pynrrd silently drops other bytes."""
    first = fh.readline(64)
    if re.fullmatch(rb"NRRD000[1-5]\r?\n", first) is None:
        raise ValueError(f"{path} is not a NRRD file: its first line {first[:20]!r} is not the magic 'NRRD000X'")
    for number in range(2, _MAX_HEADER_LINES):
        line = fh.readline(4096)
        if not line or line in (b"\n", b"\r\n"):
            return
        if not all(32 <= b < 127 or b in (9, 10, 13) for b in line):
            raise ValueError(f"{path}: NRRD header line {number} holds bytes that are not ASCII text "
                             f"({line[:60]!r}); the header is damaged")
    raise ValueError(f"{path}: no blank line ends the NRRD header within {_MAX_HEADER_LINES} lines")


def _check_fields(path: Path, header) -> None:
    if header.get("dimension") != 3 or len(header.get("sizes", ())) != 3:
        raise ValueError(f"{path}: only 3-D scalar NRRD files are supported, got dimension "
                         f"{header.get('dimension')} with sizes {header.get('sizes')}")
    if np.any(np.asarray(header["sizes"]) < 1):
        raise ValueError(f"{path}: NRRD sizes {list(header['sizes'])} must be positive")
    if header.get("encoding") not in ("raw", "gzip", "gz"):
        raise ValueError(f"{path}: NRRD encoding {header.get('encoding')!r} is not supported (use raw or gzip)")
    data_file = header.get("data file", header.get("datafile"))
    if data_file is not None and not data_file.strip():
        raise ValueError(f"{path}: the NRRD 'data file' field is empty; name the data file (or remove the field)")
    if data_file is not None and (data_file.split()[0] == "LIST" or len(data_file.split()) > 1):
        raise ValueError(f"{path}: NRRD data split over several files is not supported")


def _check_gzip_trailer(data_path: Path, start: int, header, data: np.ndarray) -> None:
    """The gzip member ends with a trailer whose CRC-32 and length match what was decompressed."""
    skip = int(header.get("byte skip", header.get("byteskip", 0)))
    with open(data_path, "rb") as fh:
        fh.seek(0, 2)
        if fh.tell() - start < 18:  # 10-byte gzip header + 8-byte trailer at the least
            raise ValueError(f"{data_path}: the gzip data is {fh.tell() - start} bytes, too short; {_FIX}")
        fh.seek(-8, 2)
        trailer = fh.read(8)
    crc, size = int.from_bytes(trailer[:4], "little"), int.from_bytes(trailer[4:], "little")
    nbytes = data.nbytes + max(skip, 0)
    ok = size == nbytes % 2**32 if skip >= 0 else size >= data.nbytes % 2**32
    if ok and skip == 0:
        ok = zlib.crc32(np.ascontiguousarray(data).view(np.uint8)) == crc
    if not ok:
        raise ValueError(f"{data_path}: the gzip stream does not end with its trailer (CRC/length mismatch): "
                         f"it is truncated or damaged; re-export it")


def _geometry(path: Path, header):
    """(spacing, origin, direction) in LPS from the NRRD space fields."""
    to = to_lps(_SPACES.get(str(header.get("space", "")).lower(), ""))
    if "space directions" in header:
        axes = np.asarray(header["space directions"], dtype=np.float64)
        if axes.shape != (3, 3) or not np.all(np.isfinite(axes)):
            raise ValueError(f"{path}: expected 3 finite NRRD space directions, got {axes.tolist()}")
        axes = axes.T  # pynrrd gives one row per axis; columns are the i, j, k axes
        spacing = np.linalg.norm(axes, axis=0)
        if not np.all(spacing > 0):
            raise ValueError(f"{path}: a NRRD space direction is zero: {axes.T.tolist()}")
        direction = to @ (axes / spacing)
    else:
        spacings = np.asarray(header.get("spacings", [1.0, 1.0, 1.0]), dtype=np.float64)
        spacing, direction = np.where(np.isnan(spacings), 1.0, spacings), to
    origin = np.zeros(3)
    if "space origin" in header:
        origin = to @ np.asarray(header["space origin"], dtype=np.float64)
    return spacing, origin, direction

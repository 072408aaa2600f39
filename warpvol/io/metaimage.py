"""MetaImage (``.mha`` with the data inline, ``.mhd`` + data file), checked before VTK reads it.

VTK's MetaImage reader fills what it cannot read with garbage and reports only to the log, so
the header is parsed and verified here first: it must be ASCII ``Key = Value`` lines ending with
``ElementDataFile``, describe a scalar image of 2 or 3 dimensions, and the data (inline or in the
named file, compressed or not) must hold exactly DimSize × element size bytes. Only then does
VTK read the file (geometry as VTK gives it: Offset, ElementSpacing, TransformMatrix), with its
error events raised as exceptions.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from pathlib import Path

from warpvol.volume import Volume

from .vtkformats import run_reader, volume_from_grid

#: Bytes per element of each MetaImage ElementType (MetaIO's sizes; MET_LONG is 4 bytes there).
_ELEMENT_BYTES = {
    "MET_CHAR": 1, "MET_UCHAR": 1, "MET_SHORT": 2, "MET_USHORT": 2, "MET_INT": 4, "MET_UINT": 4,
    "MET_LONG": 4, "MET_ULONG": 4, "MET_LONG_LONG": 8, "MET_ULONG_LONG": 8, "MET_FLOAT": 4, "MET_DOUBLE": 8,
}  # fmt: skip
_MAX_HEADER_BYTES = 1 << 16  # a MetaImage header is a few hundred bytes; this much without ElementDataFile is no header
_FIX = "re-export the image, or correct the header"


@dataclass
class MetaHeader:
    """The fields of a MetaImage header that decide where the data is and how many bytes it has."""

    fields: dict[str, str]
    dims: tuple[int, ...]  # DimSize, x fastest
    element_bytes: int
    data_path: Path
    data_offset: int  # where the data starts in data_path; -1: it is the file's last bytes
    compressed: bool

    @property
    def nbytes(self) -> int:
        return math.prod(self.dims) * self.element_bytes


def read_metaimage(path: Path) -> Volume:
    """Verify the MetaImage header and data size, then read the image with VTK."""
    from vtkmodules.vtkIOImage import vtkMetaImageReader  # noqa: PLC0415
    import pyvista as pv  # noqa: PLC0415

    header = read_header(path)
    check_data(header, path)
    reader = vtkMetaImageReader()
    reader.SetFileName(str(path))
    grid = pv.wrap(run_reader(reader, path))
    if tuple(grid.dimensions[: len(header.dims)]) != header.dims:
        raise ValueError(f"{path}: VTK read dimensions {grid.dimensions}, the header says DimSize {header.dims}")
    return volume_from_grid(grid, path)


def read_header(path: Path) -> MetaHeader:
    """Parse and check a MetaImage header; raises ``ValueError`` naming the file and field."""
    fields, header_bytes = _header_fields(path)

    def need(key):
        if key not in fields:
            raise ValueError(f"{path}: MetaImage header lacks {key}; {_FIX}")
        return fields[key]

    if fields.get("ObjectType", "Image") != "Image":
        raise ValueError(f"{path}: ObjectType = {fields['ObjectType']!r}; only Image objects hold volumes")
    ndims = _int_field(path, "NDims", need("NDims"))
    if ndims not in (2, 3):
        raise ValueError(f"{path}: NDims = {ndims}; warpvol reads 2-D and 3-D images only")
    dims = tuple(_int_field(path, "DimSize", v) for v in need("DimSize").split())
    if len(dims) != ndims or min(dims) < 1:
        raise ValueError(f"{path}: DimSize = {need('DimSize')!r} must be {ndims} positive integers (NDims = {ndims})")
    element_type = need("ElementType")
    if element_type not in _ELEMENT_BYTES:
        raise ValueError(f"{path}: ElementType = {element_type!r} is not one of {', '.join(_ELEMENT_BYTES)}")
    for key in ("ElementSpacing", "ElementSize"):
        if key in fields:
            _spacing_field(path, key, fields[key], ndims)
    channels = _int_field(path, "ElementNumberOfChannels", fields.get("ElementNumberOfChannels", "1"))
    if channels != 1:
        raise ValueError(f"{path}: ElementNumberOfChannels = {channels}; a volume needs scalar (1-channel) data")
    compressed = fields.get("CompressedData", "False").lower() == "true"
    data_file = need("ElementDataFile")
    if not data_file:
        raise ValueError(f"{path}: ElementDataFile is empty; it must be LOCAL or the data file's name")
    if data_file == "LOCAL":
        data_path, offset = path, header_bytes
    elif data_file.split()[0] == "LIST" or "%" in data_file or len(data_file.split()) > 1:
        raise ValueError(f"{path}: ElementDataFile = {data_file!r}: data split over several files is not supported")
    else:
        data_path = path.parent / data_file
        offset = _int_field(path, "HeaderSize", fields.get("HeaderSize", "0"))
        if offset < -1:
            raise ValueError(f"{path}: HeaderSize = {offset} must be -1 (data at the end) or >= 0")
        if not data_path.is_file():
            raise FileNotFoundError(
                f"{path}: ElementDataFile = {data_file!r}, but {data_path} does not exist; "
                "keep the data file beside the header (or fix ElementDataFile)"
            )
    return MetaHeader(fields, dims, _ELEMENT_BYTES[element_type], data_path, offset, compressed)


def check_data(header: MetaHeader, path: Path) -> None:
    """The data holds exactly the header's byte count (after decompression when compressed)."""
    size = header.data_path.stat().st_size
    where = "after the header" if header.data_path == path else f"in {header.data_path}"
    if not header.compressed:
        have = size if header.data_offset == -1 else size - header.data_offset
        if have < header.nbytes or (header.data_offset != -1 and have != header.nbytes):
            raise ValueError(
                f"{path}: DimSize {' '.join(map(str, header.dims))} × {header.element_bytes} byte(s) needs "
                f"{header.nbytes} bytes of data, but there are {have} {where}: the data is "
                f"{'truncated' if have < header.nbytes else 'longer than the header says'}; {_FIX}"
            )
        return
    offset = max(header.data_offset, 0)
    with open(header.data_path, "rb") as fh:
        fh.seek(offset)
        blob = fh.read()
    stated = header.fields.get("CompressedDataSize")
    if stated is not None and _int_field(path, "CompressedDataSize", stated) != len(blob):
        raise ValueError(
            f"{path}: CompressedDataSize = {stated}, but {len(blob)} compressed bytes follow {where}; {_FIX}"
        )
    inflater = zlib.decompressobj(zlib.MAX_WBITS | 32)  # zlib or gzip stream, told apart by its header
    try:
        n = len(inflater.decompress(blob)) + len(inflater.flush())
    except zlib.error as exc:
        raise ValueError(f"{path}: the compressed data {where} is damaged ({exc}); {_FIX}") from exc
    if not inflater.eof or n != header.nbytes:
        state = "ends early (truncated)" if not inflater.eof else f"inflates to {n} bytes"
        raise ValueError(f"{path}: the compressed data {where} {state}; DimSize needs {header.nbytes} bytes; {_FIX}")


def _header_fields(path: Path) -> tuple[dict[str, str], int]:
    """``Key = Value`` lines up to and including ElementDataFile, and the header's length in bytes."""
    fields: dict[str, str] = {}
    offset = 0
    with open(path, "rb") as fh:
        for number in range(1, 1000):
            raw = fh.readline(4096)  # bounded: the data after a broken header has no line ends
            if not raw:
                break
            offset += len(raw)
            line = raw.rstrip(b"\r\n")
            key, sep, value = line.partition(b"=")
            text_ok = all(32 <= b < 127 or b == 9 for b in line)
            if not sep or not key.strip() or not text_ok:
                what = "holds bytes that are not ASCII text" if not text_ok else "is not 'Key = Value'"
                raise ValueError(
                    f"{path} is not a valid MetaImage file: header line {number} {what} "
                    f"({line[:60]!r}); a MetaImage header is ASCII 'Key = Value' lines ending with ElementDataFile"
                )
            name = key.strip().decode("ascii")
            fields[name] = value.strip().decode("ascii")
            if name == "ElementDataFile":
                return fields, offset
            if offset > _MAX_HEADER_BYTES:
                break
    raise ValueError(f"{path} is not a complete MetaImage header: no ElementDataFile line; {_FIX}")


def _spacing_field(path: Path, key: str, value: str, ndims: int) -> None:
    """ElementSpacing / ElementSize: ``ndims`` finite numbers > 0.

    A negative spacing is refused, as ITK (MetaIO's home) refuses it; VTK's reader would drop
    the sign without a word, which mirrors the volume along that axis.
    """
    try:
        numbers = [float(v) for v in value.split()]
    except ValueError:
        numbers = []
    if len(numbers) != ndims or not all(math.isfinite(v) for v in numbers):
        raise ValueError(f"{path}: {key} = {value!r} must be {ndims} finite numbers (NDims = {ndims}); {_FIX}")
    if any(v == 0 for v in numbers):
        raise ValueError(f"{path}: {key} = {value!r} must be > 0 on every axis (a zero spacing puts every slice in "
                         f"one place); {_FIX}")
    if any(v < 0 for v in numbers):
        raise ValueError(
            f"{path}: {key} = {value!r} must be > 0 on every axis: a negative spacing would mirror the volume "
            "(VTK drops the sign, ITK refuses it). Make it positive and put the flip in TransformMatrix, or re-export"
        )


def _int_field(path: Path, key: str, value: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"{path}: {key} = {value!r} is not an integer; {_FIX}") from None

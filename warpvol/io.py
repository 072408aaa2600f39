"""Load volumes from DICOM series and common 3-D file formats.

:func:`load` returns a :class:`~warpvol.volume.Volume` whatever the source:

* DICOM: a folder of slices, a list of slice files, a single slice or a multi-frame (enhanced)
  file. Read with pydicom; compressed transfer syntaxes need the decoder plugins of
  ``pip install "warpvol[dicom-codecs]"``.
* MetaImage (``.mha``/``.mhd``), VTK (``.vti``/``.vtk``) and NIfTI (``.nii``/``.nii.gz``)
  through PyVista/VTK's readers; NRRD (``.nrrd``/``.nhdr``) through a small reader here because
  VTK's ignores the orientation.
* NumPy arrays (``.npy``/``.npz``) and headerless raw files (``.raw``/``.raw.gz``).

World coordinates are DICOM patient coordinates (LPS: +x towards the patient's left, +y towards
the back, +z towards the head), in mm. NIfTI (RAS) and NRRD spaces declared as RAS/LAS are
converted to LPS, so a series loads at the same world position in any of these formats.
"""

from __future__ import annotations

import gzip
import math
import re
import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from warpvol.volume import Volume

__all__ = ["SUPPORTED_FORMATS", "GeometryError", "describe", "load"]

#: File name endings :func:`load` understands besides DICOM (which is recognised by content).
SUPPORTED_FORMATS = (
    ".mha", ".mhd", ".nii", ".nii.gz", ".nrrd", ".nhdr", ".vti", ".vtk",
    ".npy", ".npz", ".raw", ".raw.gz",
)  # fmt: skip
_PYVISTA_FORMATS = (".mha", ".mhd", ".vti", ".vtk")
_NIFTI_FORMATS = (".nii", ".nii.gz")
_NRRD_FORMATS = (".nrrd", ".nhdr")
_ARRAY_FORMATS = (".npy", ".npz", ".raw", ".raw.gz")

# Geometry tolerances for DICOM stacks.
_DUPLICATE_MM = 1e-3  # slices closer than this along the normal are the same position
_GAP_ABS_MM = 0.01  # gaps may deviate from the median gap by max(this, _GAP_REL * median)
_GAP_REL = 0.01
_TILT_DEG = 0.1  # larger in-plane drift of the slice positions is a gantry tilt (shear)
_ORTHO_TOL = 1e-3  # |row · column| of ImageOrientationPatient above this is not orthogonal
_ORIENT_TOL = 1e-3  # direction cosines of all slices must agree within this
_PROGRESS_MIN_FILES = 50

_CODECS_HINT = 'pip install "warpvol[dicom-codecs]" (pylibjpeg, pylibjpeg-libjpeg, pylibjpeg-openjpeg)'
_DICOMDIR_UID = "1.2.840.10008.1.3.10"
# DICOM patient space is LPS; RAS/LAS spaces flip these axes to get there.
_TO_LPS = {"RAS": np.diag([-1.0, -1.0, 1.0]), "LAS": np.diag([1.0, -1.0, 1.0]), "LPS": np.eye(3)}


class GeometryError(ValueError):
    """The slices of a DICOM series do not form a regular grid (tilt, uneven gaps, orientation)."""


def load(
    path,
    *,
    series: str | int | None = None,
    resample: bool | float = False,
    progress=True,
    spacing=None,
    origin=None,
    key: str | None = None,
    modality: str | None = None,
    shape: Sequence[int] | None = None,
    dtype=None,
) -> Volume:
    """Load a volume from a DICOM series or a 3-D image file.

    Args:
        path: A DICOM folder (files directly inside it; subfolders are not searched and
            non-DICOM files are skipped), a list/tuple of DICOM files, a single DICOM file
            (one slice or multi-frame), or a file of another format chosen by its extension
            (see :data:`SUPPORTED_FORMATS`).
        series: Which series to load when a DICOM folder holds several: a SeriesInstanceUID or
            an index into the list the error message prints.
        resample: DICOM only. When the slices are not on a regular grid (gantry tilt, uneven
            gaps), ``True`` resamples them onto one along the slice normal with the smallest
            gap as z spacing; a number gives the z spacing in mm instead. Ignored for regular
            stacks.
        progress: Show a progress bar (stderr) while reading more than 50 DICOM files; or a
            callable ``progress(done, total, stage)`` called per DICOM file instead (the viewer's
            progress bar).
        spacing: Voxel spacing (x, y, z) in mm for ``.npy``/``.npz``/raw files; default 1 mm.
        origin: World position (x, y, z) in mm of the first voxel for ``.npy``/``.npz``/raw
            files; default (0, 0, 0).
        key: Array name inside a ``.npz`` file; default the only (or first) array.
        modality: Overrides the modality (DICOM reads it from the Modality tag).
        shape: Array shape (nz, ny, nx) of a raw file (x fastest on disk); required there.
        dtype: NumPy dtype of a raw file, e.g. ``"uint8"`` or ``"<i2"``; required there.

    Returns:
        The volume; DICOM metadata (series UID and description, patient ID, transfer syntax,
        source, file count) is in ``volume.metadata``.

    Raises:
        FileNotFoundError: ``path`` (or a listed file) does not exist.
        ValueError: Unsupported extension, several DICOM series and no ``series=``, duplicate
            slice positions, missing or damaged pixel data, slices of different sizes, or bad
            arguments.
        GeometryError: The DICOM slices are not on a regular grid and ``resample`` is off.
        RuntimeError: No decoder plugin is installed for a compressed DICOM transfer syntax.
    """
    if isinstance(path, (list, tuple)):
        files = [Path(p) for p in path]
        for f in files:
            if not f.is_file():
                raise FileNotFoundError(f"no such DICOM file: {f}")
        if not files:
            raise ValueError("load() got an empty list of DICOM files")
        vol = _load_dicom(
            files, source=files[0].parent, strict=True, series=series, resample=resample, progress=progress
        )
        return _finish(vol, modality, spacing, origin, key, shape, dtype, fmt="DICOM")
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such file or folder: {path}")
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file())
        vol = _load_dicom(files, source=path, strict=False, series=series, resample=resample, progress=progress)
        return _finish(vol, modality, spacing, origin, key, shape, dtype, fmt="DICOM")

    ext = _extension(path)
    if ext in _PYVISTA_FORMATS:
        vol = _load_pyvista(path)
    elif ext in _NIFTI_FORMATS:
        vol = _load_nifti(path)
    elif ext in _NRRD_FORMATS:
        vol = _load_nrrd(path)
    elif ext in _ARRAY_FORMATS:
        data = _load_array(path, ext, key=key, shape=shape, dtype=dtype)
        return Volume(
            data,
            spacing=(1.0, 1.0, 1.0) if spacing is None else spacing,
            origin=(0.0, 0.0, 0.0) if origin is None else origin,
            modality=modality,
            metadata={"source": str(path)},
        )
    elif _is_dicom(path):
        vol = _load_dicom([path], source=path, strict=True, series=series, resample=resample, progress=progress)
        return _finish(vol, modality, spacing, origin, key, shape, dtype, fmt="DICOM")
    else:
        raise ValueError(
            f"{path} is not a DICOM file and its extension {ext or '(none)'!r} is not supported; "
            f"expected a DICOM file or folder or one of {', '.join(SUPPORTED_FORMATS)}"
        )
    return _finish(vol, modality, spacing, origin, key, shape, dtype, fmt=ext, source=path)


def describe(volume: Volume) -> str:
    """Multi-line human-readable summary of a volume (what ``warpvol info`` prints).

    Args:
        volume: The volume to describe.

    Returns:
        Lines for dims (x × y × z), spacing and extent in mm, origin, direction (when not the
        identity), dtype, value range, modality, DICOM series, memory size and source.
    """
    nx, ny, nz = volume.dims
    lo, hi = volume.value_range
    sx, sy, sz = volume.spacing
    ex, ey, ez = volume.extent_mm
    lines = [
        f"dims       {nx} × {ny} × {nz} (x × y × z), {nx * ny * nz:,} voxels",
        f"spacing    {sx:.4g} × {sy:.4g} × {sz:.4g} mm",
        f"extent     {ex:.4g} × {ey:.4g} × {ez:.4g} mm",
        "origin     ({:.4g}, {:.4g}, {:.4g}) mm".format(*volume.origin),
    ]
    if not np.allclose(volume.direction, np.eye(3)):
        cols = ", ".join("({:.4g}, {:.4g}, {:.4g})".format(*volume.direction[:, a]) for a in range(3))
        lines.append(f"direction  i, j, k axes along {cols}")
    lines += [
        f"dtype      {volume.dtype}",
        f"range      {lo:.6g} … {hi:.6g}",
        f"modality   {volume.modality or 'unknown'}",
    ]
    meta = volume.metadata
    if meta.get("SeriesInstanceUID"):
        desc = meta.get("SeriesDescription")
        lines.append(f"series     {meta['SeriesInstanceUID']}" + (f" ({desc})" if desc else ""))
    if meta.get("resampled"):
        lines.append("resampled  yes (the slices were not on a regular grid)")
    lines.append(f"memory     {_format_bytes(volume.data.nbytes)}")
    if meta.get("source"):
        lines.append(f"source     {meta['source']}")
    return "\n".join(lines)


# -- shared helpers ---------------------------------------------------------------------------
def _extension(path: Path) -> str:
    name = path.name.lower()
    for ext in (".nii.gz", ".raw.gz"):
        if name.endswith(ext):
            return ext
    return path.suffix.lower()


def _finish(vol, modality, spacing, origin, key, shape, dtype, *, fmt, source=None) -> Volume:
    """Apply the generic keyword arguments, rejecting those that do not apply to ``fmt``."""
    given = {"spacing": spacing, "origin": origin, "key": key, "shape": shape, "dtype": dtype}
    unused = [name for name, value in given.items() if value is not None]
    if unused:
        raise ValueError(
            f"{', '.join(n + '=' for n in unused)} only apply to .npy/.npz/raw files; {fmt} files carry their "
            "own geometry"
        )
    if modality is not None:
        vol.modality = modality
    if source is not None:
        vol.metadata["source"] = str(source)
    return vol


def _format_bytes(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def _to_lps(space: str) -> np.ndarray:
    return _TO_LPS.get(space, np.eye(3))


# -- VTK / PyVista formats --------------------------------------------------------------------
def _load_pyvista(path: Path) -> Volume:
    import pyvista as pv  # noqa: PLC0415  (heavy import, only when needed)

    return Volume.from_pyvista(_as_image_data(pv.read(path), path))


def _as_image_data(grid, path: Path):
    """Return ``grid`` as a ``pyvista.ImageData``; a uniform RectilinearGrid is converted."""
    import pyvista as pv  # noqa: PLC0415

    if isinstance(grid, pv.ImageData):
        return grid
    if isinstance(grid, pv.RectilinearGrid):
        coords = [np.asarray(c, dtype=np.float64) for c in (grid.x, grid.y, grid.z)]
        steps = []
        for axis, c in zip("xyz", coords, strict=True):
            d = np.diff(c) if c.size > 1 else np.array([1.0])
            if not np.allclose(d, d[0], rtol=1e-4, atol=0) or d[0] == 0:
                raise ValueError(f"{path}: RectilinearGrid {axis} coordinates are not evenly spaced; got steps {d[:5]}")
            steps.append(d[0])
        image = pv.ImageData(
            dimensions=grid.dimensions,
            spacing=tuple(abs(s) for s in steps),
            origin=tuple(c[0] for c in coords),
        )
        image.direction_matrix = np.diag(np.sign(steps))
        for name in grid.point_data:
            image.point_data[name] = grid.point_data[name]
        for name in grid.cell_data:
            image.cell_data[name] = grid.cell_data[name]
        if grid.active_scalars_name:
            image.set_active_scalars(grid.active_scalars_name)
        return image
    raise ValueError(f"{path} holds a {type(grid).__name__}, not a regular image grid (ImageData)")


def _load_nifti(path: Path) -> Volume:
    import pyvista as pv  # noqa: PLC0415

    reader = pv.get_reader(str(path))
    grid = _as_image_data(reader.read(), path)
    vol = Volume.from_pyvista(grid)
    # VTK leaves NIfTI's orientation in the s/q-form matrices (sform first, as nibabel does); they
    # take VTK data coordinates (origin + spacing * index) to RAS world coordinates.
    vtk_reader = reader.reader
    matrix = vtk_reader.GetSFormMatrix() or vtk_reader.GetQFormMatrix()
    if matrix is not None:
        m = np.array([[matrix.GetElement(r, c) for c in range(4)] for r in range(4)])
        flip = _to_lps("RAS")
        vol.direction = flip @ m[:3, :3] @ vol.direction
        vol.origin = flip @ (m[:3, :3] @ vol.origin + m[:3, 3])
        if abs(np.linalg.det(vol.direction)) < 1e-9:
            raise ValueError(f"{path}: the NIfTI orientation matrix is singular: {m[:3, :3].tolist()}")
    return vol


_NRRD_TYPES = {
    **dict.fromkeys(("uchar", "unsigned char", "uint8", "uint8_t"), "u1"),
    **dict.fromkeys(("signed char", "int8", "int8_t"), "i1"),
    **dict.fromkeys(("short", "short int", "signed short", "signed short int", "int16", "int16_t"), "i2"),
    **dict.fromkeys(("ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"), "u2"),
    **dict.fromkeys(("int", "signed int", "int32", "int32_t"), "i4"),
    **dict.fromkeys(("uint", "unsigned int", "uint32", "uint32_t"), "u4"),
    **dict.fromkeys(("longlong", "long long", "long long int", "int64", "int64_t"), "i8"),
    **dict.fromkeys(("ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64_t"), "u8"),
    "float": "f4",
    "double": "f8",
}
_NRRD_SPACES = {
    "left-posterior-superior": "LPS", "lps": "LPS",
    "right-anterior-superior": "RAS", "ras": "RAS",
    "left-anterior-superior": "LAS", "las": "LAS",
}  # fmt: skip


def _load_nrrd(path: Path) -> Volume:
    """Read a 3-D scalar NRRD (raw or gzip encoding, attached or detached data)."""
    with open(path, "rb") as fh:
        magic = fh.readline()
        if not magic.startswith(b"NRRD"):
            raise ValueError(f"{path} is not a NRRD file (no NRRD magic line)")
        fields = {}
        for raw_line in fh:
            line = raw_line.decode("latin-1").rstrip("\r\n")
            if not line:
                break
            if line.startswith("#") or ":=" in line:
                continue
            name, sep, value = line.partition(": ")
            if sep:
                fields[name.strip().lower()] = value.strip()
        data_offset = fh.tell()

    def need(name):
        if name not in fields:
            raise ValueError(f"{path}: NRRD header lacks the required field {name!r}")
        return fields[name]

    if int(need("dimension")) != 3:
        raise ValueError(f"{path}: only 3-D scalar NRRD files are supported, got dimension {fields['dimension']}")
    sizes = [int(s) for s in need("sizes").split()]
    type_name = need("type").lower()
    if type_name not in _NRRD_TYPES:
        raise ValueError(f"{path}: unsupported NRRD type {type_name!r}")
    dt = np.dtype(_NRRD_TYPES[type_name])
    if dt.itemsize > 1:
        dt = dt.newbyteorder(">" if fields.get("endian", "little").lower() == "big" else "<")
    encoding = fields.get("encoding", "raw").lower()
    if encoding not in ("raw", "gzip", "gz"):
        raise ValueError(f"{path}: NRRD encoding {encoding!r} is not supported (use raw or gzip)")
    if int(fields.get("line skip", fields.get("lineskip", 0))) != 0:
        raise ValueError(f"{path}: NRRD 'line skip' is not supported")
    byte_skip = int(fields.get("byte skip", fields.get("byteskip", 0)))
    data_file = fields.get("data file", fields.get("datafile"))
    if data_file is not None:
        if data_file.split()[0] == "LIST" or len(data_file.split()) > 1:
            raise ValueError(f"{path}: NRRD data split over several files is not supported")
        data_path, data_offset = path.parent / data_file, 0
    else:
        data_path = path

    count = math.prod(sizes)
    with open(data_path, "rb") as fh:
        fh.seek(data_offset)
        blob = fh.read()
    if encoding != "raw":
        blob = gzip.decompress(blob)
    if byte_skip == -1:
        blob = blob[len(blob) - count * dt.itemsize :]
    elif byte_skip > 0:
        blob = blob[byte_skip:]
    if len(blob) < count * dt.itemsize:
        raise ValueError(
            f"{data_path}: NRRD data holds {len(blob)} bytes, need {count * dt.itemsize} for sizes {sizes}"
        )
    data = np.frombuffer(blob, dtype=dt, count=count).reshape(sizes[::-1]).astype(dt.newbyteorder("="))

    to_lps = _to_lps(_NRRD_SPACES.get(fields.get("space", "").lower(), ""))
    if "space directions" in fields:
        vectors = re.findall(r"\(([^)]*)\)", fields["space directions"])
        if len(vectors) != 3:
            raise ValueError(f"{path}: expected 3 NRRD space directions, got {fields['space directions']!r}")
        axes = np.array([[float(v) for v in vec.split(",")] for vec in vectors]).T  # columns: i, j, k
        spacing = np.linalg.norm(axes, axis=0)
        direction = to_lps @ (axes / spacing)
    else:
        spacing = [float(s) if s.lower() != "nan" else 1.0 for s in fields.get("spacings", "1 1 1").split()]
        direction = to_lps
    origin = np.zeros(3)
    if "space origin" in fields:
        origin = to_lps @ np.array([float(v) for v in fields["space origin"].strip("() ").split(",")])
    return Volume(data, spacing=spacing, origin=origin, direction=direction)


# -- NumPy and raw arrays ---------------------------------------------------------------------
def _load_array(path: Path, ext: str, *, key, shape, dtype) -> np.ndarray:
    """Read a (nz, ny, nx) array from .npy/.npz or a headerless raw file (x fastest)."""
    if ext in (".raw", ".raw.gz"):
        if shape is None or dtype is None:
            raise ValueError(f"raw file {path} has no header: pass shape=(nz, ny, nx) and dtype= (e.g. 'uint8')")
        shape = tuple(int(n) for n in shape)
        if len(shape) != 3:
            raise ValueError(f"shape must be (nz, ny, nx), got {shape}")
        dt = np.dtype(dtype)
        opener = gzip.open if ext == ".raw.gz" else open
        with opener(path, "rb") as fh:
            blob = fh.read()
        expected = math.prod(shape) * dt.itemsize
        if len(blob) != expected:
            raise ValueError(f"{path} holds {len(blob)} bytes but shape {shape} of {dt} needs {expected}")
        return np.frombuffer(blob, dtype=dt).reshape(shape).astype(dt.newbyteorder("="))  # writable copy
    if shape is not None or dtype is not None:
        raise ValueError(f"shape= and dtype= only apply to raw files, not {ext}")
    if ext == ".npy":
        data = np.load(path, allow_pickle=False)
    else:
        with np.load(path, allow_pickle=False) as archive:
            names = list(archive.files)
            if not names:
                raise ValueError(f"{path} holds no arrays")
            if key is None:
                key = "volume" if "volume" in names else names[0]
            elif key not in names:
                raise ValueError(f"{path} has no array {key!r}; it holds {names}")
            data = archive[key]
    if data.ndim != 3:
        raise ValueError(f"{path}: expected a 3-D array (nz, ny, nx), got shape {data.shape}")
    return data


# -- DICOM ------------------------------------------------------------------------------------
@dataclass
class _Frame:
    """One 2-D image of a DICOM series: a single-frame file or one frame of a multi-frame file."""

    path: Path
    frame: int  # index within the file's pixel data
    position: np.ndarray | None  # ImagePositionPatient (x, y, z) of the first pixel, mm
    orientation: np.ndarray  # ImageOrientationPatient: row cosine (3), column cosine (3)
    pixel_spacing: tuple[float, float]  # (row spacing, column spacing) in mm: DICOM's order
    slope: float
    intercept: float
    size: tuple[int, int]  # (Rows, Columns)
    n_frames: int  # frames in the file
    thickness: float | None  # SpacingBetweenSlices or SliceThickness, mm; for single slices

    @property
    def name(self) -> str:
        return f"{self.path} (frame {self.frame + 1})" if self.n_frames > 1 else str(self.path)


@dataclass
class _DicomFile:
    path: Path
    header: object  # pydicom Dataset read without pixel data
    frames: list[_Frame]


def _is_dicom(path: Path) -> bool:
    with open(path, "rb") as fh:
        preamble = fh.read(132)
    return len(preamble) == 132 and preamble[128:] == b"DICM"


def _load_dicom(files, *, source, strict, series, resample, progress) -> Volume:
    headers = _read_headers(files, strict=strict, progress=progress)
    if not headers:
        raise ValueError(f"no DICOM image files in {source} (subfolders are not searched)")
    chosen = _select_series(headers, series)
    frames = [f for h in chosen for f in h.frames]
    geom = _stack_geometry(frames, resample=resample)
    stack = _read_pixels(chosen, geom.frames, progress=progress)

    first = chosen[0].header
    meta = {
        "SeriesInstanceUID": str(first.get("SeriesInstanceUID", "")),
        "SeriesDescription": str(first.get("SeriesDescription", "")),
        "Modality": str(first.get("Modality", "")),
        "PatientID": str(first.get("PatientID", "")),
        "StudyInstanceUID": str(first.get("StudyInstanceUID", "")),
        "TransferSyntaxUID": str(_transfer_syntax(first)),
        "num_files": len(chosen),
        "num_slices": len(frames),
        "source": str(source),
        "resampled": False,
    }
    if geom.needs_resampling:
        data, origin, spacing = _resample_stack(stack, geom, dz=geom.resample_dz)
        meta["resampled"] = True
        meta["tilt_deg"] = geom.tilt_deg
    else:
        data, origin, spacing = stack, geom.origin, geom.spacing
    modality = meta["Modality"] or None
    return Volume(data, spacing=spacing, origin=origin, direction=geom.direction, modality=modality, metadata=meta)


def _read_headers(files, *, strict, progress) -> list[_DicomFile]:
    """Read every file's header (no pixel data); skip non-DICOM files unless ``strict``."""
    import pydicom  # noqa: PLC0415
    from pydicom.errors import InvalidDicomError  # noqa: PLC0415

    out = []
    for path in _progress(files, progress, "Reading DICOM headers"):
        try:
            ds = pydicom.dcmread(path, stop_before_pixels=True, force=False)
        except InvalidDicomError:
            if strict:
                raise ValueError(f"{path} is not a DICOM file") from None
            continue
        except (EOFError, OSError) as exc:
            raise ValueError(f"cannot read DICOM file {path} (truncated or damaged?): {exc}") from exc
        if "Rows" not in ds or "Columns" not in ds:
            if not strict and _is_non_image_object(ds):
                continue
            raise ValueError(
                f"{path} is a DICOM file without Rows/Columns: it is truncated or damaged, or not an image"
            )
        if int(ds.get("SamplesPerPixel", 1)) != 1:
            raise ValueError(f"{path} is a colour image (SamplesPerPixel={ds.SamplesPerPixel}); need grayscale")
        out.append(_DicomFile(path, ds, _frames_of(ds, path)))
    return out


def _is_non_image_object(ds) -> bool:
    """True for well-formed DICOM files that hold no image (DICOMDIR, reports, presentation states)."""
    sop_class = ds.get("SOPClassUID") or getattr(ds.get("file_meta"), "MediaStorageSOPClassUID", None)
    if sop_class is None:
        return False  # too damaged to tell: better an error than a silently missing slice
    return sop_class == _DICOMDIR_UID or "Image" not in sop_class.name


def _progress(items, progress, desc: str):
    if callable(progress):
        return _report_progress(items, progress, desc)
    if not progress or len(items) <= _PROGRESS_MIN_FILES:
        return items
    from tqdm.auto import tqdm  # noqa: PLC0415

    return tqdm(items, desc=desc, unit="file", file=sys.stderr, leave=False)


def _report_progress(items, callback, desc: str):
    total = len(items)
    for i, item in enumerate(items):
        callback(i, total, desc)
        yield item
    callback(total, total, desc)


def _transfer_syntax(ds):
    from pydicom.uid import UID  # noqa: PLC0415

    meta = ds.get("file_meta")
    uid = getattr(meta, "TransferSyntaxUID", None) if meta is not None else None
    return UID(uid) if uid else UID("1.2.840.10008.1.2")  # no meta: implicit VR little endian


def _frames_of(ds, path: Path) -> list[_Frame]:
    """Per-frame geometry and rescale of one file, from functional groups or top-level tags."""
    n_frames = int(ds.get("NumberOfFrames", 1) or 1)
    shared = _first_item(ds, "SharedFunctionalGroupsSequence")
    per_frame = ds.get("PerFrameFunctionalGroupsSequence")
    if per_frame is not None and len(per_frame) != n_frames:
        raise ValueError(f"{path}: PerFrameFunctionalGroupsSequence has {len(per_frame)} items for {n_frames} frames")

    def lookup(frame: int, seq: str, tag: str):
        """A tag from the frame's functional group, else the shared one, else the top level."""
        for group in (per_frame[frame] if per_frame is not None else None, shared):
            item = _first_item(group, seq) if group is not None else None
            if item is not None and tag in item:
                return item.get(tag)
        return ds.get(tag)

    size = (int(ds.Rows), int(ds.Columns))
    frames = []
    for k in range(n_frames):
        iop = lookup(k, "PlaneOrientationSequence", "ImageOrientationPatient")
        ipp = lookup(k, "PlanePositionSequence", "ImagePositionPatient")
        ps = lookup(k, "PixelMeasuresSequence", "PixelSpacing") or ds.get("ImagerPixelSpacing")
        slope = lookup(k, "PixelValueTransformationSequence", "RescaleSlope")
        intercept = lookup(k, "PixelValueTransformationSequence", "RescaleIntercept")
        if iop is None:
            iop = (1, 0, 0, 0, 1, 0)
        if ps is None:
            warnings.warn(f"{path} has no PixelSpacing; assuming 1 mm pixels", stacklevel=4)
            ps = (1.0, 1.0)
        frames.append(
            _Frame(
                path=path,
                frame=k,
                position=None if ipp is None else np.array([float(v) for v in ipp]),
                orientation=np.array([float(v) for v in iop]),
                pixel_spacing=(float(ps[0]), float(ps[1])),
                slope=1.0 if slope is None else float(slope),
                intercept=0.0 if intercept is None else float(intercept),
                size=size,
                n_frames=n_frames,
                thickness=_positive(lookup(k, "PixelMeasuresSequence", "SpacingBetweenSlices"))
                or _positive(lookup(k, "PixelMeasuresSequence", "SliceThickness")),
            )
        )
    has_frame_positions = per_frame is not None and all(
        _first_item(group, "PlanePositionSequence") is not None for group in per_frame
    )
    if n_frames > 1 and not has_frame_positions:
        _synthesize_positions(path, frames)
    return frames


def _positive(value) -> float | None:
    return float(value) if value is not None and float(value) > 0 else None


def _synthesize_positions(path: Path, frames: list[_Frame]) -> None:
    """Multi-frame file without per-frame positions: step along the normal by the slice spacing."""
    dz = frames[0].thickness
    if dz is None:
        warnings.warn(f"{path} gives no frame positions or slice spacing; assuming 1 mm between frames", stacklevel=5)
        dz = 1.0
    start = frames[0].position if frames[0].position is not None else np.zeros(3)
    normal = np.cross(frames[0].orientation[:3], frames[0].orientation[3:])
    normal /= np.linalg.norm(normal)
    for k, f in enumerate(frames):
        f.position = start + k * float(dz) * normal


def _first_item(ds, keyword):
    seq = ds.get(keyword) if ds is not None else None
    return seq[0] if seq else None


def _series_label(header) -> str:
    return str(header.get("SeriesInstanceUID", "")) or "(no SeriesInstanceUID)"


def _select_series(headers: list[_DicomFile], series) -> list[_DicomFile]:
    groups: dict[str, list[_DicomFile]] = {}
    for h in headers:
        groups.setdefault(_series_label(h.header), []).append(h)

    def sort_key(uid):
        number = groups[uid][0].header.get("SeriesNumber")
        return (number is None, int(number) if number is not None else 0, uid)

    uids = sorted(groups, key=sort_key)
    if series is None:
        if len(uids) == 1:
            return groups[uids[0]]
        listing = "\n".join(
            f"  [{i}] {uid}  {str(groups[uid][0].header.get('SeriesDescription', '')) or '(no description)'!r}  "
            f"({sum(len(h.frames) for h in groups[uid])} slices)"
            for i, uid in enumerate(uids)
        )
        raise ValueError(
            f"found {len(uids)} DICOM series; pass series= with a SeriesInstanceUID or an index:\n{listing}"
        )
    if isinstance(series, (int, np.integer)) and not isinstance(series, bool):
        if not -len(uids) <= series < len(uids):
            raise ValueError(f"series index {series} out of range: there are {len(uids)} series {uids}")
        return groups[uids[series]]
    if str(series) not in groups:
        raise ValueError(f"no series with SeriesInstanceUID {series!r}; found {uids}")
    return groups[str(series)]


@dataclass
class _StackGeometry:
    frames: list[_Frame]  # sorted along the slice normal
    heights: np.ndarray  # (n,) position of each slice along the normal, mm
    origin: np.ndarray
    spacing: tuple[float, float, float]  # (x, y, z) mm
    direction: np.ndarray  # columns: row cosine, column cosine, normal
    needs_resampling: bool = False
    resample_dz: float = 0.0
    tilt_deg: float = 0.0


def _stack_geometry(frames: list[_Frame], *, resample) -> _StackGeometry:
    """Sort slices along their normal and check they form a regular grid."""
    ref = frames[0]
    if any(f.size != ref.size for f in frames):
        odd = next(f for f in frames if f.size != ref.size)
        raise ValueError(
            f"the slices differ in size: {ref.name} has {ref.size[0]} rows x {ref.size[1]} columns, "
            f"{odd.name} has {odd.size[0]} x {odd.size[1]}; a volume needs one size"
        )
    for f in frames:
        if np.abs(f.orientation - ref.orientation).max() > _ORIENT_TOL:
            raise GeometryError(
                f"image orientation differs between slices: {ref.orientation.tolist()} in {ref.name}, "
                f"{f.orientation.tolist()} in {f.name}; such a series cannot be loaded as one volume"
            )
        if not np.allclose(f.pixel_spacing, ref.pixel_spacing, rtol=1e-4, atol=0):
            raise GeometryError(
                f"pixel spacing differs between slices: {ref.pixel_spacing} mm in {ref.name}, "
                f"{f.pixel_spacing} mm in {f.name}"
            )
        if f.position is None and len(frames) > 1:
            raise ValueError(f"{f.name} has no ImagePositionPatient; the slices cannot be ordered")

    row, col = ref.orientation[:3], ref.orientation[3:]
    row, col = row / np.linalg.norm(row), col / np.linalg.norm(col)
    if abs(row @ col) > _ORTHO_TOL:
        raise GeometryError(
            f"ImageOrientationPatient {ref.orientation.tolist()} of {ref.name} is not orthogonal "
            f"(row · column = {row @ col:.4f}); warpvol cannot load it, not even with resample=True"
        )
    col = col - (row @ col) * row  # remove rounding error so the direction is orthonormal
    col /= np.linalg.norm(col)
    normal = np.cross(row, col)
    direction = np.column_stack([row, col, normal])
    dy, dx = ref.pixel_spacing

    if len(frames) == 1:
        dz = ref.thickness or 1.0
        pos = ref.position if ref.position is not None else np.zeros(3)
        return _StackGeometry(frames, np.array([pos @ normal]), pos, (dx, dy, dz), direction)

    positions = np.array([f.position for f in frames])
    heights = positions @ normal
    order = np.argsort(heights, kind="stable")
    frames = [frames[i] for i in order]
    positions, heights = positions[order], heights[order]
    gaps = np.diff(heights)
    dup = np.flatnonzero(gaps < _DUPLICATE_MM)
    if dup.size:
        pairs = "; ".join(f"{frames[i].name} and {frames[i + 1].name}" for i in dup[:5])
        raise ValueError(
            f"{dup.size} pair(s) of slices share a position along the slice normal "
            f"(at {heights[dup[0]]:.3f} mm): {pairs}. Remove the duplicates or load one series/echo/phase at a time"
        )

    # In-plane drift of the slice positions relative to the first slice: a gantry tilt shears the stack.
    offsets = positions - positions[0]
    drift = np.linalg.norm(offsets - np.outer(offsets @ normal, normal), axis=1)
    rise = heights - heights[0]
    sheared = bool(np.any(drift > _GAP_ABS_MM + math.tan(math.radians(_TILT_DEG)) * rise))
    tilt_deg = math.degrees(math.atan2(drift[-1], rise[-1]))
    median = float(np.median(gaps))
    uneven = float(np.abs(gaps - median).max()) > max(_GAP_ABS_MM, _GAP_REL * median)

    geom = _StackGeometry(
        frames, heights, positions[0], (dx, dy, float(rise[-1]) / (len(frames) - 1)), direction, tilt_deg=tilt_deg
    )
    if not (sheared or uneven):
        return geom
    if resample is False or resample is None:
        problems = []
        if sheared:
            problems.append(f"gantry tilt of {tilt_deg:.2f}° (slice positions drift in-plane, shearing the stack)")
        if uneven:
            problems.append(
                f"uneven gaps between slices: {gaps.min():.3f} to {gaps.max():.3f} mm (median {median:.3f} mm)"
            )
        else:
            problems.append(f"gaps {gaps.min():.3f} to {gaps.max():.3f} mm")
        raise GeometryError(
            f"the {len(frames)} slices of {_stack_source(frames)} are not on a regular grid: {'; '.join(problems)}. "
            f"Pass resample=True to resample them onto a regular grid along the slice normal "
            f"(z spacing = smallest gap, {gaps.min():.3f} mm) or resample=<z spacing in mm>"
        )
    dz = float(gaps.min()) if resample is True else float(resample)
    if not dz > 0:
        raise ValueError(f"resample must be True or a z spacing > 0 in mm, got {resample!r}")
    geom.needs_resampling, geom.resample_dz = True, dz
    return geom


def _stack_source(frames: list[_Frame]) -> Path:
    """The file (multi-frame) or folder the slices come from, for messages."""
    paths = {f.path for f in frames}
    return frames[0].path if len(paths) == 1 else frames[0].path.parent


def _decoder_missing(transfer_syntax) -> bool:
    """True when pydicom has no usable decoder plugin for this compressed transfer syntax."""
    try:
        from pydicom.pixels import get_decoder  # noqa: PLC0415  (pydicom >= 3)
    except ImportError:
        return False  # pydicom 2 cannot tell in advance; its pixel handlers raise instead
    try:
        return not get_decoder(transfer_syntax).is_available
    except NotImplementedError:
        return True


def _codec_error(transfer_syntax, path) -> RuntimeError:
    return RuntimeError(
        f"cannot decode {path}: no decoder is installed for its transfer syntax "
        f"{transfer_syntax.name} ({transfer_syntax}). Install the plugins with {_CODECS_HINT}"
    )


def _read_pixels(files: list[_DicomFile], frames: list[_Frame], *, progress) -> np.ndarray:
    """Decode the sorted frames and apply RescaleSlope/Intercept; returns (n, rows, cols)."""
    import pydicom  # noqa: PLC0415

    checked = set()
    for f in files:
        ts = _transfer_syntax(f.header)
        if ts not in checked and ts.is_compressed and _decoder_missing(ts):
            raise _codec_error(ts, f.path)
        checked.add(ts)

    index = {(fr.path, fr.frame): k for k, fr in enumerate(frames)}
    rows, cols = int(files[0].header.Rows), int(files[0].header.Columns)
    raw = None
    for f in _progress(files, progress, "Reading DICOM slices"):
        try:
            ds = pydicom.dcmread(f.path)
        except Exception as exc:  # pydicom raises many types on damaged files
            raise ValueError(f"cannot read DICOM file {f.path} (truncated or damaged?): {exc}") from exc
        if not any(tag in ds for tag in ("PixelData", "FloatPixelData", "DoubleFloatPixelData")):
            raise ValueError(f"{f.path} has no PixelData element (truncated, or not an image)")
        ts = _transfer_syntax(ds)
        try:
            pixels = ds.pixel_array
        except Exception as exc:  # damaged data and missing plugins surface as assorted exception types
            message = str(exc).lower()
            if ts.is_compressed and any(w in message for w in ("plugin", "handler", "dependenc", "not installed")):
                raise _codec_error(ts, f.path) from exc
            raise ValueError(f"cannot decode the pixel data of {f.path} (truncated or damaged?): {exc}") from exc
        pixels = pixels.reshape(len(f.frames), rows, cols)
        if raw is None:
            raw = np.empty((len(frames), rows, cols), dtype=pixels.dtype)
        elif pixels.dtype != raw.dtype:
            raw = raw.astype(np.result_type(raw.dtype, pixels.dtype))
        for fr in f.frames:
            raw[index[(fr.path, fr.frame)]] = pixels[fr.frame]
    return _rescale(raw, frames)


def _rescale(raw: np.ndarray, frames: list[_Frame]) -> np.ndarray:
    """Apply per-slice slope/intercept, keeping int16 for integral rescales that fit (CT HU)."""
    slopes = np.array([f.slope for f in frames])
    intercepts = np.array([f.intercept for f in frames])
    if np.all(slopes == 1) and np.all(intercepts == 0):
        return raw
    if np.all(slopes == np.round(slopes)) and np.all(intercepts == np.round(intercepts)):
        lo = np.array([s.min() for s in raw], dtype=np.float64)
        hi = np.array([s.max() for s in raw], dtype=np.float64)
        ends = np.stack([lo * slopes, hi * slopes]) + intercepts
        info = np.iinfo(np.int16)
        if ends.min() >= info.min and ends.max() <= info.max:
            out = np.empty(raw.shape, dtype=np.int16)
            for k in range(len(raw)):
                out[k] = raw[k].astype(np.int32) * int(slopes[k]) + int(intercepts[k])
            return out
    out = np.empty(raw.shape, dtype=np.float32)
    for k in range(len(raw)):
        out[k] = raw[k].astype(np.float64) * slopes[k] + intercepts[k]
    return out


# -- resampling of irregular stacks -----------------------------------------------------------
def _resample_stack(stack: np.ndarray, geom: _StackGeometry, *, dz: float):
    """Resample sorted, possibly sheared and unevenly spaced slices onto a regular grid.

    The grid's axes are the row cosine, column cosine and slice normal; it keeps the pixel
    spacing in-plane, spans the union of the slices' footprints and steps ``dz`` mm along the
    normal from the first slice. Each output voxel is linearly interpolated along the normal
    between the two bracketing slices, each sampled bilinearly at the voxel's in-plane
    position (which differs between slices when the stack is sheared). Voxels outside the
    acquired data get the stack's minimum (air for CT). Integer data is rounded back to its
    dtype.

    Args:
        stack: Slices (n, rows, cols) in the order of ``geom.frames``.
        geom: Sorted geometry from :func:`_stack_geometry`.
        dz: Output slice spacing along the normal, mm.

    Returns:
        ``(data, origin, spacing)``: data (nz, ny, nx), origin (3,) mm, spacing (x, y, z) mm.
    """
    row, col = geom.direction[:, 0], geom.direction[:, 1]
    dx, dy = geom.spacing[0], geom.spacing[1]
    positions = np.array([f.position for f in geom.frames])
    heights = geom.heights
    n, rows, cols = stack.shape
    # Where each slice's pixel (0, 0) falls in the output grid, in output pixels.
    u, v = positions @ row, positions @ col
    col_shift, row_shift = (u - u.min()) / dx, (v - v.min()) / dy
    nx = math.floor(col_shift.max() + cols - 1 + 1e-6) + 1
    ny = math.floor(row_shift.max() + rows - 1 + 1e-6) + 1
    nz = math.floor((heights[-1] - heights[0]) / dz + 1e-6) + 1
    fill = stack.min()

    planes: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def plane(k: int):
        if k not in planes:
            if len(planes) > 2:
                planes.pop(min(planes))
            planes[k] = _sample_plane(stack[k], np.arange(nx) - col_shift[k], np.arange(ny) - row_shift[k])
        return planes[k]

    out = np.empty((nz, ny, nx), dtype=stack.dtype)
    for m in range(nz):
        h = heights[0] + m * dz
        k = int(np.clip(np.searchsorted(heights, h, side="right") - 1, 0, n - 2))
        t = float(np.clip((h - heights[k]) / (heights[k + 1] - heights[k]), 0.0, 1.0))
        if t < 1e-6 or t > 1 - 1e-6:
            values, inside = plane(k if t < 0.5 else k + 1)
        else:
            (a, in_a), (b, in_b) = plane(k), plane(k + 1)
            values, inside = (1 - t) * a + t * b, in_a & in_b
        values = np.where(inside, values, fill)
        if out.dtype.kind in "iu":
            values = np.rint(values)
        out[m] = values
    origin = u.min() * row + v.min() * col + heights[0] * geom.direction[:, 2]
    return out, origin, (dx, dy, dz)


def _sample_plane(image: np.ndarray, cols_at: np.ndarray, rows_at: np.ndarray):
    """Bilinear samples of ``image`` (rows, cols) on the grid ``rows_at`` × ``cols_at`` (pixels).

    Returns:
        ``(values, inside)``, both (len(rows_at), len(cols_at)); ``inside`` is False where the
        sample lies outside the image.
    """
    c0, c1, cw, c_in = _linear_taps(cols_at, image.shape[1])
    r0, r1, rw, r_in = _linear_taps(rows_at, image.shape[0])
    img = image.astype(np.float64, copy=False)
    along_rows = img[:, c0] * (1 - cw) + img[:, c1] * cw
    values = along_rows[r0] * (1 - rw)[:, None] + along_rows[r1] * rw[:, None]
    return values, r_in[:, None] & c_in[None, :]


def _linear_taps(pos: np.ndarray, n: int):
    """Neighbour indices, weight of the upper one, and inside-mask for 1-D linear interpolation."""
    inside = (pos > -1e-6) & (pos < n - 1 + 1e-6)
    p = np.clip(pos, 0, n - 1)
    i0 = np.minimum(np.floor(p).astype(np.intp), max(n - 2, 0))
    i1 = np.minimum(i0 + 1, n - 1)
    return i0, i1, p - i0, inside

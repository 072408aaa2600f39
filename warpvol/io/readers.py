"""The one extension table and :func:`load`, the door every reader is reached through (the
package's doc, :mod:`warpvol.io`, says what each format gives). Here, not in ``io/__init__.py``,
so that :func:`warpvol.as_volume` reaches the readers without the writer, which takes what
``as_volume`` takes."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from warpvol.volume import Volume

from ._common import extension
from .arrays import read_npy, read_npz, read_raw
from .dicom import is_dicom, load_dicom
from .metaimage import read_metaimage
from .nifti import read_nifti
from .nrrd import read_nrrd
from .omezarr import is_zarr_path
from .vtkformats import read_vtk

__all__ = ["SUPPORTED_FORMATS", "describe", "load"]

#: The one extension table: file name ending → (reader, the load() keywords it takes).
#: DICOM is recognised by content instead (any name, or a folder).
_READERS: dict[str, tuple[Callable[..., Volume], tuple[str, ...]]] = {
    ".mha": (read_metaimage, ()),
    ".mhd": (read_metaimage, ()),
    ".nii": (read_nifti, ()),
    ".nii.gz": (read_nifti, ()),
    ".nrrd": (read_nrrd, ()),
    ".nhdr": (read_nrrd, ()),
    ".vti": (read_vtk, ()),
    ".vtk": (read_vtk, ()),
    ".npy": (read_npy, ("spacing", "origin")),
    ".npz": (read_npz, ("spacing", "origin", "key")),
    ".raw": (read_raw, ("spacing", "origin", "shape", "dtype")),
    ".raw.gz": (read_raw, ("spacing", "origin", "shape", "dtype")),
}

#: File name endings :func:`load` understands besides DICOM (which is recognised by content);
#: ``.zarr`` is a folder (an OME-Zarr store).
SUPPORTED_FORMATS = tuple(_READERS) + (".zarr",)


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
    level: int | None = None,
    strict: bool | None = None,
):
    """Load a volume from a DICOM series or a 3-D image file.

    Args:
        path: A DICOM folder (files directly inside it; subfolders are not searched and
            non-DICOM files are skipped, but an empty or damaged slice is an error), a
            list/tuple of DICOM files, a single DICOM file (one slice or multi-frame), or a file
            of another format chosen by its extension (see :data:`SUPPORTED_FORMATS`).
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
        key: Array name inside a ``.npz`` file; default ``"volume"``, else the first array.
        modality: Overrides the modality (DICOM reads it from the Modality tag).
        shape: Array shape (nz, ny, nx) of a raw file (x fastest on disk); required there.
        dtype: NumPy dtype of a raw file, e.g. ``"uint8"`` or ``"<i2"``; required there.
        level: OME-Zarr only: read this level (0 the finest) whole and return it as a Volume.
        strict: OME-Zarr only: how missing chunks are read (see :class:`~warpvol.MultiscaleVolume`).

    Returns:
        An OME-Zarr store: a :class:`~warpvol.MultiscaleVolume` (metadata only), or with
        ``level`` that level as a Volume. Every other format: the volume, its ``data`` read-only. DICOM metadata (series UID and description,
        patient ID, transfer syntax, source, file count) is in ``volume.metadata``; every
        format records ``metadata["source"]``.

    Raises:
        FileNotFoundError: ``path``, a listed file, or a header's data file does not exist.
        ValueError: Unsupported extension; a damaged, truncated or inconsistent file (the
            message names the file and the field); several DICOM series and no ``series=``;
            duplicate slice positions; slices of different sizes; or bad arguments.
        GeometryError: The DICOM slices are not on a regular grid and ``resample`` is off.
        StoreError: An OME-Zarr store that is not a readable image, or a lost or damaged chunk.
        RuntimeError: No decoder plugin is installed for a compressed DICOM transfer syntax.
    """
    given = {"spacing": spacing, "origin": origin, "key": key, "shape": shape, "dtype": dtype}
    given = {name: value for name, value in given.items() if value is not None}
    if isinstance(path, (list, tuple)):
        files = [Path(p) for p in path]
        if not files:
            raise ValueError("load() got an empty list of DICOM files")
        for f in files:
            if not f.is_file():
                raise FileNotFoundError(f"no such DICOM file: {f}")
        _refuse(given, (), "DICOM")
        if level is not None or strict is not None:
            raise ValueError("level= and strict= apply to OME-Zarr stores, not to DICOM files")
        vol = load_dicom(files, source=files[0].parent, strict=True, series=series, resample=resample,
                         progress=progress)  # fmt: skip
        return _with_modality(vol, modality)
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such file or folder: {path}")
    if is_zarr_path(path):
        _refuse(given, (), "OME-Zarr")
        if series is not None or resample:
            raise ValueError("series= and resample= apply to DICOM; an OME-Zarr store holds one image")
        return _load_zarr(path, level=level, strict=strict, modality=modality)
    if level is not None or strict is not None:
        raise ValueError(f"level= and strict= apply to OME-Zarr stores; {path} is not one")
    if path.is_dir():
        _refuse(given, (), "DICOM")
        files = sorted(p for p in path.iterdir() if p.is_file())
        vol = load_dicom(files, source=path, strict=False, series=series, resample=resample, progress=progress)
        return _with_modality(vol, modality)
    return _with_modality(_load_file(path, given, series=series, resample=resample, progress=progress), modality)


def _load_file(path: Path, given: dict, *, series, resample, progress) -> Volume:
    """One file: a reader from the extension table, else DICOM recognised by its content."""
    ext = extension(path)
    if ext in _READERS:
        reader, takes = _READERS[ext]
        _refuse(given, takes, ext)
        try:
            vol = reader(path, **given)
        except (ValueError, TypeError) as exc:  # e.g. Volume's own checks of a header's spacing
            if str(path) in str(exc):
                raise
            raise _named(exc, path) from exc
        vol.metadata["source"] = str(path)
        return vol
    if is_dicom(path):
        _refuse(given, (), "DICOM")
        return load_dicom([path], source=path, strict=True, series=series, resample=resample, progress=progress)
    raise ValueError(
        f"{path} is not a DICOM file and its extension {ext or '(none)'!r} is not supported; "
        f"expected a DICOM file or folder or one of {', '.join(SUPPORTED_FORMATS)}"
    )


def _load_zarr(path: Path, *, level, strict, modality):
    from warpvol.multiscale import open_multiscale  # noqa: PLC0415  (zarr is imported only here)

    ms = open_multiscale(path, strict=strict)
    if modality is not None:
        ms.modality = modality
    return ms if level is None else ms.to_volume(level)


def describe(volume: Volume) -> str:
    """Multi-line summary of a volume: the same as :meth:`Volume.describe() <warpvol.volume.Volume.describe>`."""
    return volume.describe()


def _refuse(given: dict, takes: tuple[str, ...], fmt: str) -> None:
    """Reject keywords that do not apply to ``fmt``, saying which formats they are for."""
    unused = [name for name in given if name not in takes]
    if not unused:
        return
    where = sorted({ext for ext, (_, names) in _READERS.items() if any(n in names for n in unused)})
    carries = "carry their own geometry" if not takes else f"take only {', '.join(n + '=' for n in takes)}"
    names = ", ".join(n + "=" for n in unused)
    raise ValueError(f"{names} only apply to {'/'.join(where)} files; {fmt} files {carries}")


def _named(exc: Exception, path: Path) -> Exception:
    """``exc`` with the file name in front, of the same type where that type allows."""
    try:
        return type(exc)(f"{path}: {exc}")
    except Exception:
        return ValueError(f"{path}: {exc}")


def _with_modality(vol: Volume, modality: str | None) -> Volume:
    if modality is not None:
        # The volume was made just now and nobody else holds it: set the field in place rather
        # than copy it with dataclasses.replace (a Volume is otherwise immutable).
        object.__setattr__(vol, "modality", modality)
    return vol

"""NIfTI-1/2 (``.nii``, ``.nii.gz``) through nibabel, with the data size checked against the header.

World geometry: the sform when its code is set, else the qform (nibabel's choice), taken from
NIfTI's RAS to warpvol's LPS. With neither set, the grid keeps pixdim spacing, origin 0 and the
identity direction (as VTK's reader gave). Scaling (scl_slope/scl_inter) is applied.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from warpvol.volume import Volume

from ._common import frozen, gunzip, to_lps

_FIX = "the file is truncated or damaged; re-export it"


def read_nifti(path: Path) -> Volume:
    """Read a 3-D scalar NIfTI image; raises ``ValueError`` naming the file on any damage."""
    img, nbytes = _open(path)
    header = img.header
    shape = tuple(int(n) for n in img.shape)
    while len(shape) > 3 and shape[-1] == 1:
        shape = shape[:-1]  # a trailing time axis of length 1 is still a volume
    if len(shape) not in (2, 3):
        raise ValueError(f"{path}: NIfTI dim = {img.shape}; warpvol needs a 3-D scalar image")
    _check_size(path, header, int(img.dataobj.offset), nbytes)
    try:
        raw = np.asanyarray(img.dataobj)
    except Exception as exc:  # nibabel raises assorted types on short or odd data
        raise ValueError(f"cannot read the voxel data of {path}: {exc}; {_FIX}") from exc
    # NIfTI is x fastest, so nibabel's array is (x, y, z); a Volume is (z, y, x).
    data = raw.reshape(shape + (1,) * (3 - len(shape))).transpose(2, 1, 0)

    affine = header.get_best_affine()
    if max(int(header["sform_code"]), int(header["qform_code"])) > 0:
        m = to_lps("RAS") @ affine[:3, :3]
        spacing = np.linalg.norm(m, axis=0)
        ok = np.all(np.isfinite(affine[:3])) and np.all(spacing > 0)
        direction = m / np.where(spacing > 0, spacing, 1.0)
        if not ok or abs(np.linalg.det(direction)) < 1e-9:  # the check Volume applies
            form = "sform" if int(header["sform_code"]) > 0 else "qform"
            raise ValueError(f"{path}: the NIfTI {form} matrix {affine[:3].tolist()} is singular or not "
                             "finite; fix the header's orientation (srow_x/y/z, or the quaternion and pixdim)")
        origin = to_lps("RAS") @ affine[:3, 3]
    else:
        zooms = np.array([float(z) for z in header.get_zooms()[:3]] + [1.0] * (3 - len(shape)))
        spacing, direction, origin = np.where(zooms > 0, zooms, 1.0), np.eye(3), np.zeros(3)
    return Volume(frozen(data), spacing=spacing, origin=origin, direction=direction)


def _open(path: Path):
    """The nibabel image and the file's (decompressed) length in bytes."""
    import nibabel as nib  # noqa: PLC0415

    if not path.name.lower().endswith(".gz"):
        try:
            return nib.load(str(path), mmap=False), path.stat().st_size
        except Exception as exc:  # ImageFileError, HeaderDataError, ValueError ...
            raise ValueError(f"cannot read {path} as NIfTI: {exc}; {_FIX}") from exc
    blob = gunzip(path)  # once, checked; nibabel then parses the bytes
    sizeof_hdr = {int.from_bytes(blob[:4], order) for order in ("little", "big")} if len(blob) >= 4 else set()
    klass = nib.Nifti1Image if 348 in sizeof_hdr else nib.Nifti2Image if 540 in sizeof_hdr else None
    if klass is None:
        raise ValueError(f"{path} is not a NIfTI file: sizeof_hdr is neither 348 (NIfTI-1) nor 540 (NIfTI-2)")
    try:
        return klass.from_bytes(blob), len(blob)
    except Exception as exc:
        raise ValueError(f"cannot read {path} as NIfTI: {exc}; {_FIX}") from exc


def _check_size(path: Path, header, offset: int, nbytes: int) -> None:
    """The voxel data after ``offset`` holds exactly prod(dim) × bitpix/8 bytes.

    ``offset`` is the image proxy's: nibabel zeroes vox_offset in ``img.header``.
    """
    dims = [int(n) for n in header.get_data_shape()]
    need = int(np.prod(dims, dtype=np.int64)) * header.get_data_dtype().itemsize
    have = nbytes - offset
    if have != need:
        raise ValueError(
            f"{path}: the header's dim {dims} of {header.get_data_dtype()} needs {need} bytes after "
            f"vox_offset {offset}, but the file holds {have}: "
            f"{'truncated' if have < need else 'dim or datatype in the header is wrong'}; {_FIX}"
        )

"""Load volumes from DICOM series and common 3-D file formats.

:func:`load` returns a :class:`~warpvol.volume.Volume` for every format but OME-Zarr:

* DICOM (:mod:`warpvol.io.dicom`): a folder of slices, a list of slice files, a single slice or
  a multi-frame (enhanced) file. Read with pydicom; compressed transfer syntaxes need the
  decoder plugins of ``pip install "warpvol[dicom-codecs]"``.
* MetaImage ``.mha``/``.mhd`` (:mod:`~warpvol.io.metaimage`; header checked here, then VTK),
  VTK ``.vti``/``.vtk`` (:mod:`~warpvol.io.vtkformats`), NIfTI ``.nii``/``.nii.gz``
  (:mod:`~warpvol.io.nifti`, nibabel) and NRRD ``.nrrd``/``.nhdr`` (:mod:`~warpvol.io.nrrd`, pynrrd).
* NumPy arrays ``.npy``/``.npz`` and headerless raw files ``.raw``/``.raw.gz``
  (:mod:`~warpvol.io.arrays`).
* OME-Zarr 0.4 / 0.5 images (a folder ending in ``.zarr`` or holding Zarr metadata;
  :mod:`~warpvol.io.omezarr`, the ``zarr`` extra): a :class:`~warpvol.MultiscaleVolume` that
  reads nothing until asked, or with ``level=k`` that level as a Volume.

Readers never return partial data: a header that does not parse, a data file that is missing
or holds a different byte count than its header says, or a compressed stream that ends early
raises (``ValueError``, ``FileNotFoundError`` or, for DICOM geometry, :class:`GeometryError`)
with the file, the field and what to do. The arrays they return are read-only (see
:class:`~warpvol.volume.Volume`).

World coordinates are DICOM patient coordinates (LPS: +x towards the patient's left, +y towards
the back, +z towards the head), in mm. NIfTI (RAS) and NRRD spaces declared as RAS/LAS are
converted to LPS, so a series loads at the same world position in any of these formats.
"""

from __future__ import annotations

from ._common import GeometryError
from .omezarr import StoreError, is_zarr_path  # noqa: F401  (warpvol.io.is_zarr_path: the CLI's)
from .omezarr_write import save_ome_zarr  # imports zarr only when called
from .readers import SUPPORTED_FORMATS, describe, load

__all__ = ["SUPPORTED_FORMATS", "GeometryError", "StoreError", "describe", "load", "save_ome_zarr"]

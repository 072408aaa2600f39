"""What ``render``, ``Renderer`` and ``Viewer`` accept as a volume, turned into a :class:`Volume` in one place.

:func:`as_volume` takes a :class:`Volume`, a path (or a list of DICOM files) that
:func:`warpvol.load` reads, a NumPy array (or anything with ``__array__``: dask, zarr, xarray,
a CPU torch tensor) or a ``pyvista.ImageData`` / ``vtkImageData``, and refuses anything else
with a ``TypeError`` naming the type and what is accepted.

Until the renderer streams bricks, a :class:`~warpvol.MultiscaleVolume` (and an OME-Zarr path)
becomes its level 0 read whole, and a dask or zarr array is computed whole; either is refused
with a ``MemoryError`` when it needs more than half the memory available (the message lists the
levels that fit, or points to :func:`warpvol.open_multiscale`).

Axis order, decided once:

* An array is indexed ``[z, y, x]`` (slowest axis first), as NumPy, napari, DICOM stacks and
  ``Volume.data`` are. PyVista's ``pyvista.wrap(array)`` reads the first axis as x instead: pass
  ``array.transpose(2, 1, 0)`` of such an array, or the ``ImageData`` itself.
* ``spacing`` and ``origin`` are (x, y, z), as ``pyvista.ImageData``, VTK and :class:`Volume`
  take them. ``scale`` and ``translate`` are napari's ``view_image`` keywords, in the array's
  (z, y, x) order. Give one pair or the other, never both names for the same thing.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import numpy as np

from .limits import check_lazy_array
from .multiscale import MultiscaleVolume
from .volume import Volume

__all__ = ["ACCEPTED", "as_volume", "sample_path"]

#: What :func:`as_volume` accepts, as its error message says it.
ACCEPTED = ("a warpvol.Volume, a path that warpvol.load reads (or a list of DICOM files), a NumPy array "
            "indexed (z, y, x), or a pyvista.ImageData")


def sample_path() -> Path:
    """The bundled CT head phantom: a folder of 28 DICOM slices, 128×128, 1.8×1.8×5 mm, HU
    (BSD-2, derived from dcm_qa_ct; see its LICENSE). ``wv.load(wv.sample_path())`` reads it."""
    return Path(str(resources.files("warpvol") / "data" / "ct_head_phantom_128px"))


def _xyz(name: str, value, napari_name: str | None = None, napari_value=None):
    """The (x, y, z) triple from ``name`` or, reversed, from napari's (z, y, x) ``napari_name``."""
    if value is not None and napari_value is not None:
        raise ValueError(f"give {name}= (x, y, z) or {napari_name}= (z, y, x), not both")
    if napari_value is None:
        return value
    zyx = np.asarray(napari_value, dtype=np.float64).reshape(-1)
    if zyx.shape != (3,):
        raise ValueError(f"{napari_name} must have 3 components (z, y, x), as napari's, got {napari_value!r}")
    return tuple(zyx[::-1])


def _type_name(obj) -> str:
    t = type(obj)
    return t.__name__ if t.__module__ == "builtins" else f"{t.__module__}.{t.__qualname__}"


def _is_vtk_object(obj) -> bool:
    module = type(obj).__module__ or ""
    return module.split(".")[0] in ("pyvista", "vtkmodules", "vtk")


def as_volume(source, who: str = "warpvol", *, spacing=None, origin=None, scale=None, translate=None,
              **load_kwargs) -> Volume:
    """``source`` as a :class:`Volume`.

    Args:
        source: A :class:`Volume` (returned as it is); a ``str`` / ``os.PathLike`` (or a list of
            them: DICOM slices) that :func:`warpvol.load` reads; an array-like indexed
            (z, y, x); or a ``pyvista.ImageData`` / ``vtkImageData`` (its geometry and active
            point scalars, as :meth:`Volume.from_pyvista`).
        who: The caller's name, for error messages.
        spacing, origin: (x, y, z) mm, for arrays (default 1 mm and 0) and the files whose
            loader takes them (``.npy``, ``.npz``, raw).
        scale, translate: napari's names for the same, in (z, y, x) order.
        **load_kwargs: Passed to :func:`warpvol.load` for a path (``series``, ``resample``,
            ``modality``, ``key``, ``shape``, ``dtype``, ``progress``); for an array only
            ``modality``; for an ImageData ``scalars`` and ``modality``.

    Raises:
        TypeError: ``source`` is none of these; the message names its type and what is accepted.
        ValueError: a keyword that does not apply to this kind of source (the geometry of a
            Volume or an ImageData is its own), or a bad value.
    """
    spacing = _xyz("spacing", spacing, "scale", scale)
    origin = _xyz("origin", origin, "translate", translate)
    geometry = {k: v for k, v in (("spacing", spacing), ("origin", origin)) if v is not None}
    if isinstance(source, Volume):
        _refuse(who, "a warpvol.Volume", {**geometry, **load_kwargs},
                "it carries its own geometry; change it with dataclasses.replace(volume, spacing=...)")
        return source
    if isinstance(source, (str, os.PathLike)) or (
            isinstance(source, (list, tuple)) and source and all(isinstance(p, (str, os.PathLike)) for p in source)):
        from .io.readers import load  # noqa: PLC0415  (the readers are imported when a path is given)

        load_kwargs.setdefault("progress", False)
        got = load(source if isinstance(source, (list, tuple)) else Path(source), **geometry, **load_kwargs)
        return got if isinstance(got, Volume) else _in_core(got, who)
    if isinstance(source, MultiscaleVolume):
        _refuse(who, "a warpvol.MultiscaleVolume", {**geometry, **load_kwargs},
                "it carries its own geometry; pick a level with multiscale.to_volume(level)")
        return _in_core(source, who)
    if _is_vtk_object(source):
        return _from_grid(source, who, geometry, load_kwargs)
    if isinstance(source, np.ndarray) or hasattr(source, "__array__"):
        extra = {k: v for k, v in load_kwargs.items() if k != "modality"}
        _refuse(who, "an array", extra, "only spacing, origin (or scale, translate) and modality apply")
        check_lazy_array(source, who)
        return Volume(np.asarray(source), **geometry, modality=load_kwargs.get("modality"),
                      metadata={"source": f"array {_type_name(source)}"})
    raise TypeError(f"{who} takes {ACCEPTED}; got {_type_name(source)}")


def _in_core(ms: MultiscaleVolume, who: str) -> Volume:
    """Level 0 of a MultiscaleVolume read whole, until the renderer streams bricks (issue #20 items 3-6)."""
    try:
        return ms.to_volume(0)
    except MemoryError as exc:
        raise MemoryError(f"{who} renders a volume held in memory: {exc}") from None


def _from_grid(source, who: str, geometry: dict, kwargs: dict) -> Volume:
    import pyvista as pv  # noqa: PLC0415

    try:
        grid = source if isinstance(source, pv.DataSet) else pv.wrap(source)
    except Exception:  # noqa: BLE001  (pyvista raises assorted types for what it cannot wrap)
        grid = None
    if not isinstance(grid, pv.ImageData):
        raise TypeError(f"{who} takes {ACCEPTED}; got {_type_name(source)}, which is not a regular grid: "
                        "resample it onto a pyvista.ImageData first (e.g. ImageData.sample)")
    _refuse(who, "a pyvista.ImageData", {**geometry, **{k: v for k, v in kwargs.items()
                                                         if k not in ("scalars", "modality")}},
            "it carries its own geometry; set grid.spacing / grid.origin, or pick the array with scalars=")
    vol = Volume.from_pyvista(grid, scalars=kwargs.get("scalars"), modality=kwargs.get("modality"))
    vol.metadata["source"] = f"{_type_name(source)} {vol.metadata['scalars']!r}"
    return vol


def _refuse(who: str, what: str, given: dict, why: str) -> None:
    given = {k: v for k, v in given.items() if v is not None}
    if given:
        raise ValueError(f"{who}: {', '.join(sorted(given))} cannot be given with {what}: {why}")

"""The per-frame tags of one DICOM file: position, orientation, pixel spacing and rescale.

Every number is read through :func:`_numbers`, so a damaged tag raises a ValueError naming the
file (and frame), the tag and its value instead of surfacing later as a geometry error.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from .dicom_geometry import Frame


def frames_of(ds, path: Path) -> list[Frame]:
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
        where = f"{path}" + (f" (frame {k + 1})" if n_frames > 1 else "")
        frames.append(
            Frame(
                path=path,
                frame=k,
                position=None if ipp is None else _numbers(where, "ImagePositionPatient", ipp, 3),
                orientation=_orientation(where, iop),
                pixel_spacing=tuple(_numbers(where, "PixelSpacing", ps, 2, positive=True)),
                slope=1.0 if slope is None else _slope(where, slope),
                intercept=0.0 if intercept is None else float(_numbers(where, "RescaleIntercept", [intercept], 1)[0]),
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


def _numbers(where: str, tag: str, value, n: int, *, positive: bool = False) -> np.ndarray:
    """A tag's ``n`` numbers as float64, or a ValueError naming the file, the tag and its value."""
    try:
        values = np.array([float(v) for v in (value if not isinstance(value, (str, bytes)) else [value])])
    except (TypeError, ValueError):
        values = None
    bad = values is None or values.shape != (n,) or not np.all(np.isfinite(values))
    if bad or (positive and np.any(values <= 0)):
        need = f"{n} finite number{'s' if n > 1 else ''}" + (" > 0" if positive else "")
        raise ValueError(
            f"{where}: {tag} is {_shown(value)}, not {need}; the tag is damaged. Fix it, or remove this file "
            "from the series"
        )
    return values


def _slope(where: str, value) -> float:
    slope = float(_numbers(where, "RescaleSlope", [value], 1)[0])
    if slope == 0:
        raise ValueError(f"{where}: RescaleSlope (0028,1053) is 0, which maps every pixel to RescaleIntercept (a "
                         "constant slice); the tag is damaged. Fix it, or remove this file from the series")
    return slope


def _orientation(where: str, iop) -> np.ndarray:
    values = _numbers(where, "ImageOrientationPatient", iop, 6)
    if min(np.linalg.norm(values[:3]), np.linalg.norm(values[3:])) < 1e-6:
        raise ValueError(f"{where}: ImageOrientationPatient {values.tolist()} has a zero row or column "
                         "direction; the tag is damaged. Fix it, or remove this file from the series")
    return values


def _shown(value) -> str:
    try:
        return repr([str(v) for v in value]) if not isinstance(value, (str, bytes)) else repr(value)
    except TypeError:
        return repr(value)


def _positive(value) -> float | None:
    try:
        v = float(value) if value is not None else None
    except (TypeError, ValueError):
        return None  # optional tags: a damaged one is as good as absent
    return v if v is not None and math.isfinite(v) and v > 0 else None


def _synthesize_positions(path: Path, frames: list[Frame]) -> None:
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

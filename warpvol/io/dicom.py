"""DICOM reader: folders of slices, file lists, single slices and multi-frame (enhanced) files.

Read with pydicom; compressed transfer syntaxes need the decoder plugins of
``pip install "warpvol[dicom-codecs]"``. World coordinates are DICOM patient coordinates (LPS).
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from warpvol.volume import Volume

from ._common import frozen
from .dicom_geometry import Frame, resample_stack, stack_geometry

_PROGRESS_MIN_FILES = 50

_CODECS_HINT = 'pip install "warpvol[dicom-codecs]" (pylibjpeg, pylibjpeg-libjpeg, pylibjpeg-openjpeg)'
_DICOMDIR_UID = "1.2.840.10008.1.3.10"


@dataclass
class _DicomFile:
    path: Path
    header: object  # pydicom Dataset read without pixel data
    frames: list[Frame]


def is_dicom(path: Path) -> bool:
    with open(path, "rb") as fh:
        preamble = fh.read(132)
    return len(preamble) == 132 and preamble[128:] == b"DICM"


def load_dicom(files, *, source, strict, series, resample, progress) -> Volume:
    headers = _read_headers(files, strict=strict, progress=progress)
    if not headers:
        raise ValueError(f"no DICOM image files in {source} (subfolders are not searched)")
    chosen = _select_series(headers, series)
    frames = [f for h in chosen for f in h.frames]
    geom = stack_geometry(frames, resample=resample)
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
        data, origin, spacing = resample_stack(stack, geom, dz=geom.resample_dz)
        meta["resampled"] = True
        meta["tilt_deg"] = geom.tilt_deg
    else:
        data, origin, spacing = stack, geom.origin, geom.spacing
    modality = meta["Modality"] or None
    return Volume(frozen(data), spacing=spacing, origin=origin, direction=geom.direction, modality=modality,
                  metadata=meta)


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


def _progress(items, progress: bool, desc: str):
    if not progress or len(items) <= _PROGRESS_MIN_FILES:
        return items
    from tqdm.auto import tqdm  # noqa: PLC0415

    return tqdm(items, desc=desc, unit="file", file=sys.stderr, leave=False)


def _transfer_syntax(ds):
    from pydicom.uid import UID  # noqa: PLC0415

    meta = ds.get("file_meta")
    uid = getattr(meta, "TransferSyntaxUID", None) if meta is not None else None
    return UID(uid) if uid else UID("1.2.840.10008.1.2")  # no meta: implicit VR little endian


def _frames_of(ds, path: Path) -> list[Frame]:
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
            Frame(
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


def _read_pixels(files: list[_DicomFile], frames: list[Frame], *, progress) -> np.ndarray:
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


def _rescale(raw: np.ndarray, frames: list[Frame]) -> np.ndarray:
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



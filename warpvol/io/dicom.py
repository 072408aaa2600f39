"""DICOM reader: folders of slices, file lists, single slices and multi-frame (enhanced) files.

Read with pydicom; compressed transfer syntaxes need the decoder plugins of
``pip install "warpvol[dicom-codecs]"``. World coordinates are DICOM patient coordinates (LPS).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from warpvol.volume import Volume

from ._common import frozen
from .dicom_frames import frames_of
from .dicom_geometry import Frame, resample_stack, stack_geometry

_PROGRESS_MIN_FILES = 50

_CODECS_HINT = 'pip install "warpvol[dicom-codecs]" (pylibjpeg, pylibjpeg-libjpeg, pylibjpeg-openjpeg)'
_DICOMDIR_UID = "1.2.840.10008.1.3.10"
_DICOM_SUFFIXES = (".dcm", ".dicom", ".dic", ".ima")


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
    _check_pixel_types(chosen)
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
    """Read every file's header (no pixel data); skip non-DICOM files unless ``strict``.

    In a folder, a file is skipped as "not DICOM" only when it looks like another kind of file:
    an empty file, one cut inside the 128-byte preamble, or one named ``*.dcm`` that is not DICOM
    is a damaged slice, and is reported (before any geometry check blames the gap it leaves).
    """
    import pydicom  # noqa: PLC0415
    from pydicom.errors import InvalidDicomError  # noqa: PLC0415

    out = []
    for path in _progress(files, progress, "Reading DICOM headers"):
        try:
            ds = pydicom.dcmread(path, stop_before_pixels=True, force=False)
            ds.walk(lambda *_: None)  # pydicom decodes values lazily: surface damaged ones here, by file
        except InvalidDicomError:
            if strict:
                raise ValueError(f"{path} is not a DICOM file") from None
            reason = _damage(path)
            if reason:
                raise ValueError(
                    f"{path} {reason}: a damaged DICOM slice. Replace it with an intact copy, or remove it "
                    "(the gap it leaves may then need resample=True)"
                ) from None
            continue
        except Exception as exc:  # pydicom raises EOFError, OSError, struct.error, ... on damaged files
            raise ValueError(f"cannot read DICOM file {path} (truncated or damaged?): {exc}") from exc
        if "Rows" not in ds or "Columns" not in ds:
            if not strict and _is_non_image_object(ds):
                continue
            raise ValueError(
                f"{path} is a DICOM file without Rows/Columns: it is truncated or damaged, or not an image"
            )
        try:
            if int(ds.get("SamplesPerPixel", 1)) != 1:
                raise ValueError(f"{path} is a colour image (SamplesPerPixel={ds.SamplesPerPixel}); need grayscale")
            frames = frames_of(ds, path)
            _transfer_syntax(ds).is_compressed  # noqa: B018  (raises for a UID that is no transfer syntax)
        except ValueError as exc:
            if str(path) in str(exc):
                raise
            raise ValueError(f"cannot read the header of DICOM file {path} (damaged?): {exc}") from exc
        except Exception as exc:  # a damaged tag value that pydicom could not convert
            raise ValueError(f"cannot read the header of DICOM file {path} (damaged?): {exc}") from exc
        out.append(_DicomFile(path, ds, frames))
    return out


def _check_pixel_types(files: list[_DicomFile]) -> None:
    """All files of a series store pixels alike (bits allocated and stored, signedness).

    A slice that differs is far more often a damaged header than a real mix; merging it would
    change its values (a signed slice read as unsigned) or the series' dtype without a word.
    """
    tags = ("BitsAllocated", "BitsStored", "PixelRepresentation")

    def kind(f):
        return tuple(f.header.get(t) for t in tags)

    ref = kind(files[0])
    for f in files[1:]:
        if kind(f) != ref:
            shown = ", ".join(f"{t} {a} vs {b}" for t, a, b in zip(tags, ref, kind(f), strict=True) if a != b)
            raise ValueError(
                f"{f.path} stores pixels differently from {files[0].path} ({shown}); one of them has a damaged "
                "header. Fix the tag, or load the slices separately"
            )


def _damage(path: Path) -> str | None:
    """Why a file that pydicom does not recognise is a damaged slice rather than another file; None if not."""
    size = path.stat().st_size
    if size == 0:
        return "is empty (0 bytes)"
    with open(path, "rb") as fh:
        head = fh.read(132)
    if head[128:132] == b"DICM":
        return "has the 'DICM' marker but its header cannot be parsed (truncated or damaged)"
    if not head.strip(b"\0"):
        if size < 132:
            return f"holds only {size} zero bytes (cut inside the 128-byte DICOM preamble)"
        return "has a zero preamble but no 'DICM' marker at byte 128"
    if path.suffix.lower() in _DICOM_SUFFIXES:
        return f"is named {path.suffix} but has no DICOM header ('DICM' at byte 128)"
    return None


def _is_non_image_object(ds) -> bool:
    """True for well-formed DICOM files that hold no image (DICOMDIR, reports, presentation states)."""
    sop_class = ds.get("SOPClassUID") or getattr(ds.get("file_meta"), "MediaStorageSOPClassUID", None)
    if not isinstance(sop_class, str) or not hasattr(sop_class, "name") or sop_class.name == str(sop_class):
        return False  # absent, or not a known SOP class (a cut-off UID): better an error than a lost slice
    return sop_class == _DICOMDIR_UID or "Image" not in sop_class.name


def _progress(items, progress, desc: str):
    if callable(progress):
        return _report_progress(items, progress, desc)
    if not progress or len(items) <= _PROGRESS_MIN_FILES:
        return items
    from tqdm.auto import tqdm  # noqa: PLC0415

    return tqdm(items, desc=desc, unit="file", file=sys.stderr, leave=False)


def _report_progress(items, callback, desc: str):
    """Call ``callback(done, total, stage)`` around each item (the viewer's progress bar)."""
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
            f"({sum(len(h.frames) for h in groups[uid])} slices, e.g. {groups[uid][0].path.name})"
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
        pixels = _decode(f, rows, cols)
        if raw is None:
            raw = np.empty((len(frames), rows, cols), dtype=pixels.dtype)
        elif pixels.dtype != raw.dtype:
            raw = raw.astype(np.result_type(raw.dtype, pixels.dtype))
        for fr in f.frames:
            raw[index[(fr.path, fr.frame)]] = pixels[fr.frame]
    return _rescale(raw, frames)


def _decode(f: _DicomFile, rows: int, cols: int) -> np.ndarray:
    """One file's frames as (frames, rows, cols); any failure is a ValueError naming the file."""
    import pydicom  # noqa: PLC0415

    try:
        ds = pydicom.dcmread(f.path)
    except Exception as exc:  # pydicom raises many types on damaged files
        raise ValueError(f"cannot read DICOM file {f.path} (truncated or damaged?): {exc}") from exc
    if not any(tag in ds for tag in ("PixelData", "FloatPixelData", "DoubleFloatPixelData")):
        raise ValueError(f"{f.path} has no PixelData element (truncated, or not an image)")
    ts = _transfer_syntax(ds)
    try:
        if not ts.is_compressed:
            _check_pixel_bytes(ds, f.path)
    except ValueError:
        raise
    except Exception as exc:  # e.g. a flipped VR byte: pydicom decodes the element lazily, here
        raise ValueError(f"cannot read the pixel data element of {f.path} (damaged?): {exc}") from exc
    try:
        return ds.pixel_array.reshape(len(f.frames), rows, cols)
    except Exception as exc:  # damaged data and missing plugins surface as assorted exception types
        message = str(exc).lower()
        if ts.is_compressed and any(w in message for w in ("plugin", "handler", "dependenc", "not installed")):
            raise _codec_error(ts, f.path) from exc
        raise ValueError(f"cannot decode the pixel data of {f.path} (truncated or damaged?): {exc}") from exc


def _check_pixel_bytes(ds, path: Path) -> None:
    """Uncompressed PixelData holds Rows × Columns × frames × BitsAllocated/8 bytes (+1 pad byte)."""
    if "PixelData" not in ds:
        return  # float pixel data is checked by pydicom
    if "BitsAllocated" not in ds:
        raise ValueError(f"{path} has PixelData but no BitsAllocated tag: the header is damaged; "
                         "replace the file with an intact copy")
    if int(ds.BitsAllocated) % 8:
        return  # 1-bit data packs across frames
    rows, cols = int(ds.Rows), int(ds.Columns)
    n_frames = int(ds.get("NumberOfFrames", 1) or 1)
    bits = int(ds.BitsAllocated)
    need = rows * cols * n_frames * bits // 8
    have = len(ds.PixelData)
    if have in (need, need + 1):
        return
    if have < need and have % (cols * bits // 8 or 1) != 0:
        what = "the pixel data is truncated (or Rows/Columns is wrong)"
    else:
        what = "the Rows/Columns tag (or NumberOfFrames/BitsAllocated) does not match the pixel data"
    raise ValueError(
        f"{path}: Rows {rows} × Columns {cols} × {n_frames} frame(s) × {bits // 8} byte(s) needs {need} bytes of "
        f"PixelData, but it holds {have}: {what}. Fix the tag, or replace the file with an intact copy"
    )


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



"""DICOM stack geometry: sort slices along their normal, check the grid, resample irregular stacks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._common import GeometryError

# Geometry tolerances for DICOM stacks.
_DUPLICATE_MM = 1e-3  # slices closer than this along the normal are the same position
_GAP_ABS_MM = 0.01  # gaps may deviate from the median gap by max(this, _GAP_REL * median)
_GAP_REL = 0.01
_TILT_DEG = 0.1  # larger in-plane drift of the slice positions is a gantry tilt (shear)
_ORTHO_TOL = 1e-3  # |row · column| of ImageOrientationPatient above this is not orthogonal
_ORIENT_TOL = 1e-3  # direction cosines of all slices must agree within this


@dataclass
class Frame:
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
class _StackGeometry:
    frames: list[Frame]  # sorted along the slice normal
    heights: np.ndarray  # (n,) position of each slice along the normal, mm
    origin: np.ndarray
    spacing: tuple[float, float, float]  # (x, y, z) mm
    direction: np.ndarray  # columns: row cosine, column cosine, normal
    needs_resampling: bool = False
    resample_dz: float = 0.0
    tilt_deg: float = 0.0


def stack_geometry(frames: list[Frame], *, resample) -> _StackGeometry:
    """Sort slices along their normal and check they form a regular grid."""
    _check_slices_agree(frames)
    ref = frames[0]
    direction = _direction(ref)
    normal = direction[:, 2]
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
        raise _irregular_error(frames, gaps, tilt_deg if sheared else None, uneven)
    dz = float(gaps.min()) if resample is True else _resample_spacing(resample)
    geom.needs_resampling, geom.resample_dz = True, dz
    return geom


def _resample_spacing(resample) -> float:
    try:
        dz = float(resample)
    except (TypeError, ValueError):
        dz = math.nan
    if not (math.isfinite(dz) and dz > 0):
        raise ValueError(f"resample must be True or a finite z spacing > 0 in mm, got {resample!r}")
    return dz


def _check_slices_agree(frames: list[Frame]) -> None:
    """Every slice has the first one's size, orientation and pixel spacing, and a position."""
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


def _direction(ref: Frame) -> np.ndarray:
    """Orthonormal 3×3 matrix with columns row cosine, column cosine, slice normal."""
    row, col = ref.orientation[:3], ref.orientation[3:]
    row, col = row / np.linalg.norm(row), col / np.linalg.norm(col)
    if abs(row @ col) > _ORTHO_TOL:
        raise GeometryError(
            f"ImageOrientationPatient {ref.orientation.tolist()} of {ref.name} is not orthogonal "
            f"(row · column = {row @ col:.4f}); warpvol cannot load it, not even with resample=True"
        )
    col = col - (row @ col) * row  # remove rounding error so the direction is orthonormal
    col /= np.linalg.norm(col)
    return np.column_stack([row, col, np.cross(row, col)])


def _irregular_error(frames: list[Frame], gaps: np.ndarray, tilt_deg: float | None, uneven: bool) -> GeometryError:
    problems = []
    if tilt_deg is not None:
        problems.append(f"gantry tilt of {tilt_deg:.2f}° (slice positions drift in-plane, shearing the stack)")
    if uneven:
        median = float(np.median(gaps))
        worst = int(np.argmax(np.abs(gaps - median)))  # name the slices, so a misplaced one can be found
        problems.append(
            f"uneven gaps between slices: {gaps.min():.3f} to {gaps.max():.3f} mm (median {median:.3f} mm; "
            f"{gaps[worst]:.3f} mm between {_short(frames[worst])} and {_short(frames[worst + 1])})"
        )
    else:
        problems.append(f"gaps {gaps.min():.3f} to {gaps.max():.3f} mm")
    return GeometryError(
        f"the {len(frames)} slices of {_stack_source(frames)} are not on a regular grid: {'; '.join(problems)}. "
        f"Pass resample=True to resample them onto a regular grid along the slice normal "
        f"(z spacing = smallest gap, {gaps.min():.3f} mm) or resample=<z spacing in mm>"
    )


def _short(frame: Frame) -> str:
    """A frame's file name (and frame number), without the folder the message already names."""
    return frame.name.replace(str(frame.path), frame.path.name)


def _stack_source(frames: list[Frame]) -> Path:
    """The file (multi-frame) or folder the slices come from, for messages."""
    paths = {f.path for f in frames}
    return frames[0].path if len(paths) == 1 else frames[0].path.parent


# -- resampling of irregular stacks -----------------------------------------------------------
def resample_stack(stack: np.ndarray, geom: _StackGeometry, *, dz: float):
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
        geom: Sorted geometry from :func:`stack_geometry`.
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

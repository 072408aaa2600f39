"""Slice images: axial, coronal, sagittal and oblique planes through a volume (issue #23 item 5).

:func:`slice` samples a plane of the volume (trilinear, float64 NumPy, on the host) and maps the
values through a window (grey levels) or a transfer function, so a slice and a 3-D render of the
same settings look alike. :func:`slice_plane` is the geometry alone (:class:`SlicePlane`).

Orientation follows radiological convention in warpvol's world, DICOM patient space (LPS: +x to
the patient's left, +y to the back, +z to the head; every loader converts to it), whatever the
order the voxels are stored in (``Volume.direction``):

========== ======================== ======================== ===========================
axis        plane normal             image left → right       image top → bottom
========== ======================== ======================== ===========================
axial       +z (feet → head)         patient right → left     anterior → posterior
coronal     +y (front → back)        patient right → left     head → feet
sagittal    +x (right → left)        anterior → posterior     head → feet
========== ======================== ======================== ===========================

So an axial slice is seen from the feet and a coronal one from the front (the patient's right on
the image's left, as on a radiology workstation), a sagittal one from the patient's left (the
face on the left). An oblique plane ``(point, normal)`` takes the in-plane directions of the
named view whose normal is closest to its own, made perpendicular to the normal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..transfer import TransferFunction
from ..volume import Volume

__all__ = ["SLICE_AXES", "SlicePlane", "slice", "slice_plane"]

#: Named views: (normal, image right, image down) as LPS world vectors.
SLICE_AXES = {
    "axial": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "coronal": ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
    "sagittal": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),
}
#: Pixels one slice may have (a 8192 × 8192 image).
MAX_SLICE_PIXELS = 1 << 26


@dataclass(frozen=True)
class SlicePlane:
    """Where a slice image lies in the world.

    Pixel ``(row, col)`` is centred at ``origin + col * spacing[0] * right + row * spacing[1] * down``.

    Attributes:
        origin: World position (mm) of the centre of pixel (0, 0).
        right, down: Unit world vectors along the image's columns and rows.
        normal: Unit world normal of the plane, on the named view's side (+z for axial; ±(right × down)).
        spacing: (column, row) pixel spacing, mm.
        shape: (rows, cols) of the image.
    """

    origin: tuple
    right: tuple
    down: tuple
    normal: tuple
    spacing: tuple
    shape: tuple

    def points(self) -> np.ndarray:
        """World position (mm) of every pixel centre, (rows, cols, 3) float64."""
        rows, cols = self.shape
        c = np.arange(cols) * self.spacing[0]
        r = np.arange(rows) * self.spacing[1]
        return (np.asarray(self.origin) + c[None, :, None] * np.asarray(self.right)
                + r[:, None, None] * np.asarray(self.down))


def _unit(name, v) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        a = np.zeros(0)
    n = float(np.linalg.norm(a)) if a.shape == (3,) and np.all(np.isfinite(a)) else 0.0
    if not n > 0:
        raise ValueError(f"{name} must be a finite non-zero (x, y, z) vector, got {v!r}")
    return a / n


def _frame(axis):
    """(normal, right, down, named) for a view name or an oblique ``(point, normal)``."""
    if isinstance(axis, str):
        if axis not in SLICE_AXES:
            raise ValueError(f"unknown slice axis {axis!r}; valid values are {', '.join(SLICE_AXES)} or a "
                             "(point, normal) pair for an oblique plane")
        return (*(np.asarray(v) for v in SLICE_AXES[axis]), axis)
    try:
        point, normal = axis
    except (TypeError, ValueError):
        raise ValueError(f"slice axis must be one of {', '.join(SLICE_AXES)} or a (point, normal) pair in world "
                         f"mm, got {axis!r}") from None
    n = _unit("the oblique plane's normal", normal)
    name = max(SLICE_AXES, key=lambda k: abs(float(np.dot(SLICE_AXES[k][0], n))))
    ref_n, ref_r, ref_d = (np.asarray(v) for v in SLICE_AXES[name])
    if np.dot(ref_n, n) < 0:
        n = -n  # seen from the same side as the named view
    right = ref_r - np.dot(ref_r, n) * n
    right /= np.linalg.norm(right)
    down = np.cross(n, right)
    if np.dot(down, ref_d) < 0:
        down = -down
    return n, right, down, None


def slice_plane(volume: Volume, axis="axial", *, index: int | None = None, position: float | None = None,
                spacing=None) -> SlicePlane:
    """The plane (and pixel grid) of :func:`slice`; see there for the arguments."""
    if not isinstance(volume, Volume):
        raise TypeError(f"slice needs a warpvol.Volume, got {type(volume).__name__}; warpvol.as_volume makes one")
    normal, right, down, name = _frame(axis)
    i2w = volume.index_to_world
    dims = np.asarray(volume.dims)
    if name is None:
        if index is not None or position is not None:
            raise ValueError("an oblique slice is placed by its (point, normal); give no index= or position=")
        try:
            point = np.asarray(axis[0], dtype=np.float64).reshape(3)
        except (TypeError, ValueError):
            raise ValueError(f"the oblique plane's point must be (x, y, z) mm, got {axis[0]!r}") from None
        if not np.all(np.isfinite(point)):
            raise ValueError(f"the oblique plane's point must be finite, got {axis[0]!r}")
    else:
        point = np.asarray(volume.center, dtype=np.float64)
        if index is not None and position is not None:
            raise ValueError("give index= (a voxel layer) or position= (mm), not both")
        if index is not None:
            # The index axis that runs most nearly along the view's normal: layer `index` of it.
            a = int(np.argmax(np.abs(volume.direction.T @ normal)))
            if isinstance(index, (bool, np.bool_)) or not isinstance(index, (int, np.integer)) \
                    or not 0 <= index < dims[a]:
                raise ValueError(f"index must be an integer in 0..{dims[a] - 1} (the {'xyz'[a]} index axis is the "
                                 f"one along the {name} normal), got {index!r}")
            centre = (dims - 1) / 2.0
            centre[a] = index
            point = (i2w @ np.append(centre, 1.0))[:3]
        elif position is not None:
            try:
                pos = float(position)
            except (TypeError, ValueError):
                pos = math.nan
            if not math.isfinite(pos):
                raise ValueError(f"position must be a finite world coordinate in mm, got {position!r}")
            point = point + (pos - float(np.dot(point, normal))) * normal
    if spacing is None:
        # Each image axis takes the spacing of the index axis most nearly along it: an axis-aligned
        # volume's slice then samples voxel centres.
        cols = volume.direction.T
        spacing = tuple(float(volume.spacing[int(np.argmax(np.abs(cols @ v)))]) for v in (right, down))
    else:
        sp = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (2,)) if np.ndim(spacing) <= 1 else None
        if sp is None or not np.all(np.isfinite(sp)) or not np.all(sp > 0):
            raise ValueError(f"spacing must be a pixel size > 0 mm, or (column, row) sizes, got {spacing!r}")
        spacing = (float(sp[0]), float(sp[1]))
    # The image covers the projection of the volume's box onto the plane.
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64) * (dims - 1)
    world = corners @ i2w[:3, :3].T + i2w[:3, 3]
    u, v = (world - point) @ right, (world - point) @ down
    # Pixels start at the box's lowest projected corner, so an axis-aligned slice hits voxel centres.
    shape = tuple(int(math.floor((w.max() - w.min()) / sp + 1e-9)) + 1 for w, sp in ((v, spacing[1]), (u, spacing[0])))
    if shape[0] * shape[1] > MAX_SLICE_PIXELS:
        raise ValueError(f"a {shape[1]}x{shape[0]} slice is over the {MAX_SLICE_PIXELS} pixels allowed; give a "
                         "larger spacing= (mm per pixel)")
    origin = point + u.min() * right + v.min() * down
    return SlicePlane(tuple(origin), tuple(right), tuple(down), tuple(normal), spacing, shape)


def _trilinear(data: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Trilinear values of ``data`` (z, y, x) at index points ``p`` (N, 3) = (x, y, z) inside the grid."""
    nz, ny, nx = data.shape
    lo, frac = [], []
    for a, n in enumerate((nx, ny, nz)):
        x = np.clip(p[:, a], 0.0, n - 1.0)
        i0 = np.minimum(np.floor(x).astype(np.intp), max(n - 2, 0))
        lo.append(i0)
        frac.append(x - i0)
    out = np.zeros(len(p))
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                w = ((frac[0] if dx else 1 - frac[0]) * (frac[1] if dy else 1 - frac[1])
                     * (frac[2] if dz else 1 - frac[2]))
                z = np.minimum(lo[2] + dz, nz - 1)
                y = np.minimum(lo[1] + dy, ny - 1)
                x = np.minimum(lo[0] + dx, nx - 1)
                out += w * data[z, y, x].astype(np.float64)
    return out


def slice(volume, axis="axial", *, index: int | None = None, position: float | None = None, tf=None,
          window=None, values: bool = False, opacity: bool = False, spacing=None) -> np.ndarray:
    """A slice image of ``volume``.

    Args:
        volume: A :class:`Volume` (or what :func:`~warpvol.as_volume` takes).
        axis: ``"axial"``, ``"coronal"``, ``"sagittal"`` (see the module docstring for what the
            image's rows and columns are), or ``(point, normal)`` in world mm for an oblique plane.
        index: For a named axis, the voxel layer of the index axis that runs along the view's
            normal (for an axis-aligned volume: ``data[index]`` for axial).
        position: For a named axis, the plane's world coordinate in mm along the normal (z for
            axial, y for coronal, x for sagittal). Neither: through the volume's centre.
        tf: A :class:`TransferFunction` or preset name: colours (and with ``opacity`` its
            opacities) as in the 3-D render.
        window: ``(lo, hi)`` data range mapped to black…white (window/level W, L is
            ``(L - W / 2, L + W / 2)``); the value range when neither ``tf`` nor ``window`` is given.
        values: Return the sampled data values instead, (H, W) float64, NaN outside the volume.
        opacity: With ``tf``: premultiply by the transfer function's opacity (else opaque).
        spacing: Pixel size in mm (one number, or (column, row)); by default the voxel spacing
            along the image's directions.

    Returns:
        (H, W, 4) float32 premultiplied RGBA (alpha 0 outside the volume), or the values.
        Sampling is trilinear in float64 between voxel centres; points beyond the outermost voxel
        centres are outside.
    """
    from ..inputs import as_volume  # noqa: PLC0415

    volume = as_volume(volume, "slice")
    if tf is not None and window is not None:
        raise ValueError("give tf= or window=, not both")
    plane = slice_plane(volume, axis, index=index, position=position, spacing=spacing)
    pts = plane.points().reshape(-1, 3)
    w2i = volume.world_to_index
    idx = pts @ w2i[:3, :3].T + w2i[:3, 3]
    dims = np.asarray(volume.dims, dtype=np.float64)
    tol = 1e-9 * np.maximum(dims, 1.0)
    inside = np.all((idx >= -tol) & (idx <= dims - 1 + tol), axis=1)
    vals = np.full(len(pts), np.nan)
    vals[inside] = _trilinear(volume.data, idx[inside])
    vals = vals.reshape(plane.shape)
    if values:
        return vals
    inside = inside.reshape(plane.shape)
    out = np.zeros(plane.shape + (4,), dtype=np.float32)
    v = np.where(inside, vals, 0.0)
    if tf is not None:
        if isinstance(tf, str):
            tf = TransferFunction.preset(tf, value_range=volume.value_range)
        if not isinstance(tf, TransferFunction):
            raise TypeError(f"tf must be a TransferFunction or a preset name, got {type(tf).__name__}")
        rgba = tf.evaluate(v)
        a = np.where(inside, np.clip(rgba[..., 3], 0.0, 1.0) if opacity else 1.0, 0.0)
        out[..., :3] = rgba[..., :3] * a[..., None]
        out[..., 3] = a
        return out
    if opacity:
        raise ValueError("opacity=True needs a tf= (a window has no opacities)")
    lo, hi = volume.value_range if window is None else window
    try:
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        lo = hi = math.nan
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"window must be (lo, hi) data values with lo <= hi, got {window!r}")
    g = np.clip((v - lo) / (hi - lo), 0.0, 1.0) if hi > lo else (v >= hi).astype(np.float64)
    out[..., :3] = (g * inside)[..., None]
    out[..., 3] = inside
    return out

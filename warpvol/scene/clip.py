"""Clip planes and a crop box: which part of the volume a frame shows (host side).

Both are given in world coordinates (mm, the volume's patient space: LPS for medical data) and
cut the ray's parameter interval before the march (:mod:`warpvol.march.clip`), so a clipped-away
region costs no samples and empty-space skipping works as before.

* :class:`ClipPlane` ``(point, normal)``: keeps the half-space the normal points into, the
  points ``x`` with ``dot(x - point, normal) >= 0`` (VTK's mapper clipping planes keep the same
  side). Up to :data:`MAX_CLIP_PLANES`; the kept region is the intersection of all of them.
* :class:`CropBox`: keeps what lies inside a box, axis-aligned (``CropBox.from_bounds`` with
  VTK's ``(xmin, xmax, ymin, ymax, zmin, zmax)``) or oriented (a centre, three orthonormal axes
  and half sizes along them).

``RenderSettings(clip_planes=..., crop_box=...)`` takes these objects or their plain forms (a
``(point, normal)`` pair per plane; six bounds for the box) and checks them here. Only *how many*
planes and *whether* there is a box choose the kernel; the values travel in the ray parameters,
so moving a plane or the box compiles nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MAX_CLIP_PLANES", "ClipPlane", "CropBox", "clip_planes_from", "crop_box_from"]

#: Planes one frame may hold (as VTK's mappers allow).
MAX_CLIP_PLANES = 6


def _vec3(name: str, value) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, z) in mm, got {value!r}")
    return tuple(float(x) for x in arr)


def _unit(name: str, v, given) -> tuple[float, float, float]:
    """``v`` scaled to length 1. Divided by its largest component first, so neither 1e300 (whose
    square overflows to inf, and v / inf is 0) nor 1e-300 (whose square underflows to 0) is lost."""
    big = max(abs(x) for x in v)
    if not big > 0:
        raise ValueError(f"{name} must be a non-zero vector, got {given!r}")
    w = [x / big for x in v]
    length = math.sqrt(sum(x * x for x in w))  # in 1 .. sqrt(3)
    return tuple(x / length for x in w)


@dataclass(frozen=True)
class ClipPlane:
    """A plane that keeps the half-space its normal points into.

    Attributes:
        point: A point on the plane, world mm (x, y, z).
        normal: Unit world vector pointing into the kept half-space (normalised on creation).
    """

    point: tuple
    normal: tuple

    def __post_init__(self):
        object.__setattr__(self, "point", _vec3("clip plane point", self.point))
        n = _vec3("clip plane normal", self.normal)
        object.__setattr__(self, "normal", _unit("clip plane normal", n, self.normal))

    def keeps(self, points) -> np.ndarray:
        """Which world points (..., 3) the plane keeps (bool)."""
        return (np.asarray(points, dtype=np.float64) - self.point) @ np.asarray(self.normal) >= 0.0


@dataclass(frozen=True)
class CropBox:
    """A box that keeps what lies inside it.

    Attributes:
        center: World position of the box centre, mm.
        half_size: Half the box's edge along each of its axes, mm (each > 0).
        axes: Three orthonormal world vectors, the box's own x, y, z axes (rows); the world axes
            when omitted (an axis-aligned box).
    """

    center: tuple
    half_size: tuple
    axes: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    def __post_init__(self):
        object.__setattr__(self, "center", _vec3("crop box center", self.center))
        h = _vec3("crop box half_size", self.half_size)
        if not all(x > 0 for x in h):
            raise ValueError(f"crop box half_size must be > 0 mm on every axis, got {self.half_size!r}")
        object.__setattr__(self, "half_size", h)
        try:
            a = np.asarray(self.axes, dtype=np.float64)
        except (TypeError, ValueError):
            a = np.zeros(0)
        if a.shape != (3, 3) or not np.all(np.isfinite(a)):
            raise ValueError(f"crop box axes must be three (x, y, z) vectors (a 3x3 array), got {self.axes!r}")
        a = np.array([_unit("crop box axes", row, self.axes) for row in a.tolist()])
        if np.max(np.abs(a @ a.T - np.eye(3))) > 1e-6:
            raise ValueError(f"crop box axes must be orthogonal (an oriented box), got {self.axes!r}; "
                             "for a sheared region use clip planes")
        object.__setattr__(self, "axes", tuple(tuple(float(x) for x in row) for row in a))

    @classmethod
    def from_bounds(cls, bounds) -> CropBox:
        """The axis-aligned box of world bounds ``(xmin, xmax, ymin, ymax, zmin, zmax)`` mm (VTK's order)."""
        try:
            b = np.asarray(bounds, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            b = np.zeros(0)
        if b.shape != (6,) or not np.all(np.isfinite(b)):
            raise ValueError(f"crop box bounds must be 6 finite numbers (xmin, xmax, ymin, ymax, zmin, zmax) mm, "
                             f"got {bounds!r}")
        lo, hi = b[0::2], b[1::2]
        if not np.all(lo < hi):
            raise ValueError(f"crop box bounds must have min < max on every axis, got {tuple(b.tolist())}")
        return cls(tuple((lo + hi) / 2), tuple((hi - lo) / 2))

    @property
    def axis_aligned(self) -> bool:
        return np.allclose(self.axes, np.eye(3), atol=0.0)

    @property
    def bounds(self) -> tuple:
        """``(xmin, xmax, ymin, ymax, zmin, zmax)`` of the box's world-axis bounding box, mm."""
        ext = np.abs(np.asarray(self.axes)).T @ np.asarray(self.half_size)
        c = np.asarray(self.center)
        return tuple(float(v) for pair in zip(c - ext, c + ext) for v in pair)

    def contains(self, points) -> np.ndarray:
        """Which world points (..., 3) lie inside the box (bool)."""
        local = (np.asarray(points, dtype=np.float64) - self.center) @ np.asarray(self.axes).T
        return np.all(np.abs(local) <= np.asarray(self.half_size), axis=-1)

    def planes(self) -> tuple[ClipPlane, ...]:
        """The box as six inward-facing :class:`ClipPlane`\\ s (the same region)."""
        c, out = np.asarray(self.center), []
        for axis, h in zip(np.asarray(self.axes), self.half_size):
            out += [ClipPlane(tuple(c - h * axis), tuple(axis)), ClipPlane(tuple(c + h * axis), tuple(-axis))]
        return tuple(out)


def clip_planes_from(value) -> tuple[ClipPlane, ...]:
    """The ``clip_planes`` setting as a tuple of :class:`ClipPlane` (checked)."""
    if value is None:
        return ()
    if isinstance(value, ClipPlane):
        value = (value,)
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"clip_planes must be a list of ClipPlane or (point, normal) pairs, got {value!r}") from None
    if len(items) == 2 and not isinstance(items[0], ClipPlane) and np.shape(items[0]) == (3,) \
            and np.shape(items[1]) == (3,):
        raise ValueError("clip_planes takes a list of planes; for one plane write clip_planes=[(point, normal)]")
    if len(items) > MAX_CLIP_PLANES:
        raise ValueError(f"clip_planes holds {len(items)} planes, over the {MAX_CLIP_PLANES} a frame takes; "
                         "use a crop_box for six box faces plus up to six planes")
    planes = []
    for i, item in enumerate(items):
        if isinstance(item, ClipPlane):
            planes.append(item)
            continue
        try:
            point, normal = item
        except (TypeError, ValueError):
            raise ValueError(f"clip_planes[{i}] must be a ClipPlane or a (point, normal) pair, got {item!r}") from None
        planes.append(ClipPlane(point, normal))
    return tuple(planes)


def crop_box_from(value) -> CropBox | None:
    """The ``crop_box`` setting as a :class:`CropBox` (checked), or None."""
    if value is None or isinstance(value, CropBox):
        return value
    if isinstance(value, (str, bytes, bool)):
        raise ValueError(f"crop_box must be a CropBox or 6 bounds (xmin, xmax, ymin, ymax, zmin, zmax) mm, "
                         f"got {value!r}")
    return CropBox.from_bounds(value)

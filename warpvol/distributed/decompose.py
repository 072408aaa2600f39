"""Sort-last decomposition: a k-d split of the level-0 brick grid into P convex slabs.

Plain NumPy, no Dask: the driver decides the slabs, the workers only get their :class:`Slab`.

The split is balanced on *occupied* bricks (those where the transfer function has any opacity
between the brick's min and max): rendering time follows the samples that can add colour, and
an empty brick's samples cost little. Each split cuts the region along the axis and brick plane
that best balances the occupied bricks of its two sides, in proportion to the number of slabs
each side gets (so P need not be a power of two).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

from ..march.slab import OPEN_FACE

__all__ = ["KdSplit", "Slab", "apron_for", "kd_decompose", "occupied_bricks", "visibility_order"]


@dataclass(frozen=True)
class Slab:
    """One worker's part of the volume.

    Attributes:
        index: Slab number, 0..P-1 (the k-d tree's leaves from the low side up).
        bricks_lo, bricks_hi: Brick-grid box (z, y, x), half-open.
        own_lo, own_hi: The owned box in continuous global index space (x, y, z): brick planes
            ``b * chunk`` (voxel centres), ``-+OPEN_FACE`` where the face is the volume's own.
        read_start, read_stop: Voxels (z, y, x) the worker reads: its bricks plus ``apron``
            voxels on every interior side (clipped to the volume).
        occupied: Occupied bricks in the slab under the transfer function it was split for.
    """

    index: int
    bricks_lo: tuple
    bricks_hi: tuple
    own_lo: tuple
    own_hi: tuple
    read_start: tuple
    read_stop: tuple
    occupied: int

    @property
    def nbricks(self) -> int:
        return int(np.prod(np.subtract(self.bricks_hi, self.bricks_lo)))

    @property
    def nbytes32(self) -> int:
        """Bytes of the slab (with apron) as float32 on the device."""
        return int(np.prod(np.subtract(self.read_stop, self.read_start))) * 4

    def __repr__(self) -> str:
        return (f"Slab({self.index}, voxels {self.read_start}..{self.read_stop} (z, y, x) with apron, "
                f"{self.nbricks} bricks, {self.occupied} occupied)")


@dataclass(frozen=True)
class KdSplit:
    """An inner node: ``axis`` (0 = x, 1 = y, 2 = z, index space) cut at voxel index ``plane``."""

    axis: int
    plane: int
    low: object  # KdSplit or Slab
    high: object


def apron_for(samples_gradient: bool) -> int:
    """Voxels each slab reads beyond its bricks: trilinear reads one cell past a sample, a float32
    position may round onto the neighbour's first voxel, and central differences reach one more."""
    return 3 if samples_gradient else 2


def occupied_bricks(ranges: np.ndarray, tf) -> np.ndarray:
    """(gz, gy, gx) bool: the bricks whose [min, max] meets a table entry of non-zero opacity: the
    skip maps' opacity rule (``OPACITY_RULE``, one table entry of margin each side) over the stored
    brick ranges, on the CPU. NaN ranges (no finite value) are empty."""
    import warp as wp  # noqa: PLC0415

    from ..skipmaps.occupancy import OPACITY_RULE, occupancy_from_minmax  # noqa: PLC0415

    mn, mx = np.asarray(ranges[..., 0], np.float64), np.asarray(ranges[..., 1], np.float64)
    finite = np.isfinite(mn) & np.isfinite(mx)
    lo32 = np.where(finite, mn, np.inf).astype(np.float32)  # min > max: empty
    hi32 = np.where(finite, mx, -np.inf).astype(np.float32)
    lo32 = np.where(lo32 > mn, np.nextafter(lo32, np.float32(-np.inf)), lo32)  # float32 rounding widens the range
    hi32 = np.where(hi32 < mx, np.nextafter(hi32, np.float32(np.inf)), hi32)
    bmin, bmax = (wp.array(np.ascontiguousarray(a), dtype=wp.float32, device="cpu") for a in (lo32, hi32))
    return occupancy_from_minmax(bmin, bmax, tf, OPACITY_RULE).numpy().astype(bool)


def kd_decompose(level, occupied: np.ndarray, parts: int, apron: int):
    """The k-d tree (a :class:`KdSplit` or, for one part, a :class:`Slab`) and its slabs in order.

    Args:
        level: The grid (``shape``, ``chunk_shape``, ``grid_shape``), e.g. a :class:`~warpvol.Level`.
        occupied: (gz, gy, gx) bool from :func:`occupied_bricks`.
        parts: P, the number of slabs (one per worker), 1..number of bricks.
        apron: Voxels read beyond the slab's bricks (:func:`apron_for`).
    """
    grid = tuple(level.grid_shape)
    nb = int(np.prod(grid))
    if isinstance(parts, bool) or not isinstance(parts, (int, np.integer)) or parts < 1:
        raise ValueError(f"parts must be a positive number of slabs, got {parts!r}")
    if parts > nb:
        raise ValueError(f"cannot split {nb} bricks ({grid[::-1]} x, y, z of {tuple(level.chunk_shape)[::-1]} voxels) "
                         f"into {parts} slabs: every slab needs at least one brick; use at most {nb} workers or "
                         "smaller bricks (rechunk the store)")
    occ = np.asarray(occupied, dtype=bool)
    if occ.shape != grid:
        raise ValueError(f"occupied must have the brick grid's shape {grid}, got {occ.shape}")
    slabs = []

    def build(lo, hi, p):
        if p == 1:
            slabs.append(_slab(level, len(slabs), lo, hi, int(occ[_box(lo, hi)].sum()), apron))
            return slabs[-1]
        p_lo = p // 2
        axis, cut = _best_cut(occ, lo, hi, p_lo, p - p_lo)
        low_hi = list(hi)
        low_hi[axis] = cut
        high_lo = list(lo)
        high_lo[axis] = cut
        low = build(lo, tuple(low_hi), p_lo)
        high = build(tuple(high_lo), hi, p - p_lo)
        return KdSplit(axis=2 - axis, plane=int(cut * level.chunk_shape[axis]), low=low, high=high)

    root = build((0, 0, 0), grid, int(parts))
    return root, slabs


def _box(lo, hi):
    return tuple(slice(a, b) for a, b in zip(lo, hi))


def _best_cut(occ, lo, hi, p_lo, p_hi):
    """(zyx axis, brick index) of the cut whose sides hold occupied bricks closest to p_lo : p_hi
    (brick counts when nothing is occupied); each side keeps at least as many bricks as slabs."""
    sub = occ[_box(lo, hi)]
    weights = sub if sub.any() else np.ones_like(sub)
    total = float(weights.sum())
    best = None
    for axis in range(3):
        n = hi[axis] - lo[axis]
        other = int(np.prod([hi[a] - lo[a] for a in range(3) if a != axis]))
        per_layer = weights.sum(axis=tuple(a for a in range(3) if a != axis)).astype(np.float64)
        csum = np.cumsum(per_layer)
        for k in range(1, n):
            if k * other < p_lo or (n - k) * other < p_hi:
                continue
            imbalance = abs(csum[k - 1] / p_lo - (total - csum[k - 1]) / p_hi)
            # Ties: the longest axis, then the middle cut (slabs stay compact).
            key = (imbalance, -n, abs(k - n / 2))
            if best is None or key < best[0]:
                best = (key, axis, lo[axis] + k)
    if best is None:  # cannot happen while parts <= bricks; kept as a clear failure
        raise ValueError(f"no cut of bricks {lo}..{hi} leaves {p_lo} and {p_hi} slabs a brick each")
    return best[1], best[2]


def _slab(level, index, lo, hi, occupied, apron):
    shape, chunk, grid = tuple(level.shape), tuple(level.chunk_shape), tuple(level.grid_shape)
    own_lo, own_hi, start, stop = [], [], [], []
    for a in range(3):  # zyx
        start.append(max(lo[a] * chunk[a] - (apron if lo[a] > 0 else 0), 0))
        stop.append(min(hi[a] * chunk[a] + (apron if hi[a] < grid[a] else 0), shape[a]))
        own_lo.append(float(lo[a] * chunk[a]) if lo[a] > 0 else -OPEN_FACE)
        own_hi.append(float(hi[a] * chunk[a]) if hi[a] < grid[a] else OPEN_FACE)
    return Slab(index=index, bricks_lo=tuple(lo), bricks_hi=tuple(hi), own_lo=tuple(own_lo[::-1]),
                own_hi=tuple(own_hi[::-1]), read_start=tuple(start), read_stop=tuple(stop), occupied=occupied)


def visibility_order(node, camera, world_to_index: np.ndarray):
    """The k-d tree with each split's children as (front, back) for ``camera``: nested tuples of slab
    indices, e.g. ``((2, 3), (1, 0))``; a slab index alone for a leaf.

    A perspective eye on the low side of a plane sees the low side first along every ray that
    crosses it; parallel rays go along the view direction. (An eye on the plane: no ray crosses
    it, so either order gives the same image.)"""
    if isinstance(node, Slab):
        return node.index
    if camera.parallel_projection:
        forward = np.asarray(camera.direction, dtype=np.float64)
        low_front = (world_to_index[:3, :3] @ forward)[node.axis] > 0
    else:
        eye = world_to_index @ np.append(np.asarray(camera.position, dtype=np.float64), 1.0)
        low_front = eye[node.axis] < node.plane
    low = visibility_order(node.low, camera, world_to_index)
    high = visibility_order(node.high, camera, world_to_index)
    return (low, high) if low_front else (high, low)


def brick_indices(slab: Slab):
    """Every brick (z, y, x) index of ``slab``."""
    return list(product(*(range(a, b) for a, b in zip(slab.bricks_lo, slab.bricks_hi))))

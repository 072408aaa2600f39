"""The page tables of a streamed volume: per level and brick, resident slot / not resident / empty.

Host side. One flat int32 table holds every level (level ``k`` from ``offset[k]``, bricks in
(z, y, x) order); the device copy is what the kernel reads. Emptiness comes from the per-brick
min/max alone (:meth:`PageTable.set_emptiness`), so a transfer-function change updates which
bricks are wanted without reading any voxel.

A brick's range is widened by its 26 neighbours' (a sample in its last cell reads the next
brick's first voxel; the neighbours' whole ranges are a superset of that apron), and a brick with
no known range (a large foreign store without stored min/max) is never empty.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernel import APRON, EMPTY, MAX_LEVELS, NOT_RESIDENT


#: Bytes per table entry: on the device (slot, request, representative, min, max: 4 each) and on
#: the host at its peak while the table is built (ranges, flags, parents and their temporaries).
DEVICE_BYTES_PER_ENTRY = 20
HOST_BYTES_PER_ENTRY = 256


def _neighbourhood(a: np.ndarray, op) -> np.ndarray:
    """``op`` (np.minimum / np.maximum) over each cell and its 26 neighbours, edges repeated:
    separable, one axis at a time."""
    for axis in range(a.ndim):
        pad = [(1, 1) if i == axis else (0, 0) for i in range(a.ndim)]
        p = np.moveaxis(np.pad(a, pad, mode="edge"), axis, 0)
        n = a.shape[axis]
        a = np.moveaxis(op(op(p[:n], p[1:n + 1]), p[2:n + 2]), 0, axis)
    return a


def widened_ranges(ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) float64 (gz, gy, gx): min / max over each brick and its 26 neighbours (NaN: none)."""
    lo = np.where(np.isnan(ranges[..., 0]), np.inf, ranges[..., 0])
    hi = np.where(np.isnan(ranges[..., 1]), -np.inf, ranges[..., 1])
    return _neighbourhood(lo, np.minimum), _neighbourhood(hi, np.maximum)


def _float32_outward(lo: np.ndarray, hi: np.ndarray):
    """float32 bounds that still contain [lo, hi] (rounding never narrows the range)."""
    lo32 = lo.astype(np.float32)
    hi32 = hi.astype(np.float32)
    lo32 = np.where(lo32.astype(np.float64) > lo, np.nextafter(lo32, np.float32(-np.inf)), lo32)
    hi32 = np.where(hi32.astype(np.float64) < hi, np.nextafter(hi32, np.float32(np.inf)), hi32)
    return lo32, hi32


class PageTable:
    """Bricks of every level of a :class:`~warpvol.MultiscaleVolume`, and where each one is.

    Attributes:
        offsets: First table entry of each level.
        size: Entries in all (= bricks of all levels).
        slot_of: int32 (size,): the pool slot holding the brick, -1 when not resident.
        empty: bool (size,): cannot change the pixel under the current transfer function.
        known: bool (size,): the brick's range is known (stored, or computed for a small level).
    """

    def __init__(self, ms, device, compute_ranges_below: int = 64 << 20):
        if len(ms.levels) > MAX_LEVELS:
            raise ValueError(f"a streamed volume may have at most {MAX_LEVELS} levels, this one has {len(ms.levels)}")
        self.ms = ms
        self.device = device
        self.levels = ms.levels
        grids = [lev.grid_shape for lev in self.levels]
        counts = [int(np.prod(g)) for g in grids]
        self.offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.size = int(self.offsets[-1])
        self.slot_of = np.full(self.size, NOT_RESIDENT, dtype=np.int32)
        self.empty = np.zeros(self.size, dtype=bool)
        lo = np.full(self.size, -np.inf)
        hi = np.full(self.size, np.inf)
        self.known = np.zeros(self.size, dtype=bool)
        for k, lev in enumerate(self.levels):
            small = lev.nbytes <= compute_ranges_below
            if ms.has_stored_ranges(k) or small:
                # Stale bricks (files changed since conversion) are computed on a small level, else
                # unknown; a brick next to an unknown one is unknown too (its samples read across).
                ranges, known = ms.known_brick_ranges(k, compute=small)
                wlo, whi = widened_ranges(np.asarray(ranges, dtype=np.float64))
                a, b = self.offsets[k], self.offsets[k + 1]
                lo[a:b], hi[a:b] = wlo.reshape(-1), whi.reshape(-1)
                self.known[a:b] = ~_neighbourhood(~known, np.maximum).reshape(-1)
        self.lo32, self.hi32 = _float32_outward(lo, hi)
        # A value inside the range: what an empty brick reads as (any value in it leaves the pixel as it is).
        rep = np.where(np.isfinite(self.lo32), self.lo32, np.where(np.isfinite(self.hi32), self.hi32, 0.0))
        self.rep = wp.array(rep.astype(np.float32), dtype=wp.float32, device=device)
        self.table = wp.array(self.slot_of, dtype=wp.int32, device=device)
        self.requests = wp.zeros(self.size, dtype=wp.int32, device=device)
        self._bmin = wp.array(self.lo32.reshape(1, 1, -1), dtype=wp.float32, device=device)
        self._bmax = wp.array(self.hi32.reshape(1, 1, -1), dtype=wp.float32, device=device)
        self.dirty = False
        self.rule_key = None
        self.level_arrays = self._level_arrays()
        self.level_of = np.repeat(np.arange(len(self.levels)), np.diff(self.offsets)).astype(np.int64)
        self.parents = self._parents()

    # -- indices ------------------------------------------------------------------------------
    def index(self, level: int, brick) -> int:
        gz, gy, gx = self.levels[level].grid_shape
        bz, by, bx = brick
        return int(self.offsets[level] + (bz * gy + by) * gx + bx)

    def brick(self, idx: int) -> tuple[int, tuple[int, int, int]]:
        """(level, (bz, by, bx)) of table entry ``idx``."""
        k = int(np.searchsorted(self.offsets, idx, side="right") - 1)
        gz, gy, gx = self.levels[k].grid_shape
        r = int(idx - self.offsets[k])
        return k, (r // (gy * gx), (r // gx) % gy, r % gx)

    def parent(self, idx: int) -> int | None:
        """Entry of the brick of the next coarser level holding this brick's centre (None at the coarsest)."""
        p = int(self.parents[idx])
        return None if p < 0 else p

    def _parents(self) -> np.ndarray:
        """Per entry, the next coarser level's brick holding its centre (-1 at the coarsest), vectorised."""
        out = np.full(self.size, -1, dtype=np.int64)
        for k in range(len(self.levels) - 1):
            lev, up = self.levels[k], self.levels[k + 1]
            idx = np.indices(lev.grid_shape).reshape(3, -1).T  # (n, 3) z, y, x
            centre = (idx + 0.5) * np.asarray(lev.chunk_shape) - 0.5  # level-k voxel (z, y, x)
            m = np.linalg.inv(up.index_to_world) @ lev.index_to_world  # level-k index → level k+1 index (x, y, z)
            q = (centre[:, ::-1] @ m[:3, :3].T + m[:3, 3])[:, ::-1]
            b = np.floor(np.maximum(q, 0.0)).astype(np.int64) // np.asarray(up.chunk_shape)
            b = np.minimum(b, np.asarray(up.grid_shape) - 1)
            gz, gy, gx = up.grid_shape
            out[self.offsets[k]:self.offsets[k + 1]] = self.offsets[k + 1] + (b[:, 0] * gy + b[:, 1]) * gx + b[:, 2]
        return out

    def neighbours(self, entries: np.ndarray) -> np.ndarray:
        """The 26 same-level neighbours of ``entries`` (int64), unique, without ``entries`` themselves."""
        entries = np.unique(np.asarray(entries, dtype=np.int64))
        out = []
        lvl = self.level_of[entries]
        d = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), -1).reshape(-1, 3)
        for k in np.unique(lvl):
            e = entries[lvl == k]
            g = np.asarray(self.levels[k].grid_shape)
            r = e - self.offsets[k]
            b = np.stack([r // (g[1] * g[2]), (r // g[2]) % g[1], r % g[2]], -1)  # (n, 3) z, y, x
            n = (b[:, None, :] + d[None]).reshape(-1, 3)
            n = n[np.all((n >= 0) & (n < g), axis=1)]
            out.append(self.offsets[k] + (n[:, 0] * g[1] + n[:, 1]) * g[2] + n[:, 2])
        if not out:
            return np.zeros(0, dtype=np.int64)
        return np.setdiff1d(np.concatenate(out), entries)

    def cut_away(self, entries: np.ndarray, planes=(), box=None) -> np.ndarray:
        """bool per entry: the brick, with the voxel a sample next to it reads, lies wholly on the cut
        side of one clip plane or outside one face of the crop box (conservative: a brick that may
        be sampled is never cut away)."""
        entries = np.asarray(entries, dtype=np.int64)
        out = np.zeros(entries.size, dtype=bool)
        if not entries.size or (not planes and box is None):
            return out
        lvl = self.level_of[entries]
        c8 = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(-1, 3)
        for k in np.unique(lvl):
            sel = np.flatnonzero(lvl == k)
            lev = self.levels[k]
            g, ch = np.asarray(lev.grid_shape), np.asarray(lev.chunk_shape)
            r = entries[sel] - self.offsets[k]
            b = np.stack([r // (g[1] * g[2]), (r // g[2]) % g[1], r % g[2]], -1)  # (n, 3) z, y, x
            lo, hi = b * ch - 1.0, np.minimum((b + 1) * ch, np.asarray(lev.shape)) * 1.0
            corners = np.where(c8[None] == 0, lo[:, None], hi[:, None])[..., ::-1]  # (n, 8, 3) x, y, z
            m = np.asarray(lev.index_to_world, dtype=np.float64)
            world = corners @ m[:3, :3].T + m[:3, 3]
            cut = np.zeros(sel.size, dtype=bool)
            for plane in planes:  # kept where dot(n, x - p) >= 0
                cut |= ((world - np.asarray(plane.point)) @ np.asarray(plane.normal)).max(axis=1) < 0
            if box is not None:
                local = (world - np.asarray(box.center)) @ np.asarray(box.axes).T  # (n, 8, 3) box frame
                h = np.asarray(box.half_size)
                cut |= np.any(local.min(axis=1) > h, axis=1) | np.any(local.max(axis=1) < -h, axis=1)
            out[sel] = cut
        return out

    # -- emptiness under a transfer function ----------------------------------------------------
    def set_emptiness(self, tf, skipping) -> bool:
        """Mark the bricks that cannot change the pixel under ``tf`` and the settings' frozen
        :class:`~warpvol.settings.Skipping` (its occupancy rule and the window or isovalue it
        reads: with ``id(tf)``, the whole cache key; a stream ignores its block edge, so a new
        one only recomputes this once). No voxel read; True when anything changed.

        The widened range covers every voxel a sample in the brick, or the sample before or after
        it on a ray, reads (steps under a brick's edge): so an isosurface crossing, its
        bisection and its gradient never fall in an empty brick, and any value inside the range
        (the representative) gives every blending's pixel exactly as the true voxels would."""
        from ..skipmaps.occupancy import occupancy_from_minmax  # noqa: PLC0415

        key = (id(tf), skipping)
        if key == self.rule_key:
            return False
        self._tf = tf  # kept so that its id stays its own
        occ = occupancy_from_minmax(self._bmin, self._bmax, tf, skipping.occupancy, skipping.isovalue,
                                    skipping.window).numpy().reshape(-1) != 0
        occ |= ~self.known
        self.empty = ~occ
        self.rule_key = key
        self.dirty = True
        self._occupied0 = occ[: self.offsets[1]].reshape(self.levels[0].grid_shape)
        return True

    def occupied_level0(self) -> np.ndarray:
        """(gz, gy, gx) bool: level-0 bricks that may change the pixel (for the skip maps)."""
        return self._occupied0

    def upload(self) -> None:
        """Refresh the device table from ``slot_of`` and ``empty`` when they changed."""
        if self.dirty:
            host = np.where(self.empty, EMPTY, self.slot_of).astype(np.int32)
            self.table.assign(host)
            self.dirty = False

    def take_requests(self) -> np.ndarray:
        """Entries the last frame asked for (then cleared on the device)."""
        got = np.flatnonzero(self.requests.numpy())
        if got.size:
            self.requests.zero_()
        return got

    # -- the kernel's per-level arrays ----------------------------------------------------------
    def _level_arrays(self) -> dict:
        base = self.levels[0]
        mul, add = [], []
        for lev in self.levels:
            # level-0 index (x, y, z) → this level's index: diagonal for an OME-Zarr pyramid
            m = lev.world_to_index @ base.index_to_world
            if not np.allclose(m[:3, :3], np.diag(np.diag(m[:3, :3])), atol=1e-9):
                raise ValueError(f"level {lev.index} is rotated against level 0; a pyramid's levels share one "
                                 "direction")
            mul.append(np.diag(m[:3, :3]))
            add.append(m[:3, 3])
        mul[0], add[0] = np.ones(3), np.zeros(3)  # exact: level-0 positions stay as they are
        dev = self.device
        return {
            "lv_offset": wp.array(self.offsets[:-1].astype(np.int32), dtype=wp.int32, device=dev),
            "lv_grid": wp.array([lev.grid_shape[::-1] for lev in self.levels], dtype=wp.vec3i, device=dev),
            "lv_chunk": wp.array([lev.chunk_shape[::-1] for lev in self.levels], dtype=wp.vec3i, device=dev),
            "lv_dims": wp.array([lev.shape[::-1] for lev in self.levels], dtype=wp.vec3i, device=dev),
            "lv_mul": wp.array(np.array(mul, dtype=np.float32), dtype=wp.vec3, device=dev),
            "lv_add": wp.array(np.array(add, dtype=np.float32), dtype=wp.vec3, device=dev),
            "lv_voxel": wp.array(np.array([min(lev.spacing) for lev in self.levels], dtype=np.float32),
                                 dtype=wp.float32, device=dev),
        }

    @staticmethod
    def check_size(levels, budget: int, location) -> None:
        """Refuse, before anything is allocated, a table larger than the pool's ``budget`` on the
        device (one dense entry per brick of every level: a few hundred bytes of metadata can
        declare 10^9 bricks) or than half the memory available on the host."""
        from ..limits import _available_memory  # noqa: PLC0415
        from ..multiscale import _nbytes_text as text  # noqa: PLC0415

        entries = sum(lev.nbricks for lev in levels)
        dev, host = entries * DEVICE_BYTES_PER_ENTRY, entries * HOST_BYTES_PER_ENTRY
        available = _available_memory()
        too_big = ("memory_budget" if dev > budget else
                   "half the memory available" if available is not None and host > available // 2 else None)
        if too_big:
            base = levels[0]
            raise ValueError(
                f"{location}: the page table of this store needs {entries:.4g} entries (one per brick of every "
                f"level; level 0 alone has {base.nbricks:.4g} bricks of {'x'.join(map(str, base.chunk_shape[::-1]))} "
                f"voxels): {text(dev)} on the device and about {text(host)} on the host, more than {too_big} "
                f"(memory_budget {text(budget)}). Give a memory_budget of at least {text(dev)} plus the bricks, or "
                "convert with larger bricks (warpvol convert --chunks 128: 8x fewer entries), or render a level "
                "that fits in core (ms.to_volume(level))")

    @staticmethod
    def slot_shape(levels) -> tuple[int, int, int]:
        """(z, y, x) voxels of one pool slot: the largest brick of any level and its apron."""
        return tuple(max(lev.chunk_shape[a] for lev in levels) + 2 * APRON for a in range(3))

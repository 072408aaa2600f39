"""The brick pool: a fixed number of slots on the device, each one brick and its apron, in the
volume's own dtype, with least-recently-used eviction.

A Warp ``array4d`` (slot, z, y, x) — the exact-interpolation path: every sample is the same
float32 trilinear as the in-core ``interpolation="exact"`` (a texture pool would filter in
hardware, 8-bit weights on CUDA; not built yet). Its size is fixed when it is made: what is
resident never exceeds the budget.
"""

# No ``from __future__ import annotations``: Warp reads the scatter kernel's annotations.

import re

import numpy as np
import warp as wp

from ..limits import check_strides

#: Pool element types: the volume's dtype where Warp has it, else float32 (what the in-core exact
#: path converts every volume to, so the values sampled are the same).
_WARP_TYPES = {np.dtype(np.uint8): wp.uint8, np.dtype(np.int8): wp.int8, np.dtype(np.uint16): wp.uint16,
               np.dtype(np.int16): wp.int16, np.dtype(np.int32): wp.int32, np.dtype(np.uint32): wp.uint32,
               np.dtype(np.float32): wp.float32}

_UNITS = {"": 1, "b": 1, "k": 1e3, "kb": 1e3, "m": 1e6, "mb": 1e6, "g": 1e9, "gb": 1e9, "t": 1e12, "tb": 1e12,
          "kib": 1 << 10, "mib": 1 << 20, "gib": 1 << 30, "tib": 1 << 40}


def parse_bytes(value, name: str = "memory_budget") -> int:
    """``4 << 30``, ``"4 GiB"``, ``"512MB"``, ``"1.5 GiB"`` → bytes (int > 0)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        n = int(value)
    elif isinstance(value, str):
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([A-Za-z]*)\s*", value)
        unit = m.group(2).lower() if m else None
        if m is None or unit not in _UNITS:
            raise ValueError(f"{name} {value!r} is not a size; give bytes (an int) or e.g. '4 GiB', '512 MiB', '2GB'")
        n = int(float(m.group(1)) * _UNITS[unit])
    else:
        raise ValueError(f"{name} must be bytes (an int) or a string such as '4 GiB', got {value!r}")
    if n <= 0:
        raise ValueError(f"{name} must be more than 0 bytes, got {value!r}")
    return n


def pool_dtype(dtype) :
    """(host dtype, Warp type) the pool keeps voxels of ``dtype`` in."""
    dtype = np.dtype(dtype)
    if dtype in _WARP_TYPES:
        return dtype, _WARP_TYPES[dtype]
    return np.dtype(np.float32), wp.float32


_SCATTER = {}


def _scatter_kernel(wdtype):
    if wdtype not in _SCATTER:
        @wp.kernel(enable_backward=False, module="unique")
        def scatter(src: wp.array4d(dtype=wdtype), slots: wp.array(dtype=wp.int32), pool: wp.array4d(dtype=wdtype)):
            i, z, y, x = wp.tid()
            pool[slots[i], z, y, x] = src[i, z, y, x]

        _SCATTER[wdtype] = scatter
    return _SCATTER[wdtype]


class BrickPool:
    """``nslots`` slots of ``slot_shape`` voxels on ``device``; which brick each holds, and when it was used.

    Attributes:
        array: The device ``array4d`` (slot, z, y, x).
        owner: int64 (nslots,): the page-table entry a slot holds, -1 when free.
        last_used: int64 (nslots,): frame number of the slot's last use (from the kernel).
        pinned: bool (nslots,): never evicted (the coarsest level).
    """

    def __init__(self, nslots: int, slot_shape, dtype, device):
        self.host_dtype, self.wdtype = pool_dtype(dtype)
        self.slot_shape = tuple(int(n) for n in slot_shape)
        self.nslots = int(nslots)
        self.device = device
        check_strides("the brick pool", (self.nslots, *self.slot_shape), self.host_dtype.itemsize,
                      "use smaller bricks (warpvol convert --chunks)")
        self.array = wp.zeros((self.nslots, *self.slot_shape), dtype=self.wdtype, device=device)
        self.used = wp.zeros(self.nslots, dtype=wp.int32, device=device)
        self.owner = np.full(self.nslots, -1, dtype=np.int64)
        self.last_used = np.full(self.nslots, -1, dtype=np.int64)
        self.pinned = np.zeros(self.nslots, dtype=bool)

    @property
    def slot_bytes(self) -> int:
        return int(np.prod(self.slot_shape)) * self.host_dtype.itemsize

    @property
    def nbytes(self) -> int:
        return self.nslots * self.slot_bytes

    @property
    def resident(self) -> int:
        return int(np.count_nonzero(self.owner >= 0))

    def refresh_use(self) -> None:
        """Copy the kernel's per-slot last-use frame numbers to the host."""
        self.last_used = np.maximum(self.last_used, self.used.numpy().astype(np.int64))

    def evictable(self, frame: int) -> np.ndarray:
        """Slots that may take a new brick: free ones first, then those unused since before ``frame``,
        least recently used first."""
        free = np.flatnonzero(self.owner < 0)
        old = np.flatnonzero((self.owner >= 0) & ~self.pinned & (self.last_used < frame))
        old = old[np.argsort(self.last_used[old], kind="stable")]
        return np.concatenate([free, old])

    def upload(self, slots, bricks: list[np.ndarray]) -> None:
        """Copy host bricks ((z, y, x) arrays no larger than a slot) into ``slots``."""
        if not len(slots):
            return
        stack = np.zeros((len(slots), *self.slot_shape), dtype=self.host_dtype)
        for i, b in enumerate(bricks):
            stack[i, : b.shape[0], : b.shape[1], : b.shape[2]] = b
        src = wp.array(stack, dtype=self.wdtype, device=self.device)
        idx = wp.array(np.asarray(slots, dtype=np.int32), dtype=wp.int32, device=self.device)
        wp.launch(_scatter_kernel(self.wdtype), dim=stack.shape, inputs=[src, idx, self.array], device=self.device)

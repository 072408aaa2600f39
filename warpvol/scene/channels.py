"""Several co-registered channels (microscopy) in one ray, each with its own transfer function.

:class:`Channels` holds 2 to 4 volumes on one grid and a transfer function per channel. Every
sample reads all channels; each goes through its own table and the results are combined per
sample (``composite``) or per ray (``maximum`` / ``minimum``: one projection per channel) by
``combine``:

* ``"additive"``: premultiplied colours add (they may saturate), opacity ``1 - prod(1 - a_k)``;
* ``"max"``: the componentwise largest premultiplied colour and opacity;
* ``"over"``: channel 0 over channel 1 over …, front to back (Porter-Duff *over*).

Skipping uses the union of the channels' occupancy (a block is skipped only where every channel
is empty under its own table). Shading, where on, takes channel 0's gradient. The projections'
window is ``window`` (or channel 0's table domain) for channel 0, and each other channel's table
domain for it.

Data only (the float64 reference reads it too): the device side is :mod:`warpvol.scene.layers`.
"""

from __future__ import annotations

import numpy as np

from ..inputs import as_volume
from ..transfer import resolve_transfer_function
from ..march.config import COMBINES  # how channels combine per sample (or per ray for the projections)
from ..volume import GRID_TOLERANCE_VOXELS, Volume, grid_offset_voxels

__all__ = ["COMBINES", "MAX_CHANNELS", "Channels"]

#: The most channels one kernel reads.
MAX_CHANNELS = 4


class Channels:
    """2 to 4 channels on one grid, each with its own transfer function.

    Args:
        volumes: The channels: :class:`Volume`\\ s, arrays (z, y, x) or paths
            (:func:`warpvol.as_volume`); arrays take ``spacing`` / ``origin`` (x, y, z mm).
            Every channel must have the first one's shape, spacing, origin and direction.
        tfs: One :class:`~warpvol.TransferFunction` or preset name per channel; ``None`` picks
            each channel's default (:meth:`TransferFunction.default_for`).
        combine: One of :data:`COMBINES`.

    Attributes:
        volumes: The channels as :class:`Volume`\\ s.
        tfs: The channels' transfer functions (resolved).
        combine: How they combine.
    """

    def __init__(self, volumes, tfs=None, combine: str = "additive", *, spacing=None, origin=None):
        if isinstance(volumes, (Volume, np.ndarray)) or not hasattr(volumes, "__len__"):
            raise TypeError("Channels takes a list of 2 to 4 volumes (one per channel)")
        vols = [as_volume(v, "Channels", spacing=spacing, origin=origin) for v in volumes]
        if not 2 <= len(vols) <= MAX_CHANNELS:
            raise ValueError(f"Channels takes 2 to {MAX_CHANNELS} volumes, got {len(vols)}; one volume renders "
                             "without Channels")
        first = vols[0]
        for k, v in enumerate(vols[1:], 1):
            off = grid_offset_voxels(first, v)
            if not off <= GRID_TOLERANCE_VOXELS:
                apart = "" if off == float("inf") else f"; voxel centres up to {off:.3g} voxel apart"
                raise ValueError(f"channel {k} is not on channel 0's grid ({v.dims} at spacing {v.spacing}, origin "
                                 f"{v.origin} vs {first.dims}, {first.spacing}, {first.origin}{apart}, the tolerance "
                                 f"is {GRID_TOLERANCE_VOXELS:g} voxel); resample it first")
        if combine not in COMBINES:
            raise ValueError(f"unknown combine {combine!r}; valid values are {', '.join(COMBINES)}")
        tfs = [None] * len(vols) if tfs is None else list(tfs)
        if len(tfs) != len(vols):
            raise ValueError(f"give one transfer function per channel: {len(vols)} channels, {len(tfs)} tfs")
        self.volumes = tuple(vols)
        self.tfs = tuple(resolve_transfer_function(v, tf) for v, tf in zip(vols, tfs))
        self.combine = combine

    def __len__(self) -> int:
        return len(self.volumes)

    def with_tfs(self, tfs) -> Channels:
        """A copy with other transfer functions (same volumes and combine)."""
        return Channels(self.volumes, tfs, self.combine)

    def __repr__(self) -> str:
        nx, ny, nz = self.volumes[0].dims
        return f"Channels({len(self)} x {nx}x{ny}x{nz}, combine={self.combine!r})"

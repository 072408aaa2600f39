"""What a streamed frame returns: :class:`StreamFrame` and its :class:`StreamStats`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from ..frame import Frame, FrameStats


@dataclass
class StreamStats(FrameStats):
    """:class:`~warpvol.FrameStats` of a streamed frame, plus ``coarse``: (H, W) int32 samples per
    ray drawn from a coarser level than wanted (the wanted brick was not resident). ``bytes_read``
    and ``bricks_read``: what was read from the store for this frame (see :class:`StreamFrame`)."""

    coarse: np.ndarray = None

    @property
    def coarse_pixels(self) -> int:
        """Pixels that used coarser data than wanted somewhere along their ray."""
        return int(np.count_nonzero(self.coarse))


@dataclass
class StreamFrame(Frame):
    """A :class:`~warpvol.Frame` of a streamed volume; ``coarse_array`` (H, W) int32 as :class:`StreamStats`.

    ``bytes_read`` / ``bricks_read``: the bricks (with their aprons, as read) that arrived from the
    store since the previous frame and that this frame is the first to draw with; 0 for a frame
    whose bricks were all resident (a still or slightly moved camera, a transfer-function edit that
    only empties bricks)."""

    coarse_array: wp.array | None = None
    bytes_read: int = 0
    bricks_read: int = 0

    @property
    def coarse_pixels(self) -> int:
        """Pixels that used coarser data than wanted (0 once every wanted brick is resident)."""
        return int(np.count_nonzero(self.coarse_array.numpy()))

    @property
    def stats(self) -> StreamStats:
        """The per-ray counts (``stats=True``), the coarse-sample counts and the bytes read (always)."""
        coarse = self.coarse_array.numpy().copy()
        reads = dict(bytes_read=self.bytes_read, bricks_read=self.bricks_read)
        if self.stats_array is None:
            empty = np.zeros_like(coarse)
            return StreamStats(samples=empty, lookups=empty, steps=empty, coarse=coarse, **reads)
        s = self.stats_array.numpy().copy()
        return StreamStats(samples=s[..., 0], lookups=s[..., 1], steps=s[..., 2], coarse=coarse, **reads)

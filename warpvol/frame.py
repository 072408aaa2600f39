"""A rendered frame on the device, and its per-ray statistics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp


@dataclass
class FrameStats:
    """Per-ray counts of a frame rendered with ``stats=True``, arrays (H, W) int32.

    Attributes:
        samples: Volume samples evaluated (gradient and bisection reads not counted).
        lookups: Skip-map reads.
        steps: Lattice positions the march stopped at, sampled or skipped from: the work
            per ray that skipping reduces.
        bytes_read: Bytes read from a store for this frame (a streamed volume's bricks, with
            their aprons); 0 for an in-core volume, whose voxels are all on the device.
        bricks_read: Bricks read from a store for this frame (0 in core).
    """

    samples: np.ndarray
    lookups: np.ndarray
    steps: np.ndarray
    bytes_read: int = 0
    bricks_read: int = 0

    @property
    def mean_samples(self) -> float:
        return float(self.samples.mean())

    @property
    def mean_lookups(self) -> float:
        return float(self.lookups.mean())

    @property
    def mean_steps(self) -> float:
        return float(self.steps.mean())


@dataclass
class Frame:
    """What :meth:`warpvol.Renderer.render_device` returns: device arrays, nothing on the host.

    Attributes:
        image: (H, W) ``wp.vec4`` premultiplied RGBA (``pixel="float32"``) or (H, W) ``uint32``
            packed RGBA8, R in the low byte (``pixel="uint8"``), on the renderer's device.
        settings: The :class:`~warpvol.RenderSettings` it was made with.
        stats_array: (H, W, 3) int32 samples / lookups / steps per ray, or None.
        depth_array: (H, W) float32 isosurface hit distance in mm (inf: no hit), or None.
    """

    image: wp.array
    settings: object
    stats_array: wp.array | None = None
    depth_array: wp.array | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        """(H, W, 4) of the host image."""
        return (int(self.image.shape[0]), int(self.image.shape[1]), 4)

    def numpy(self) -> np.ndarray:
        """The image on the host, a new array of its own: (H, W, 4) float32 or uint8."""
        return rgba_view(_own(self.image))

    @property
    def stats(self) -> FrameStats | None:
        """Per-ray counts copied to the host (None unless rendered with ``stats=True``)."""
        if self.stats_array is None:
            return None
        s = _own(self.stats_array)
        return FrameStats(samples=s[..., 0], lookups=s[..., 1], steps=s[..., 2])

    @property
    def depth(self) -> np.ndarray | None:
        """(H, W) float32 hit distances copied to the host (None unless ``depth=True``)."""
        return None if self.depth_array is None else _own(self.depth_array)


def pixel_type(pixel: str):
    """The Warp type of a device pixel (a ``RenderSettings.pixel``): ``wp.uint32`` holding RGBA8
    (R in the low byte) for ``"uint8"``, ``wp.vec4`` for ``"float32"``; ``wp.float32`` for a
    DRR's ``"scalar"``."""
    return {"uint8": wp.uint32, "scalar": wp.float32}.get(pixel, wp.vec4)


def rgba_view(host: np.ndarray) -> np.ndarray:
    """A host image array with its (..., 4) channels: ``wp.vec4`` → float32, packed RGBA8 → uint8.

    A view, no copy: ``uint32`` pixels (R in the low byte) are read as four bytes each.
    """
    if host.dtype == np.uint32:
        return host.view(np.uint8).reshape(*host.shape, 4)
    return host.reshape(*host.shape[:-1], 4)  # wp.vec4 comes back as (..., 4) float32 already


def _own(arr: wp.array) -> np.ndarray:
    """A host copy that shares no memory with ``arr`` (on the CPU device ``.numpy()`` is a view)."""
    host = arr.numpy()
    return host.copy() if arr.device.is_cpu else host

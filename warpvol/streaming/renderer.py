""":class:`StreamingRenderer`: the name of a :class:`~warpvol.Renderer` whose source is a brick stream.

A streamed renderer is a plain :class:`~warpvol.Renderer` over a
:class:`~warpvol.streaming.source.BrickStream` (the frame paths are the renderer's; the
bricks, the page tables and the render-to-convergence loop are the source's).
``StreamingRenderer(volume, ...)`` makes one whether or not the volume would fit in memory,
and ``isinstance(r, StreamingRenderer)`` tells a streamed renderer from an in-core one.
"""

from __future__ import annotations

from ..renderer import Renderer
from .dispatch import StreamedVolume, as_multiscale
from .frames import StreamFrame, StreamStats  # noqa: F401  (warpvol.streaming.renderer.StreamStats: the older place)
from .source import BrickStream


class _Streamed(type):
    """What makes :class:`StreamingRenderer` a name rather than a second renderer class."""

    def __instancecheck__(cls, obj) -> bool:
        return isinstance(obj, Renderer) and isinstance(obj.__dict__.get("source"), BrickStream)

    def __call__(cls, volume, tf=None, *, memory_budget=None, workers: int = 4, **kwargs) -> Renderer:
        if not isinstance(volume, StreamedVolume):  # streamed even when it fits in memory
            volume = StreamedVolume(as_multiscale(volume))
        return Renderer(volume, tf, memory_budget=memory_budget, workers=workers, **kwargs)


class StreamingRenderer(metaclass=_Streamed):
    """Renders a :class:`~warpvol.MultiscaleVolume` from a fixed-size pool of bricks on the device.

    ``StreamingRenderer(volume, tf, ...)`` returns a :class:`~warpvol.Renderer` over a
    :class:`~warpvol.streaming.source.BrickStream`; ``Renderer(multiscale, memory_budget=...)``
    makes the same (and ``Renderer(multiscale)`` does when level 0 does not fit in memory).
    Frames sample the pool by exact trilinear interpolation (``interpolation="texture"`` is
    taken as ``"exact"``: there is no texture pool yet); with the wanted bricks resident at
    level 0 a frame equals the in-core ``Renderer(..., interpolation="exact")``'s exactly.

    Args:
        volume: A :class:`~warpvol.MultiscaleVolume`, an OME-Zarr path, or a zarr / dask array
            (:func:`~warpvol.open_multiscale`).
        tf, device, settings, **defaults: As :class:`~warpvol.Renderer`.
        memory_budget: Bytes of the brick pool (an int or ``"4 GiB"``); the default budget
            (:func:`~warpvol.streaming.budget.default_budget`) when None. Resident bricks never exceed it.
        workers: Prefetch threads reading bricks.

    What the renderer then has besides an in-core one's (the source's, handed on):
        pool: The :class:`~warpvol.streaming.pool.BrickPool`.
        table: The :class:`~warpvol.streaming.pagetable.PageTable`.
        loader: The :class:`~warpvol.streaming.loader.BrickLoader` (``loader.log``: every brick read).
        request_log: Every page-table entry handed to the loader, in order.
        frames_to_converge: Frames the last :meth:`~warpvol.Renderer.render` took.
        coarse_pixels: Pixels of the last render that used coarser data than wanted.
        bricks_read, bytes_read: What the last render read from the store (all its frames;
            a frame's own are ``frame.stats.bytes_read``). 0 once the view's bricks are resident: a
            camera moved by less than a brick (the level hysteresis of :mod:`.lod`, the halo of
            neighbours read into free slots) or a tf edit that only empties bricks reads nothing.
        shortfall(frame=None): Why the last frame is not the full-detail one, with the budget it
            needs; None when it is.

    ``render(..., max_frames=16, strict=False)`` renders until converged (warning, or with
    ``strict`` raising :class:`~warpvol.streaming.StreamBudgetError`, when the result is not
    full detail); ``render_device(..., max_bricks=None)`` draws one progressive frame.
    """

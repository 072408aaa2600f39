"""Streaming bricks of a :class:`~warpvol.MultiscaleVolume` through a fixed-size device pool
(issue #20 items 3-6; docs/large-volumes.md).

* :mod:`.pool`: the pool (a Warp ``array4d`` of slots in the volume's dtype), LRU eviction;
* :mod:`.pagetable`: per level and brick, resident slot / not resident / empty under the tf;
* :mod:`.loader`: the prefetch thread;
* :mod:`.lod`: which level a sample wants;
* :mod:`.kernel`: the streamed march kernel (the in-core skeleton with a pool sampler) and its
  support table;
* :mod:`.budget`: the default budget, and what a frame short of its budget says;
* :mod:`.source`: :class:`~.source.BrickStream`, a :class:`~warpvol.Renderer`'s volume source;
* :mod:`.renderer`: :class:`StreamingRenderer` (a streamed Renderer, by name).

Importing this package registers the brick stream with :mod:`warpvol.sources`, so that
``Renderer(multiscale, ...)`` streams when :func:`~.dispatch.streams` says so.
"""

from ..sources import SourceKind, register_source
from .budget import StreamBudgetError
from .dispatch import streams
from .pool import parse_bytes
from .renderer import StreamFrame, StreamingRenderer, StreamStats
from .source import BrickStream

register_source(SourceKind("streamed", streams, BrickStream, takes=("workers",),
                           defaults=(("interpolation", "exact"),), support=BrickStream.support))

__all__ = ["StreamBudgetError", "StreamFrame", "StreamStats", "StreamingRenderer", "parse_bytes"]

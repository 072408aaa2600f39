"""Streaming bricks of a :class:`~warpvol.MultiscaleVolume` through a fixed-size device pool
(issue #20 items 3-6; docs/large-volumes.md).

* :mod:`.pool`: the pool (a Warp ``array4d`` of slots in the volume's dtype), LRU eviction;
* :mod:`.pagetable`: per level and brick, resident slot / not resident / empty under the tf;
* :mod:`.loader`: the prefetch thread;
* :mod:`.lod`: which level a sample wants;
* :mod:`.kernel`: the streamed march kernel (the in-core skeleton with a pool sampler);
* :mod:`.budget`: the default budget, and what a frame short of its budget says;
* :mod:`.renderer`: :class:`StreamingRenderer`.
"""

from .budget import StreamBudgetError
from .pool import parse_bytes
from .renderer import StreamFrame, StreamingRenderer, StreamStats

__all__ = ["StreamBudgetError", "StreamFrame", "StreamStats", "StreamingRenderer", "parse_bytes"]

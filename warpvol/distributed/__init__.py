"""Sort-last rendering and frame-parallel movies on Dask distributed (docs/distributed.md).

Needs the ``distributed`` extra (``pip install "warpvol[distributed]"``: dask and distributed;
dask-cuda for one worker per GPU). ``import warpvol`` does not import this package.
"""

from .decompose import KdSplit, Slab, kd_decompose, occupied_bricks, visibility_order
from .movie import orbit_frames, write_orbit_distributed
from .renderer import DistributedRenderer

__all__ = ["DistributedRenderer", "KdSplit", "Slab", "kd_decompose", "occupied_bricks", "orbit_frames",
           "visibility_order", "write_orbit_distributed"]

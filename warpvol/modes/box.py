"""``skip="box"``: no lookups; each ray only starts and ends at the box of the occupied blocks.

A sample outside that box lies in an empty block, so clipping the ray to it changes nothing
(:func:`warpvol.march.skipping.occupied_range`). It costs one box test per ray and nothing per
sample: for a compact object in a large grid it takes most of what the distance maps would, with
none of their lookups (the DRR's default: a line integral has no early termination, and a
lookup costs about what the air sample it saves does).
"""

# No ``from __future__ import annotations`` in a mode file: Warp reads the annotations.

from ..march.skipping import BlockMaps, no_context
from .block import OCCUPANCY_MAP
from .registry import SkipFuncs, SkipMode, register_skip


def build(cfg) -> SkipFuncs:
    return SkipFuncs(no_context)  # no lookup: the skeleton clips to maps.occ_box only


MODE = register_skip(SkipMode("box", build, BlockMaps, OCCUPANCY_MAP, code_path="occupied-box clipping"))

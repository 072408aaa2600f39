"""``skip="chebyshev"``: the chessboard distance to the nearest occupied block ("CDESS"); a ray
in a block at distance D jumps to where it leaves the cube of blocks ``b ± (D - 1)``."""

# No ``from __future__ import annotations`` in a mode file: Warp reads the annotations.

import numpy as np

from ..march.skipping import BlockMaps, distance_lookup, no_context
from ..skipmaps.distance import chebyshev_distance_device
from .registry import MapBuilder, SkipFuncs, SkipMode, register_skip


def chebyshev_reference(occupied) -> np.ndarray:
    """Brute force: min over occupied blocks of the L∞ distance, saturated at 255 (NumPy)."""
    occ = np.asarray(occupied, dtype=bool)
    out = np.full(occ.shape, 255, np.int64)
    idx = np.indices(occ.shape).reshape(3, -1).T
    for c in np.argwhere(occ):
        out = np.minimum(out, np.abs(idx - c).max(axis=1).reshape(occ.shape))
    return np.minimum(out, 255).astype(np.uint8)


#: The Chebyshev distance map, (bz, by, bx) uint8 blocks; other skip modes may reuse it.
CHEBYSHEV_MAP = MapBuilder("distance", chebyshev_distance_device, chebyshev_reference)


def build(cfg) -> SkipFuncs:
    return SkipFuncs(no_context, distance_lookup())


MODE = register_skip(SkipMode("chebyshev", build, BlockMaps, CHEBYSHEV_MAP, code_path="Chebyshev lookups"))

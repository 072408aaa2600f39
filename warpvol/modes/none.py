"""``skip="none"``: every lattice sample is taken; nothing to build or look up."""

import warp as wp

from .registry import SkipMode, register_skip


@wp.struct
class NoMaps:
    """The (unused) maps argument of a kernel that does not skip."""

    unused: int


MODE = register_skip(SkipMode("none", None, NoMaps))

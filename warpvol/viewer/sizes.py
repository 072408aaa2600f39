"""Frame-size limits of the viewer, free of trame: the command line checks ``--max-size`` with them
before anything of the viewer (or its optional dependencies) is imported."""

from __future__ import annotations

#: Largest frame edge a page may ask for, in pixels, whatever its widget size (an 8K screen).
MAX_EDGE = 8192
#: Valid ``--max-size`` / ``Viewer(max_size=)`` edges, pixels: a frame of at least 16², at most a page's largest.
MAX_SIZE_RANGE = (16, MAX_EDGE)


def check_max_size(value, name: str = "--max-size") -> None:
    """Refuse a frame edge cap outside :data:`MAX_SIZE_RANGE` (None: the default)."""
    lo, hi = MAX_SIZE_RANGE
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi):
        raise ValueError(f"{name} must be a whole number of pixels from {lo} to {hi} (the frame edge cap), "
                         f"got {value!r}")

"""When a renderer streams: the one rule :class:`~warpvol.Renderer` and :func:`~warpvol.render` ask."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..multiscale import MultiscaleVolume


def streamed_or_volume(source, who: str, **geometry):
    """What a viewer shows: a :class:`StreamedVolume` for a multiscale source that :func:`streams`,
    else :func:`~warpvol.as_volume`'s Volume."""
    if not any(v is not None for v in geometry.values()) and streams(source, None):
        return source if isinstance(source, StreamedVolume) else StreamedVolume(as_multiscale(source))
    from ..inputs import as_volume  # noqa: PLC0415

    return as_volume(source, who, **geometry)


def _is_zarr_path(source) -> bool:
    if not isinstance(source, (str, Path)):
        return False
    p = Path(source)
    return p.is_dir() and (p.suffix == ".zarr" or (p / "zarr.json").exists() or (p / ".zgroup").exists())


class StreamedVolume:
    """A :class:`~warpvol.MultiscaleVolume` standing in for a :class:`~warpvol.Volume` where only a
    sample of the values is read (transfer-function defaults, the viewer's histogram): ``data`` is
    the coarsest level, ``value_range`` level 0's from the stored brick ranges (the coarsest level's
    otherwise); everything else is the MultiscaleVolume's (level 0's geometry).

    ``memory_budget``: the pool a renderer made from it uses when given none itself (None: the
    default budget); how a command line's ``--memory-budget`` reaches the viewer's renderer."""

    def __init__(self, ms: MultiscaleVolume, memory_budget=None):
        self.multiscale = ms
        self.memory_budget = memory_budget
        coarse = ms.to_volume(len(ms.levels) - 1)
        self.data = coarse.data
        self.value_range = coarse.value_range
        if ms.has_stored_ranges(0):
            # Stale bricks (files changed since conversion) are not read here: the known ranges and
            # the coarsest level's values together.
            ranges, known = ms.known_brick_ranges(0, compute=False)
            r = ranges[known]
            if r.size and not np.all(np.isnan(r)):
                lo, hi = float(np.nanmin(r[:, 0])), float(np.nanmax(r[:, 1]))
                if not known.all():
                    lo, hi = min(lo, coarse.value_range[0]), max(hi, coarse.value_range[1])
                self.value_range = (lo, hi)

    def __getattr__(self, name):
        return getattr(self.__dict__["multiscale"], name)

    def __repr__(self) -> str:
        return f"streamed {self.multiscale!r}"


def as_multiscale(source) -> MultiscaleVolume:
    """``source`` as a MultiscaleVolume: itself, an OME-Zarr path opened, or a zarr / dask array wrapped."""
    if isinstance(source, StreamedVolume):
        return source.multiscale
    if isinstance(source, MultiscaleVolume):
        return source
    if _is_zarr_path(source):
        from ..multiscale import open_multiscale  # noqa: PLC0415

        return open_multiscale(source)
    from ..io import zarr_chunks  # noqa: PLC0415

    if zarr_chunks.is_chunked_array(source):
        raise TypeError("wrap a zarr or dask array with wv.open_multiscale(array, spacing=...) first: it needs its "
                        "geometry")
    raise TypeError(f"a streamed renderer needs a warpvol.MultiscaleVolume or an OME-Zarr path, got "
                    f"{type(source).__name__}")


def streams(source, memory_budget) -> bool:
    """True when ``source`` is rendered streamed: a ``memory_budget`` was given, or it is a
    MultiscaleVolume (or OME-Zarr path) whose level 0 does not fit in memory (:func:`~warpvol.limits.fits_in_memory`)."""
    if memory_budget is not None or isinstance(source, StreamedVolume):
        return True
    if isinstance(source, MultiscaleVolume) or _is_zarr_path(source):
        from ..limits import fits_in_memory  # noqa: PLC0415

        ms = as_multiscale(source)
        return not fits_in_memory(ms.levels[0].nbytes)
    return False

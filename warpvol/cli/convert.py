"""``warpvol convert INPUT OUT.ome.zarr``: any volume warpvol reads → OME-Zarr with a pyramid.

Registered by :mod:`warpvol.cli` through :func:`add_subparser`; the loader options are
:func:`warpvol.cli.add_loader_arguments`' own. Errors are raised for ``warpvol.cli.main`` to
print as one line. See docs/large-volumes.md.
"""

from __future__ import annotations

import argparse
import time

__all__ = ["add_subparser", "run"]


def _levels(value: str):
    if value == "auto":
        return value
    if value.isdigit() and int(value) >= 1:
        return int(value)
    raise argparse.ArgumentTypeError(f"expected 'auto' or a number of levels >= 1, got {value!r}")


def _shards(value: str):
    if value.lower() in ("auto", "none"):
        return value.lower()
    if value.isdigit() and int(value) >= 1:
        return int(value)
    raise argparse.ArgumentTypeError(f"expected 'auto', 'none' or a shard edge in voxels, got {value!r}")


def add_subparser(subparsers) -> None:
    """Add the ``convert`` command to ``warpvol``'s subparsers."""
    from .options import add_loader_arguments  # noqa: PLC0415

    c = subparsers.add_parser("convert", help="write a volume (DICOM, NIfTI, NRRD, ...) as OME-Zarr with a pyramid",
                              description="Write INPUT as an OME-Zarr image with a 2x pyramid and per-brick "
                                          "min/max, streamable by warpvol (docs/large-volumes.md).")
    c.set_defaults(func=run)
    c.add_argument("input", help="DICOM folder or volume file (anything `warpvol info` reads)")
    c.add_argument("output", help="the store to write, a folder name ending in .zarr (e.g. scan.ome.zarr)")
    c.add_argument("--levels", type=_levels, default="auto",
                   help="levels in all, or 'auto': halve until a level fits in one chunk (default)")
    c.add_argument("--chunks", type=int, default=64, metavar="N", help="chunk (brick) edge in voxels (default 64)")
    c.add_argument("--shards", type=_shards, default="auto", metavar="N|auto|none",
                   help="shard edge in voxels (0.5 only; 'auto': 4 chunks, 'none': one file per chunk)")
    c.add_argument("--ome-version", dest="ome_version", choices=("0.5", "0.4"), default="0.5",
                   help="OME-Zarr 0.5 (zarr v3, default) or 0.4 (zarr v2, for older viewers)")
    c.add_argument("--pyramid", choices=("mean", "decimate"), default="mean",
                   help="each level from the one before by 2x mean (intensities, default) or decimation (labels)")
    c.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it is a zarr store holding nothing else "
                        "(a folder with other files in it is refused, naming them)")
    c.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_loader_arguments(c)


def run(args) -> int:
    """Run ``warpvol convert``; returns the exit status."""
    from .options import load_from_args  # noqa: PLC0415
    from ..io.omezarr import require_zarr  # noqa: PLC0415
    from ..io.omezarr_write import check_target, save_ome_zarr  # noqa: PLC0415
    from ..multiscale import open_multiscale  # noqa: PLC0415

    require_zarr()  # before a long load
    check_target(args.output, args.overwrite)  # the output is checked before the input is read
    if args.chunks < 1:
        raise ValueError(f"--chunks must be >= 1 voxel, got {args.chunks}")
    shards = {"auto": "auto", "none": None}.get(args.shards, args.shards)
    if args.ome_version == "0.4" and shards == "auto":
        shards = None
    t0 = time.perf_counter()
    volume = load_from_args(args.input, args, progress=not args.no_progress)
    if not hasattr(volume, "data"):  # an OME-Zarr input: its level 0, read whole
        volume = volume.to_volume(0)
    t1 = time.perf_counter()
    path = save_ome_zarr(volume, args.output, levels=args.levels, version=args.ome_version, chunks=args.chunks,
                         shards=shards, pyramid=args.pyramid, overwrite=args.overwrite,
                         progress=not args.no_progress)
    t2 = time.perf_counter()
    ms = open_multiscale(path)
    print(f"{volume!r}")
    print(ms.describe())
    print(f"wrote {path.resolve()} (read {t1 - t0:.2f} s, wrote {t2 - t1:.2f} s)")
    return 0

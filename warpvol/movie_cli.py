"""``warpvol orbit [INPUT] -o orbit.mp4``: one turn of the camera around a volume, as a movie.

Registered by :mod:`warpvol.cli` through :func:`add_subparser`; errors are raised as
ValueError / FileNotFoundError / RuntimeError for ``warpvol.cli.main`` to print as one line.
"""

from __future__ import annotations

import argparse
import time

from .march import BLENDINGS, SKIPS
from .movie import MOVIE_FORMATS
from .transfer import PRESETS

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers) -> None:
    """Add the ``orbit`` command to ``warpvol``'s subparsers."""
    o = subparsers.add_parser("orbit", help="render one turn around a volume to an MP4 / MOV / WebM / GIF")
    o.add_argument("input", nargs="?", help="DICOM folder or volume file; the bundled CT sample when omitted")
    o.add_argument("-o", "--output", default="orbit.mp4",
                   help=f"movie to write, by suffix: {', '.join(sorted(MOVIE_FORMATS))} (default: orbit.mp4)")
    o.add_argument("--frames", type=int, default=120, help="frames in the turn (default 120)")
    o.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    o.add_argument("--size", type=int, nargs=2, metavar=("W", "H"), default=(512, 512),
                   help="frame size in pixels; even for video (default 512 512)")
    o.add_argument("--preset", choices=PRESETS, help="transfer-function preset (default: by modality)")
    o.add_argument("--blending", choices=BLENDINGS, default="composite")
    o.add_argument("--isovalue", type=float, nargs="+", help="isovalue(s) for --blending isosurface")
    o.add_argument("--elevation", type=float, default=15.0, help="degrees above the front view (default 15)")
    o.add_argument("--zoom", type=float, default=1.0)
    o.add_argument("--device", default=None, help='Warp device, e.g. "cpu" or "cuda:0" (default: Warp\'s)')
    o.add_argument("--skip", choices=("auto",) + SKIPS, default=None,
                   help="empty-space skipping (default: the renderer's)")
    o.add_argument("--shade", action=argparse.BooleanOptionalAction, default=None,
                   help="gradient shading (default: on for --blending isosurface only)")
    o.add_argument("--background", default="black", help="background colour (default: black)")
    o.add_argument("--series", default=None, help="SeriesInstanceUID (or index) when a folder holds several")
    o.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args) -> int:
    """Run ``warpvol orbit``; returns the exit status."""
    from .camera import check_orbit  # noqa: PLC0415
    from .cli import sample_path  # noqa: PLC0415  (cli imports this module)
    from .io import load  # noqa: PLC0415
    from .movie import check_movie, write_orbit  # noqa: PLC0415
    from .settings import RenderSettings  # noqa: PLC0415

    width, height = args.size
    settings = dict(width=width, height=height, blending=args.blending, isovalue=args.isovalue, shade=args.shade,
                    background=args.background, pixel="uint8")
    if args.skip is not None:
        settings["skip"] = args.skip
    # Refuse a bad output, frame count, fps, size or setting before the (possibly slow) load.
    RenderSettings.from_kwargs(**settings)
    path = check_movie(args.output, width, height, args.frames, args.fps)
    check_orbit(zoom=args.zoom, elevation=args.elevation)
    volume = load(args.input or sample_path(), series=args.series, progress=not args.no_progress)
    t0 = time.perf_counter()
    try:
        write_orbit(volume, path, args.preset, frames=args.frames, fps=args.fps, elevation=args.elevation,
                    zoom=args.zoom, device=args.device, progress=not args.no_progress, **settings)
    except OSError as e:
        if isinstance(e, FileNotFoundError):
            raise
        raise RuntimeError(f"could not write {path}: {e}") from e  # one line from main, not a traceback
    seconds = time.perf_counter() - t0
    print(f"{volume!r}")
    print(f"wrote {path.resolve()}")
    print(f"{args.frames} frames {width}x{height} at {args.fps:g} fps ({args.frames / args.fps:.2f} s of movie) in "
          f"{seconds:.2f} s, {seconds * 1e3 / args.frames:.1f} ms/frame incl. kernel build and encoding")
    return 0

"""``warpvol orbit [INPUT] -o orbit.mp4``: one turn of the camera around a volume, as a movie.

Registered by :mod:`warpvol.cli` through :func:`add_subparser`; errors are raised as
ValueError / FileNotFoundError / RuntimeError for ``warpvol.cli.main`` to print as one line.
"""

from __future__ import annotations

import argparse
import time

from ..movie import MOVIE_FORMATS, ORBIT_ELEVATION

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers) -> None:
    """Add the ``orbit`` command to ``warpvol``'s subparsers."""
    from .options import add_camera_arguments, add_loader_arguments, add_render_arguments  # noqa: PLC0415

    o = subparsers.add_parser("orbit", help="render one turn around a volume to an MP4 / MOV / WebM / GIF")
    o.add_argument("input", nargs="?", help="DICOM folder or volume file; the bundled CT sample when omitted")
    o.add_argument("-o", "--output", default="orbit.mp4",
                   help=f"movie to write, by suffix: {', '.join(sorted(MOVIE_FORMATS))} (default: orbit.mp4)")
    o.add_argument("--frames", type=int, default=120, help="frames in the turn (default 120)")
    o.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    o.add_argument("--no-progress", action="store_true", help="no progress bars")
    o.add_argument("--scheduler", metavar="ADDRESS",
                   help="render on a Dask cluster: its scheduler's address (tcp://host:8786) or scheduler file "
                        "(.json); needs warpvol[distributed] (docs/distributed.md)")
    add_render_arguments(o, size_help="; even for video")
    add_camera_arguments(o, elevation_default=ORBIT_ELEVATION)
    add_loader_arguments(o)


#: Seconds ``--scheduler`` waits to connect. Dask's default (30 s) is for a scheduler still starting;
#: one that runs answers in milliseconds, so an unreachable address is said in seconds, not half a minute.
CONNECT_TIMEOUT_S = 5.0

_START_ONE = ("start one with `dask scheduler` (it prints its address, tcp://HOST:8786) and workers with "
              "`dask worker tcp://HOST:8786`, or pass the .json that `dask scheduler --scheduler-file` writes "
              "(docs/distributed.md)")


def _client(address: str):
    """A ``distributed.Client`` for ``--scheduler``: a scheduler file (.json) or an address."""
    import os  # noqa: PLC0415

    try:
        from distributed import Client  # noqa: PLC0415
    except ImportError:
        raise RuntimeError("--scheduler needs Dask distributed: pip install 'warpvol[distributed]'") from None
    is_file = address.endswith(".json") or os.path.isfile(address)
    if is_file and not os.path.isfile(address):
        raise FileNotFoundError(f"scheduler file {address!r} does not exist (dask-jobqueue and `dask scheduler "
                                "--scheduler-file` write it once the scheduler runs)")
    where = f"the Dask scheduler named in {address}" if is_file else f"a Dask scheduler at {address}"
    try:
        if is_file:
            return Client(scheduler_file=address, timeout=CONNECT_TIMEOUT_S)
        return Client(address, timeout=CONNECT_TIMEOUT_S)
    except OSError as e:  # refused, unreachable, timed out
        raise RuntimeError(f"cannot reach {where} within {CONNECT_TIMEOUT_S:g} s ({e}); {_START_ONE}") from e
    except ValueError as e:  # Dask's own words for an address it cannot parse
        raise RuntimeError(f"--scheduler {address!r} is not a Dask scheduler address ({e}); give tcp://HOST:8786 "
                           "or a scheduler file (.json)") from e
    except Exception as e:  # something answered, but not as a scheduler does (its reply did not decode)
        raise RuntimeError(f"what answered at {address} is not a Dask scheduler ({type(e).__name__} reading its "
                           f"reply); check the host and port (a scheduler listens on 8786 by default); "
                           f"{_START_ONE}") from e


def run(args) -> int:
    """Run ``warpvol orbit``; returns the exit status."""
    from .options import (  # noqa: PLC0415
        camera_from_args,
        check_stream_input,
        load_from_args,
        settings_from_args,
        streamed_from_args,
    )
    from ..inputs import sample_path  # noqa: PLC0415
    from ..io import is_zarr_path  # noqa: PLC0415
    from ..movie import check_movie, write_orbit  # noqa: PLC0415
    from ..transfer import PRESETS  # noqa: PLC0415

    # Refuse a bad output, frame count, fps, size, setting or angle before the (possibly slow) load.
    settings = settings_from_args(args, pixel="uint8")
    angles = camera_from_args(args)
    width, height = settings.width, settings.height
    path = check_movie(args.output, width, height, args.frames, args.fps)
    check_stream_input(args.input, args)
    if args.scheduler and (args.memory_budget is not None):
        raise ValueError("--memory-budget streams a store on this machine; --scheduler renders on a Dask cluster "
                         "(slabs in memory): give one of them")
    if args.scheduler and args.preset is None and args.input and is_zarr_path(args.input):
        raise ValueError(f"warpvol orbit {args.input} --scheduler needs --preset for a store: the default transfer "
                         "function would read the whole store on this machine first; e.g. --preset ct-bone "
                         f"(choices: {', '.join(PRESETS)})")
    # Connect before the (possibly slow) load: an unreachable scheduler is said at once.
    client = _client(args.scheduler) if args.scheduler else None
    try:
        volume = load_from_args(args.input or sample_path(), args, progress=not args.no_progress)
        if client is None:
            volume = streamed_from_args(volume, args)  # --memory-budget, --lod-factor on a store: streamed
    except BaseException:
        if client is not None:
            client.close()
        raise
    t0 = time.perf_counter()
    try:
        write_orbit(volume, path, args.preset, frames=args.frames, fps=args.fps, device=args.device,
                    progress=not args.no_progress, settings=settings, client=client, **angles)
    except OSError as e:
        if isinstance(e, FileNotFoundError):
            raise
        raise RuntimeError(f"could not write {path}: {e}") from e  # one line from main, not a traceback
    finally:
        if client is not None:
            client.close()
    seconds = time.perf_counter() - t0
    print(f"{volume!r}")
    print(f"wrote {path.resolve()}")
    print(f"{args.frames} frames {width}x{height} at {args.fps:g} fps ({args.frames / args.fps:.2f} s of movie) in "
          f"{seconds:.2f} s, {seconds * 1e3 / args.frames:.1f} ms/frame incl. kernel build and encoding")
    return 0

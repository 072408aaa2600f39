"""The command-line options that several commands share, and the one way each reaches its place.

``warpvol render``, ``orbit`` and ``view`` take the same loader options (:func:`add_loader_arguments`
→ :func:`load_from_args` → :func:`warpvol.io.load`), the same render options
(:func:`add_render_arguments` → :func:`settings_from_args` → :class:`~warpvol.RenderSettings`),
the same camera options (:func:`add_camera_arguments` → :func:`camera_from_args` →
:meth:`~warpvol.Camera.orbit`) and the same streaming options (``--memory-budget``, ``--lod-factor``
→ :func:`streamed_from_args`: an OME-Zarr store streams when either is given). Every render and
camera option defaults to None, "not given": the library's own defaults decide
(``RenderSettings()``, ``Camera.orbit``), so no default is written twice.
tests/test_cli_options.py walks every option of every command to where it must land.
"""

from __future__ import annotations

import argparse

from ..modes import BLENDINGS, INTERPOLATIONS, SKIPS
from ..transfer import PRESETS

#: Render options: (flag, RenderSettings field). ``--size`` gives width and height.
RENDER_FIELDS = {"--blending": "blending", "--isovalue": "isovalue", "--step": "step",
                 "--interpolation": "interpolation", "--skip": "skip", "--shade": "shade",
                 "--background": "background", "--size": ("width", "height"), "--lod-factor": "lod_factor",
                 "--clip-plane": "clip_planes", "--crop": "crop_box"}
#: Camera options: (flag, Camera.orbit keyword).
CAMERA_FIELDS = {"--azimuth": "azimuth", "--elevation": "elevation", "--zoom": "zoom"}


def _series(value: str):
    """An all-digit ``--series`` is an index into the listed series; anything else a UID."""
    return int(value) if value.isdigit() else value


def _resample(value: str):
    if value.lower() in ("true", "yes", "auto"):
        return True
    try:
        mm = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a z spacing in mm (or nothing), got {value!r}") from None
    if not (mm > 0 and mm != float("inf")):
        raise argparse.ArgumentTypeError(f"the z spacing must be a finite number > 0 mm, got {value!r}")
    return mm


def add_loader_arguments(parser: argparse.ArgumentParser) -> None:
    """Options that reach :func:`warpvol.io.load` (series, resampling, raw/.npy geometry)."""
    g = parser.add_argument_group("loading")
    g.add_argument("--series", type=_series, default=None, metavar="UID|INDEX",
                   help="SeriesInstanceUID, or index (all digits) into the list, when a DICOM folder holds several")
    g.add_argument("--resample", type=_resample, nargs="?", const=True, default=False, metavar="MM",
                   help="resample an irregular DICOM stack (gantry tilt, uneven gaps) onto a regular grid; "
                        "MM is the z spacing (default: the smallest gap). Put it after INPUT or give MM")
    g.add_argument("--shape", type=int, nargs=3, metavar=("NZ", "NY", "NX"), help="array shape of a raw file")
    g.add_argument("--dtype", help='NumPy dtype of a raw file, e.g. uint8 or "<i2"')
    g.add_argument("--spacing", type=float, nargs=3, metavar=("SX", "SY", "SZ"),
                   help="voxel spacing in mm of a raw, .npy or .npz file (default 1 1 1)")
    g.add_argument("--origin", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="world position in mm of the first voxel of a raw, .npy or .npz file (default 0 0 0)")


def load_from_args(path, args, *, progress: bool):
    """Load ``path`` with the loader options in ``args`` (those :func:`add_loader_arguments` adds)."""
    from ..io import load  # noqa: PLC0415  (heavy imports only when a command runs)

    kwargs = {name: getattr(args, name) for name in ("shape", "dtype", "spacing", "origin")}
    kwargs = {name: value for name, value in kwargs.items() if value is not None}
    return load(path, series=args.series, resample=args.resample, progress=progress, **kwargs)


def _budget(value: str) -> int:
    from ..streaming.pool import parse_bytes  # noqa: PLC0415

    try:
        return parse_bytes(value, "--memory-budget")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_render_arguments(parser: argparse.ArgumentParser, *, size: bool = True, size_help: str = "") -> None:
    """The transfer function, the device and every :class:`RenderSettings` option; ``size=False``
    for a command whose frame size is decided elsewhere (the viewer's page)."""
    from ..settings import RenderSettings  # noqa: PLC0415
    from ..streaming.budget import DEFAULT_BUDGET  # noqa: PLC0415

    d = RenderSettings()
    g = parser.add_argument_group("rendering")
    g.add_argument("--preset", choices=PRESETS, help="transfer-function preset (default: chosen from the data)")
    g.add_argument("--device", default=None, help='Warp device, e.g. "cpu" or "cuda:0" (default: Warp\'s)')
    if size:
        g.add_argument("--size", type=int, nargs=2, metavar=("W", "H"), default=None,
                       help=f"image size in pixels (default {d.width} {d.height}){size_help}")
    g.add_argument("--blending", choices=BLENDINGS, default=None, help=f"(default {d.blending})")
    g.add_argument("--isovalue", type=float, nargs="+", help="isovalue(s) for --blending isosurface, data units")
    g.add_argument("--step", type=float, default=None, help="sample step in mm (default: half the smallest spacing)")
    g.add_argument("--interpolation", choices=INTERPOLATIONS, default=None, help=f"(default {d.interpolation})")
    g.add_argument("--skip", choices=("auto",) + SKIPS, default=None,
                   help=f"empty-space skipping (default {d.skip}: the blending's measured choice)")
    g.add_argument("--shade", action=argparse.BooleanOptionalAction, default=None,
                   help="gradient shading (default: on for --blending isosurface only)")
    g.add_argument("--background", default=None, help="background colour, a name or #rrggbb (default black)")
    g.add_argument("--lod-factor", type=float, default=None, metavar="F",
                   help=f"OME-Zarr stores: draw each sample from the coarsest level whose voxels are at most F "
                        f"pixel footprints, 0 = full resolution (default {d.lod_factor:g}); given, the store "
                        "streams even when it fits in memory")
    g.add_argument("--memory-budget", type=_budget, default=None, metavar="SIZE",
                   help=f"OME-Zarr stores: stream through a brick pool of SIZE, e.g. '2 GiB' or '512MB', even when "
                        f"the store fits in memory (default: a store streams only when level 0 does not fit, "
                        f"through {DEFAULT_BUDGET})")
    g.add_argument("--clip-plane", type=float, nargs=6, action="append", default=None,
                   metavar=("PX", "PY", "PZ", "NX", "NY", "NZ"),
                   help="keep the side of the plane through P (world mm) that the normal N points into; "
                        "repeat for up to 6 planes")
    g.add_argument("--crop", type=float, nargs=6, default=None, metavar=("XMIN", "XMAX", "YMIN", "YMAX", "ZMIN", "ZMAX"),
                   help="draw only what lies inside these world bounds, mm")


def settings_from_args(args, **fixed):
    """The :class:`RenderSettings` of the options given (the library's defaults for the rest),
    with ``fixed`` fields set by the command (e.g. ``pixel="uint8"``); checked before any loading."""
    from ..settings import RenderSettings  # noqa: PLC0415

    given = {}
    for flag, name in RENDER_FIELDS.items():
        value = getattr(args, flag[2:].replace("-", "_"), None)
        if value is None:
            continue
        if isinstance(name, tuple):
            given.update(zip(name, value))
        elif name == "clip_planes":  # PX PY PZ NX NY NZ per flag
            given[name] = [(v[:3], v[3:]) for v in value]
        else:
            given[name] = value  # a background name or #rrggbb: RenderSettings reads it
    return RenderSettings.from_kwargs(**given, **fixed)


def check_stream_input(path, args) -> None:
    """Refuse ``--memory-budget`` for an input that is not an OME-Zarr store before it is loaded."""
    from ..io import is_zarr_path  # noqa: PLC0415

    if getattr(args, "memory_budget", None) is not None and path is not None and not is_zarr_path(path):
        raise ValueError(f"--memory-budget streams OME-Zarr stores, and {str(path)!r} is not one: drop the option (it "
                         "is rendered in memory), or convert it first (warpvol convert INPUT OUT.ome.zarr)")


def streamed_from_args(volume, args):
    """``volume`` to render, as ``--memory-budget`` and ``--lod-factor`` say: an OME-Zarr store
    (a :class:`~warpvol.MultiscaleVolume`) given either streams, with that budget (else the default
    one), whether or not it fits in memory; anything else is returned as it is, and refused with
    ``--memory-budget`` (only a store can stream)."""
    from ..multiscale import MultiscaleVolume  # noqa: PLC0415
    from ..streaming.dispatch import StreamedVolume  # noqa: PLC0415

    budget = getattr(args, "memory_budget", None)
    if isinstance(volume, (MultiscaleVolume, StreamedVolume)):
        if budget is None and getattr(args, "lod_factor", None) is None:
            return volume  # streamed only when level 0 does not fit (the library's rule)
        given = [f for f, on in (("--labels", getattr(args, "labels", None)),
                                 ("--as-labels", getattr(args, "as_labels", False))) if on]
        if given:
            raise ValueError(f"{' and '.join(given)} cannot be drawn over a streamed store yet (label maps are not "
                             "streamed): drop --memory-budget and --lod-factor to render the store in memory")
        ms = volume.multiscale if isinstance(volume, StreamedVolume) else volume
        return StreamedVolume(ms, memory_budget=budget)
    if budget is not None:
        raise ValueError(f"--memory-budget streams OME-Zarr stores, and {volume!r} is not one: drop the option (it "
                         "is rendered in memory), or convert it first (warpvol convert INPUT OUT.ome.zarr)")
    return volume


def add_camera_arguments(parser: argparse.ArgumentParser, *, elevation_default: float | None = None) -> None:
    """The start camera, as :meth:`Camera.orbit` takes it (degrees; zoom > 1 comes closer)."""
    g = parser.add_argument_group("camera")
    g.add_argument("--azimuth", type=float, default=None, help="degrees about the up axis (default 0: the front)")
    e = "0" if elevation_default is None else f"{elevation_default:g}"
    g.add_argument("--elevation", type=float, default=elevation_default, help=f"degrees above the front (default {e})")
    g.add_argument("--zoom", type=float, default=None, help="> 1 comes closer (default 1)")


def camera_from_args(args) -> dict:
    """The :meth:`Camera.orbit` keywords of the camera options given, checked (before loading)."""
    from ..camera import check_orbit  # noqa: PLC0415

    kw = {name: getattr(args, flag[2:]) for flag, name in CAMERA_FIELDS.items() if getattr(args, flag[2:]) is not None}
    check_orbit(**kw)
    return kw

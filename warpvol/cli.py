"""Command line: ``warpvol render [INPUT]`` and ``warpvol info PATH``.

Every subcommand is a subparser of :func:`_parser` with ``func`` set to the function that runs
it; subcommands that read a volume take the loader options of :func:`add_loader_arguments` and
read it with :func:`load_from_args`. Errors print one line, ``warpvol: error: ...``, to stderr
and exit with status 2 (no traceback); Ctrl-C prints ``warpvol: interrupted`` and exits with
status 130, as a shell reports SIGINT.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from . import convert_cli, movie_cli
from .inputs import sample_path  # noqa: F401  (warpvol.cli.sample_path: the name examples used before 0.3)
from .march import BLENDINGS, INTERPOLATIONS, SKIPS
from .transfer import PRESETS


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line, like every other error here."""

    def error(self, message):
        self.exit(2, f"warpvol: error: {message} (see {self.prog} --help)\n")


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
    from .io import load  # noqa: PLC0415  (heavy imports only when a command runs)

    kwargs = {name: getattr(args, name) for name in ("shape", "dtype", "spacing", "origin")}
    kwargs = {name: value for name, value in kwargs.items() if value is not None}
    return load(path, series=args.series, resample=args.resample, progress=progress, **kwargs)


def _parser() -> argparse.ArgumentParser:
    from . import __version__  # noqa: PLC0415

    p = _Parser(prog="warpvol", description="GPU volume ray casting with NVIDIA Warp.")
    p.add_argument("--version", action="version", version=f"warpvol {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render a volume to a PNG")
    r.set_defaults(func=_render)
    r.add_argument("input", nargs="?", help="DICOM folder or volume file; the bundled CT sample when omitted")
    r.add_argument("-o", "--output", default="warpvol.png", help="PNG to write (default: warpvol.png)")
    r.add_argument("--preset", choices=PRESETS, help="transfer-function preset (default: by modality)")
    r.add_argument("--blending", choices=BLENDINGS, default="composite")
    r.add_argument("--isovalue", type=float, nargs="+", help="isovalue(s) for --blending isosurface")
    r.add_argument("--azimuth", type=float, default=0.0, help="degrees about the up axis (default 0: front)")
    r.add_argument("--elevation", type=float, default=0.0, help="degrees above the front view")
    r.add_argument("--zoom", type=float, default=1.0)
    r.add_argument("--size", type=int, nargs=2, metavar=("W", "H"), default=(512, 512))
    r.add_argument("--device", default=None, help='Warp device, e.g. "cpu" or "cuda:0" (default: Warp\'s)')
    r.add_argument("--step", type=float, default=None, help="sample step in mm (default: half the smallest spacing)")
    r.add_argument("--interpolation", choices=INTERPOLATIONS, default="texture")
    r.add_argument("--skip", choices=("auto",) + SKIPS, default=None, help="empty-space skipping (default: the renderer's)")
    r.add_argument("--shade", action=argparse.BooleanOptionalAction, default=None,
                   help="gradient shading (default: on for --blending isosurface only)")
    r.add_argument("--background", default="black", help="background colour (default: black)")
    add_loader_arguments(r)

    i = sub.add_parser("info", help="describe a volume: dims, spacing, dtype, value range, modality, series")
    i.set_defaults(func=_info)
    i.add_argument("path", help="DICOM folder or volume file")
    add_loader_arguments(i)

    movie_cli.add_subparser(sub)
    sub.choices["orbit"].set_defaults(func=movie_cli.run)
    convert_cli.add_subparser(sub)
    from .viewer import cli as view_cli  # noqa: PLC0415  (trame is imported only when `view` runs)

    view_cli.add_subparser(sub)
    sub.choices["view"].set_defaults(func=view_cli.run)
    for command in sub.choices.values():  # quiet by default; the details on request (warpvol/log.py)
        command.add_argument("-v", "--verbose", action="store_true",
                             help="log details to stderr: the transfer function chosen and why, the device, "
                                  "Warp's start-up and kernel loads")
    return p


def check_output(path) -> Path:
    """Check a PNG output path before any work: ``.png`` suffix, existing writable folder."""
    out = Path(path)
    if out.suffix.lower() != ".png":
        raise ValueError(f"-o/--output {str(path)!r} must end in .png (warpvol writes PNG images)")
    if out.is_dir():
        raise ValueError(f"-o/--output {str(path)!r} is a folder; give a file name ending in .png")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"-o/--output {str(path)!r}: the folder {str(parent)!r} does not exist; create it first")
    if not os.access(parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise ValueError(f"-o/--output {str(path)!r}: no permission to write there; choose another path")
    return out


def _render(args) -> int:
    output = check_output(args.output)  # before minutes of loading and rendering
    from .camera import Camera, check_orbit  # noqa: PLC0415
    from .settings import RenderSettings  # noqa: PLC0415

    width, height = args.size
    frame = dict(width=width, height=height, blending=args.blending, step=args.step, shade=args.shade,
                 isovalue=args.isovalue, interpolation=args.interpolation)
    if args.skip is not None:
        frame["skip"] = args.skip
    # Every setting, the colour and the camera angles are checked before the volume is read.
    settings = RenderSettings.from_kwargs(background=args.background, **frame)
    check_orbit(azimuth=args.azimuth, elevation=args.elevation, zoom=args.zoom)

    import warp as wp  # noqa: PLC0415

    from .image import save_png  # noqa: PLC0415
    from .renderer import Renderer  # noqa: PLC0415

    volume = load_from_args(args.input or sample_path(), args, progress=True)
    renderer = Renderer(volume, args.preset, device=args.device, settings=settings)
    camera = Camera.orbit(volume, azimuth=args.azimuth, elevation=args.elevation, zoom=args.zoom)
    renderer.render(camera)  # first frame builds the kernel
    wp.synchronize_device(renderer.device)
    t0 = time.perf_counter()
    image = renderer.render(camera)
    ms = (time.perf_counter() - t0) * 1e3
    path = save_png(output, image, background=settings.background)
    print(f"{volume!r}")
    print(f"wrote {path.resolve()}")
    print(f"frame time: {ms:.2f} ms ({width}x{height}, {args.blending}, tf {renderer.tf.name}, "
          f"device {renderer.device}, incl. copy to host)")
    return 0


def _info(args) -> int:
    print(load_from_args(args.path, args, progress=False).describe())
    return 0


def _one_line(exc: BaseException) -> str:
    text = " ".join(line.strip() for line in str(exc).splitlines() if line.strip()) or "(no message)"
    known = isinstance(exc, (ValueError, FileNotFoundError, RuntimeError, TypeError, OSError))
    return text if known else f"{type(exc).__name__}: {text}"


def main(argv=None) -> int:
    """Run the command line; returns the exit status (0 on success, 2 on any error, 130 on Ctrl-C)."""
    try:
        try:
            args = _parser().parse_args(argv)
        except SystemExit as exc:  # --help, --version and usage errors (already printed)
            return exc.code if isinstance(exc.code, int) else 2
        if args.verbose:
            from .log import verbose  # noqa: PLC0415

            verbose()
        return args.func(args)
    except KeyboardInterrupt:  # Ctrl-C: one line and the shell's status for SIGINT, no traceback
        print("warpvol: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # every failure is one line, never a traceback
        print(f"warpvol: error: {_one_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

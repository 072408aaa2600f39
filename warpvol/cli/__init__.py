"""Command line: ``warpvol render [INPUT]``, ``info PATH``, ``orbit``, ``view`` (and ``convert``).

Every subcommand is a subparser of :func:`_parser` with ``func`` set to the function that runs
it; the options several commands share, and where each lands, are in :mod:`warpvol.cli.options`
(loader, render settings, start camera). Errors print one line, ``warpvol: error: ...``, to stderr
and exit with status 2 (no traceback); Ctrl-C prints ``warpvol: interrupted`` and exits with
status 130, as a shell reports SIGINT.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from pathlib import Path

from . import convert, movie
from .labels import add_label_arguments, label_scene
from .options import (  # noqa: F401  (warpvol.cli.add_loader_arguments / load_from_args: older names)
    add_camera_arguments,
    add_loader_arguments,
    add_render_arguments,
    camera_from_args,
    check_stream_input,
    load_from_args,
    settings_from_args,
    streamed_from_args,
)
from ..inputs import sample_path  # noqa: F401  (warpvol.cli.sample_path: the name examples used before 0.3)


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line, like every other error here, and reads
    every negative number as a value (``--crop -1e6 ...``)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # Python 3.11's argparse takes only -12 and -1.5 for numbers: -1e6, -1E+3 and -inf looked like
        # options ("expected 6 arguments"). Python 3.13 reads "-digit" and "-.digit" as numbers; so
        # do we (no option here starts with a digit), and -inf / -nan, which the settings then refuse by name.
        self._negative_number_matcher = re.compile(r"^-\.?\d|^-(inf|infinity|nan)$", re.IGNORECASE)

    def error(self, message):
        self.exit(2, f"warpvol: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    from .. import __version__  # noqa: PLC0415

    p = _Parser(prog="warpvol", description="GPU volume ray casting with NVIDIA Warp.")
    p.add_argument("--version", action="version", version=f"warpvol {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render a volume to a PNG")
    r.set_defaults(func=_render)
    r.add_argument("input", nargs="?", help="DICOM folder or volume file; the bundled CT sample when omitted")
    r.add_argument("-o", "--output", default="warpvol.png", help="PNG to write (default: warpvol.png)")
    add_label_arguments(r)
    add_render_arguments(r)
    add_camera_arguments(r)
    add_loader_arguments(r)

    i = sub.add_parser("info", help="describe a volume: dims, spacing, dtype, value range, modality, series")
    i.set_defaults(func=_info)
    i.add_argument("path", help="DICOM folder or volume file")
    add_loader_arguments(i)

    movie.add_subparser(sub)
    sub.choices["orbit"].set_defaults(func=movie.run)
    convert.add_subparser(sub)
    from . import view as view_cli  # noqa: PLC0415  (trame is imported only when `view` runs)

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
    # Every setting, the colour and the camera angles are checked before the volume is read.
    settings = settings_from_args(args)
    angles = camera_from_args(args)

    import warp as wp  # noqa: PLC0415

    from ..camera import Camera  # noqa: PLC0415
    from ..image import save_png  # noqa: PLC0415
    from ..renderer import Renderer  # noqa: PLC0415

    check_stream_input(args.input, args)
    volume = load_from_args(args.input or sample_path(), args, progress=True)
    volume = streamed_from_args(volume, args)  # --memory-budget, --lod-factor on a store: streamed
    scene, extra = label_scene(volume, args)  # --labels, --as-labels, --label-colors
    renderer = Renderer(scene, args.preset, device=args.device, settings=settings, **extra)
    camera = Camera.orbit(volume, **angles)
    renderer.render(camera)  # first frame builds the kernel
    wp.synchronize_device(renderer.device)
    t0 = time.perf_counter()
    image = renderer.render(camera)
    ms = (time.perf_counter() - t0) * 1e3
    path = save_png(output, image, background=settings.background)
    print(f"{volume!r}")
    print(f"wrote {path.resolve()}")
    print(f"frame time: {ms:.2f} ms ({settings.width}x{settings.height}, {settings.blending}, tf {renderer.tf.name}, "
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
            from ..log import verbose  # noqa: PLC0415

            verbose()
        return args.func(args)
    except KeyboardInterrupt:  # Ctrl-C: one line and the shell's status for SIGINT, no traceback
        print("warpvol: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # every failure is one line, never a traceback
        print(f"warpvol: error: {_one_line(exc)}", file=sys.stderr)
        return 2

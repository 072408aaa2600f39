"""Command line: ``warpvol render [INPUT]`` and ``warpvol info PATH``."""

from __future__ import annotations

import argparse
import sys
import time
from importlib import resources
from pathlib import Path

from .march import BLENDINGS, INTERPOLATIONS, SKIPS
from .transfer import PRESETS


def sample_path() -> Path:
    """The bundled CT head phantom (128×128×28 DICOM series, BSD-2; see its LICENSE)."""
    return Path(str(resources.files("warpvol") / "data" / "ct_head_phantom_128px"))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="warpvol", description="GPU volume ray casting with NVIDIA Warp.")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render a volume to a PNG")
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
    r.add_argument("--shade", action="store_true", help="gradient shading")
    r.add_argument("--background", default="black", help="background colour (default: black)")
    r.add_argument("--series", default=None, help="SeriesInstanceUID (or index) when a folder holds several")

    from .viewer.cli import add_subparser as add_view  # noqa: PLC0415  (trame imported only by `view`)
    add_view(sub)
    i = sub.add_parser("info", help="describe a volume: dims, spacing, dtype, value range, modality, series")
    i.add_argument("path")
    return p


def _render(args) -> int:
    import warp as wp  # noqa: PLC0415

    from .camera import Camera  # noqa: PLC0415
    from .image import save_png  # noqa: PLC0415
    from .io import load  # noqa: PLC0415
    from .renderer import Renderer  # noqa: PLC0415

    wp.config.log_level = wp.LOG_WARNING
    source = args.input or sample_path()
    volume = load(source, series=args.series, progress=True)
    kwargs = {} if args.skip is None else {"skip": args.skip}
    renderer = Renderer(volume, args.preset, device=args.device, interpolation=args.interpolation, **kwargs)
    camera = Camera.orbit(volume, azimuth=args.azimuth, elevation=args.elevation, zoom=args.zoom)
    width, height = args.size
    frame = dict(width=width, height=height, blending=args.blending, step=args.step, shade=args.shade,
                 isovalue=args.isovalue)
    renderer.render(camera, **frame)  # first frame builds the kernel
    wp.synchronize_device(renderer.device)
    t0 = time.perf_counter()
    image = renderer.render(camera, **frame)
    ms = (time.perf_counter() - t0) * 1e3
    path = save_png(args.output, image, background=args.background)
    print(f"{volume!r}")
    print(f"wrote {path.resolve()}")
    print(f"frame time: {ms:.2f} ms ({width}x{height}, {args.blending}, tf {renderer.tf.name}, "
          f"device {renderer.device}, incl. copy to host)")
    return 0


def _info(args) -> int:
    from .io import describe, load  # noqa: PLC0415

    print(describe(load(args.path, progress=False)))
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "view":
            return __import__("warpvol.viewer.cli", fromlist=["run"]).run(args)
        return _render(args) if args.command == "render" else _info(args)
    except (ValueError, FileNotFoundError, RuntimeError, TypeError) as e:
        print(f"warpvol: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

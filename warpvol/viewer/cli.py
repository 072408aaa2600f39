"""``warpvol view [INPUT]``: serve the viewer on 127.0.0.1 and open a browser."""

from __future__ import annotations

import socket
import webbrowser

from ..march import BLENDINGS
from ..transfer import PRESETS


def add_subparser(subparsers) -> None:
    v = subparsers.add_parser("view", help="explore a volume in the browser (interactive viewer)")
    v.add_argument("input", nargs="?", help="DICOM folder or volume file; the bundled CT sample when omitted")
    v.add_argument("--port", type=int, default=0, help="port to serve on (default: a free one)")
    v.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (default 127.0.0.1; 0.0.0.0 opens it to the network)")
    v.add_argument("--no-browser", action="store_true", help="print the URL but do not open a browser")
    v.add_argument("--device", default=None, help='Warp device, e.g. "cpu" or "cuda:0" (default: Warp\'s)')
    v.add_argument("--preset", choices=PRESETS, help="transfer-function preset (default: by modality)")
    v.add_argument("--blending", choices=BLENDINGS, default=None)
    v.add_argument("--max-size", type=int, default=None,
                   help="cap the frame at this many pixels squared (default: 1024 on a GPU, 256 on the CPU)")
    v.add_argument("--lossless", action="store_true",
                   help="send frames at rest as PNG (default: JPEG quality 95, which is faster at 1024²)")
    from ..cli import add_loader_arguments  # noqa: PLC0415  (the same loader options as render and info)

    add_loader_arguments(v)


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def run(args) -> int:
    import importlib.util  # noqa: PLC0415
    import sys  # noqa: PLC0415

    missing = [m for m in ("trame", "trame_rca", "trame_vuetify", "trame_color_opacity_editor", "simplejpeg")
               if importlib.util.find_spec(m) is None]
    if missing:
        print(f"warpvol view needs the viewer extra ({', '.join(missing)} missing): pip install 'warpvol[viewer]'",
              file=sys.stderr)
        return 2
    import warp as wp  # noqa: PLC0415

    from ..cli import load_from_args, sample_path  # noqa: PLC0415
    from . import Viewer  # noqa: PLC0415

    wp.config.log_level = wp.LOG_WARNING
    volume = load_from_args(args.input or sample_path(), args, progress=True)
    viewer = Viewer(volume, args.preset, device=args.device, max_size=args.max_size,
                    still_format="png" if args.lossless else "jpeg")
    if args.max_size is None:  # the device is only known once the renderer exists
        cpu = viewer.session.renderer.device.is_cpu
        viewer.app.adapter.max_pixel_count = (256 if cpu else 1024) ** 2
    if args.blending:
        viewer.update(blending=args.blending)
    port = args.port or free_port(args.host)
    url = f"http://{args.host}:{port}/"
    info = f"({volume!r}, device {viewer.session.renderer.device}); Ctrl+C stops it"
    # Printed once the server listens: scripts (and the browser test) wait for this line.
    viewer.server.controller.on_server_ready.add(lambda **_: print(f"warpvol viewer: {url}  {info}", flush=True))
    if not args.no_browser:
        viewer.server.controller.on_server_ready.add(lambda **_: webbrowser.open(url))
    viewer.serve(port=port, host=args.host, open_browser=False, block=True)
    return 0

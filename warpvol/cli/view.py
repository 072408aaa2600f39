"""``warpvol view [INPUT]``: serve the viewer on 127.0.0.1 and open a browser (the URL carries
the server's access token)."""

from __future__ import annotations

from .labels import add_label_arguments, label_scene
from ..viewer.address import check_listen, free_port
from ..viewer.sizes import MAX_SIZE_RANGE, check_max_size  # trame-free: `warpvol render` builds this parser too


def add_subparser(subparsers) -> None:
    v = subparsers.add_parser("view", help="explore a volume in the browser (interactive viewer)")
    v.add_argument("input", nargs="?", help="DICOM folder or volume file; the bundled CT sample when omitted")
    v.add_argument("--port", type=int, default=0, help="port to serve on (default: a free one)")
    v.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (default 127.0.0.1; 0.0.0.0 opens it to the network, "
                        "to anyone with the printed URL: prefer an ssh tunnel)")
    v.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                   help="also let pages from ORIGIN (e.g. https://proxy.example:8443) connect, for a reverse "
                        "proxy; may be repeated")
    v.add_argument("--allow-open", metavar="FOLDER", default=None,
                   help="let the page open scans under FOLDER (default: the page opens no files)")
    v.add_argument("--no-browser", action="store_true", help="print the URL but do not open a browser")
    add_label_arguments(v)
    v.add_argument("--max-size", type=int, default=None,
                   help=f"cap frames while moving (and the first still frame) at this many pixels squared, "
                        f"{MAX_SIZE_RANGE[0]} to {MAX_SIZE_RANGE[1]} (default: 1024 on a GPU, 256 on the CPU); "
                        "frames at rest reach the widget's resolution")
    v.add_argument("--lossless", action="store_true",
                   help="send frames at rest as PNG (default: JPEG quality 95, which is faster at 1024²)")
    from .options import add_camera_arguments, add_loader_arguments, add_render_arguments  # noqa: PLC0415

    add_render_arguments(v, size=False)  # the page decides the frame size
    add_camera_arguments(v)
    add_loader_arguments(v)


def _say_compiles() -> None:
    """The viewer's "compiling …" notes on stderr, so a first-use pause is explained here too."""
    import logging  # noqa: PLC0415

    log = logging.getLogger("warpvol.viewer")
    if not log.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("warpvol viewer: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False


def run(args) -> int:
    import importlib.util  # noqa: PLC0415
    import sys  # noqa: PLC0415

    missing = [m for m in ("trame", "trame_rca", "trame_vuetify", "trame_color_opacity_editor", "simplejpeg")
               if importlib.util.find_spec(m) is None]
    if missing:
        print(f"warpvol view needs the viewer extra ({', '.join(missing)} missing): pip install 'warpvol[viewer]'",
              file=sys.stderr)
        return 2
    from ..inputs import sample_path  # noqa: PLC0415
    from ..viewer import Viewer  # noqa: PLC0415

    from ..viewer.access import Access  # noqa: PLC0415

    from ..camera import Camera  # noqa: PLC0415
    from .options import (  # noqa: PLC0415
        camera_from_args,
        check_stream_input,
        load_from_args,
        settings_from_args,
        streamed_from_args,
    )

    try:  # access options, address, settings and angles are checked before the scan is read
        Access(allow_origins=tuple(args.allow_origin), allow_open=args.allow_open)
        check_max_size(args.max_size)
        check_listen(args.host, args.port)
        check_stream_input(args.input, args)
    except ValueError as exc:
        print(f"warpvol: error: {exc}", file=sys.stderr)
        return 2
    settings = settings_from_args(args)
    angles = camera_from_args(args)
    volume = load_from_args(args.input or sample_path(), args, progress=True)
    volume = streamed_from_args(volume, args)  # --memory-budget, --lod-factor on a store: streamed
    scene, extra = label_scene(volume, args)  # --labels, --as-labels, --label-colors
    viewer = Viewer(scene, args.preset, device=args.device, max_size=args.max_size,
                    still_format="png" if args.lossless else "jpeg", allow_open=args.allow_open,
                    allow_origins=args.allow_origin, settings=settings, **extra)
    if angles:
        viewer.camera = Camera.orbit(volume, **angles)
    return _serve(viewer, args)


def _serve(viewer, args) -> int:
    """Serve ``viewer`` as the options say; prints the URL (with its token) once it listens."""
    if args.max_size is None:  # the device is only known once the renderer exists
        viewer.app.max_size = 256 if viewer.session.renderer.device.is_cpu else 1024
    _say_compiles()
    volume = viewer.volume
    port = args.port or free_port(args.host)
    url = viewer.app.access.url(port, args.host)  # with the token: the page gets nothing without it
    info = f"({volume!r}, device {viewer.session.renderer.device}); Ctrl+C stops it"
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        info += f"; listening on {args.host}: anyone with this URL who can reach the port can use the viewer"
    # Printed once the server listens: scripts (and the browser test) wait for this line.
    viewer.server.controller.on_server_ready.add(lambda **_: print(f"warpvol viewer: {url}  {info}", flush=True))
    # the browser opens a file only this user can read, not the URL: the token stays off its command line
    viewer.serve(port=port, host=args.host, open_browser=not args.no_browser, block=True)
    return 0

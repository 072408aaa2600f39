"""Interactive viewer: ``warpvol view`` in a browser, ``warpvol.Viewer`` in Python and Jupyter.

Needs the ``viewer`` extra (``pip install "warpvol[viewer]"``): trame, trame-vuetify, trame-rca,
trame-color-opacity-editor and simplejpeg. See docs/viewer.md.
"""

from __future__ import annotations

import dataclasses
import sys
import threading

from ..camera import Camera
from ..transfer import TransferFunction
from ..volume import Volume
from .state import ViewSettings

__all__ = ["Viewer", "ViewSettings"]

#: Pages that may frame the viewer when it is shown inline in Jupyter: a notebook on this machine
#: (``allow_origins`` add a proxy's).
JUPYTER_FRAME_ANCESTORS = ("'self'", "http://localhost:*", "http://127.0.0.1:*", "http://[::1]:*",
                           "https://localhost:*", "https://127.0.0.1:*")


def _in_jupyter() -> bool:
    ip = sys.modules.get("IPython")
    shell = ip.get_ipython() if ip is not None and hasattr(ip, "get_ipython") else None
    return shell is not None and type(shell).__name__ == "ZMQInteractiveShell"


class Viewer:
    """An interactive view of a volume, served by trame.

    Args:
        volume: A :class:`Volume`, a path that :func:`warpvol.load` reads, a NumPy array indexed
            (z, y, x) or a ``pyvista.ImageData`` (:func:`warpvol.as_volume`).
        tf: A :class:`TransferFunction` or preset name; chosen from the data when omitted.
        device: Warp device (``"cpu"``, ``"cuda:0"``); Warp's default when omitted.
        max_size: Frame edge cap in pixels (``max_size**2`` pixels at most); None: no cap.
        still_format: Frames at rest as ``"jpeg"`` (quality 95, 4:4:4) or ``"png"`` (lossless).
        allow_open: A folder whose scans the page's "open" box may load; None (the default): the
            page opens no files.
        allow_origins: Web-page origins, besides the viewer's own page, allowed to connect (a
            reverse proxy's, e.g. ``"https://proxy.example:8443"``).
        spacing, origin: (x, y, z) mm of an array; ``scale``, ``translate``: napari's, (z, y, x).
        settings: The :class:`~warpvol.RenderSettings` to start from (blending, step, skip,
            shading, lighting, isovalue, background...); the library's defaults when omitted.
            Frames are 8-bit and their size follows the page.
        labels: A :class:`~warpvol.LabelMap` (or integer array) on the volume's grid, drawn over it,
            with a "labels shown" list in the page; ``volume`` may also be a LabelMap itself.

    ``camera``, ``tf``, ``labels`` and ``settings`` are live: reading gives what the page shows, setting
    re-renders every connected page (``settings`` is a :class:`ViewSettings`: its ``render``
    is a RenderSettings; assign a ViewSettings or a RenderSettings). ``screenshot()`` returns the
    current full-quality frame.

    Access: the server makes a random token, and :attr:`url` carries it; a page without it gets
    nothing, nor does a page from another origin (docs/viewer.md, "Who can connect").
    """

    def __init__(self, volume, tf=None, device=None, *, max_size: int | None = None, size=(512, 512),
                 still_format: str = "jpeg", allow_open=None, allow_origins=(), spacing=None, origin=None, scale=None,
                 translate=None, settings=None, labels=None):
        from .access import Access  # noqa: PLC0415
        from .app import ViewerApp  # noqa: PLC0415  (trame only when a viewer is made)
        from .session import Session  # noqa: PLC0415

        access = Access(allow_origins=tuple(allow_origins), allow_open=allow_open)  # checked before loading
        from ..scene.labels import scene_inputs  # noqa: PLC0415

        volume, tf, labels, channels = scene_inputs(volume, tf, labels)  # a LabelMap alone, or labels= over
        if channels is not None:
            raise ValueError("the viewer shows one channel; render Channels with wv.render or wv.Renderer")
        # a multiscale volume that does not fit is streamed, and frames refine as bricks arrive (issue #20)
        from ..streaming.dispatch import streamed_or_volume  # noqa: PLC0415

        volume = streamed_or_volume(volume, "Viewer", spacing=spacing, origin=origin, scale=scale, translate=translate)
        if still_format not in ("jpeg", "png"):
            raise ValueError(f"still_format must be 'jpeg' or 'png', got {still_format!r}")
        self.session = Session(volume, tf, device=device, size=size, still_format=still_format, render=settings,
                               labels=labels)
        self.app = ViewerApp(self.session, max_size=max_size, access=access)
        self.server = self.app.server
        self._thread = None
        self._browser_file = None  # the redirect file a browser was opened on (browser.py)

    # -- live properties -------------------------------------------------------------------------
    @property
    def camera(self) -> Camera:
        return self.session.camera

    @camera.setter
    def camera(self, camera: Camera) -> None:
        self.session.camera = camera
        self._refresh()

    @property
    def tf(self) -> TransferFunction:
        return self.session.tf

    @tf.setter
    def tf(self, tf) -> None:
        if isinstance(tf, str):
            self.update(preset=tf)
            return
        self.session.set_tf(tf)
        self._refresh(volume_state=True)

    @property
    def settings(self) -> ViewSettings:
        return self.session.settings

    @settings.setter
    def settings(self, settings) -> None:
        from ..settings import RenderSettings  # noqa: PLC0415

        if isinstance(settings, RenderSettings):
            settings = self.session.settings.replace(render=settings.replace(pixel="uint8"))
        if not isinstance(settings, ViewSettings):
            raise TypeError(f"settings must be a ViewSettings or a RenderSettings, got {type(settings).__name__}")
        self.update(**settings.fields())

    @property
    def labels(self):
        """The :class:`~warpvol.LabelMap` shown over the volume (None without one); setting a
        changed copy (``viewer.labels = viewer.labels.hide(3)``) uploads its table only."""
        return self.session.labels

    @labels.setter
    def labels(self, labels) -> None:
        self.session.set_labels(labels)
        self._refresh(volume_state=True)

    @property
    def volume(self) -> Volume:
        return self.session.volume

    def update(self, **changes) -> ViewSettings:
        """Change settings by name (``blending="maximum"``, ``shade=True``...), validated."""
        new = self.session.update(**changes)
        self._refresh(volume_state=True)
        return new

    def screenshot(self, size=None):
        """The current frame at full quality, (H, W, 3) uint8; ``size=(w, h)`` to choose its size."""
        return self.session.screenshot(size)

    def reset_camera(self) -> None:
        self.session.reset_camera()
        self._refresh()

    def _refresh(self, volume_state=False):
        if not self.server.running:
            return

        def push():
            if volume_state:
                self.app._push_volume_state()
                self.server.state.flush()
            self.app.render()

        loop = getattr(self, "_loop", None)
        if loop is not None and loop.is_running() and threading.current_thread() is not self._thread:
            loop.call_soon_threadsafe(push)
        else:
            push()

    # -- serving ---------------------------------------------------------------------------------
    @property
    def url(self) -> str | None:
        """The page's URL, with the access token; None until the server runs."""
        if not self.server.running:
            return None
        return self.app.access.url(self.server.port)

    def serve(self, port: int = 0, host: str = "127.0.0.1", open_browser: bool = False, block: bool = True):
        """Serve the page on ``host:port`` (0: a free port). Blocks unless ``block=False``, in
        which case the server runs in a background thread and this returns the URL (with the
        access token). ``host="0.0.0.0"`` listens on every interface: anyone who can reach the port
        and has the URL can use the viewer (an ssh tunnel to 127.0.0.1 is safer, docs/viewer.md).
        ``open_browser``: open a browser on the page, through a file only you can read (the token
        stays off the browser's command line)."""
        from .address import check_listen  # noqa: PLC0415

        check_listen(host, port, ("host", "port"))  # an address of another machine: say so, before trame's bare errno
        self.app.access = dataclasses.replace(self.app.access, host=host)  # the same token
        if open_browser:
            self.server.controller.on_server_ready.add(lambda **_: self._open_browser())
        kwargs = dict(port=port, host=host, open_browser=False, timeout=0, show_connection_info=False,
                      disable_logging=True)
        if block:
            self.server.start(**kwargs)
            return self.url
        ready = threading.Event()

        def run():
            import asyncio  # noqa: PLC0415

            self._loop = asyncio.new_event_loop()
            asyncio.set_event_loop(self._loop)
            self.server.controller.on_server_ready.add(lambda **_: ready.set())
            self.server.start(thread=True, **kwargs)

        self._thread = threading.Thread(target=run, name="warpvol-viewer", daemon=True)
        self._thread.start()
        if not ready.wait(60):
            raise RuntimeError("the viewer's server did not start within 60 s")
        return self.url

    def stop(self, timeout: float = 10.0) -> None:
        """Stop a server started with ``serve(block=False)`` or ``show()`` outside Jupyter."""
        import asyncio  # noqa: PLC0415

        loop = getattr(self, "_loop", None)
        if self._thread is None or loop is None or not loop.is_running():
            return
        asyncio.run_coroutine_threadsafe(self.server.stop(), loop).result(timeout)
        self._thread.join(timeout)
        self._thread = None
        from . import browser  # noqa: PLC0415

        browser.remove(self._browser_file)
        self._browser_file = None

    def _open_browser(self) -> None:
        from . import browser  # noqa: PLC0415

        # the browser gets a file that only this user can read, not the URL with the token
        self._browser_file = browser.open_browser(self.app.access.url(self.server.port))

    def show(self, port: int = 0):
        """Inline in a Jupyter notebook (an iframe of the page); elsewhere a browser tab.

        In Jupyter, ``await v.show()``: the cell shows the viewer once the server is up.
        In a script the server runs in a background thread that ends with the script: use
        ``serve()`` (blocking) there, or keep the script alive.
        """
        if _in_jupyter():
            return self._show_jupyter()
        url = self.serve(port=port, block=False)
        self._open_browser()
        return url

    def _show_jupyter(self):
        import asyncio  # noqa: PLC0415

        # the notebook's page (on this machine) frames the viewer; other sites' pages still may not
        self.app.access = dataclasses.replace(self.app.access, frame_ancestors=JUPYTER_FRAME_ANCESTORS)

        async def display():
            await self.app.ui.ready
            from IPython.display import display as ipy_display  # noqa: PLC0415

            ipy_display(self.app.ui)

        return _Showing(asyncio.ensure_future(display()))


class _Showing:
    """What ``show()`` returns in Jupyter: ``await v.show()`` displays the view in that cell.

    Not awaited, the display comes after the cell has finished and Jupyter may put it elsewhere
    or nowhere, so the repr says to await."""

    def __init__(self, task):
        self.task = task

    def __await__(self):
        return self.task.__await__()

    def __repr__(self) -> str:
        return "warpvol viewer starting: use `await viewer.show()` to display it in this cell"

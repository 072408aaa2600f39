"""The render loop: one volume on screen, frames rendered off the event loop, stale ones dropped.

:class:`Session` owns the renderer, camera (through a :class:`Trackball`), transfer function
and :class:`ViewSettings`, and is the "window" trame-rca drives (``img_cols_rows``,
``process_resize_event``, ``process_interaction_event``). :class:`FrameScheduler` is the
trame-rca scheduler: it renders in one worker thread so events keep arriving meanwhile,
coalesces requests (a frame in flight is never followed by a queue, only by the newest state),
renders coarse JPEG frames while the user moves and one full-quality lossless frame once
things rest.
"""

from __future__ import annotations

import asyncio
import io
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .. import transfer
from ..camera import Camera
from ..transfer import TransferFunction
from . import frames
from .interaction import Trackball
from .state import ViewSettings, colormap_nodes, nodes_to_tf, render_settings, tf_to_nodes

#: Seconds without a change before the full-quality frame is drawn.
SETTLE_S = 0.25


def encode(rgb: np.ndarray, interactive: bool, jpeg_quality: int = 85, still_format: str = "jpeg") -> tuple[bytes, str]:
    """(bytes, mime type): libjpeg-turbo (simplejpeg) while moving (quality 85, 4:2:0, fast DCT);
    at rest JPEG quality 95 with full-resolution colour (4:4:4), or lossless PNG with
    ``still_format="png"`` (PNG at 1024² took 34–49 ms on the 2-core dev machine, JPEG 95 took
    6–8 ms: PNG would overrun the still frame's 15 ms budget, hence not the default)."""
    if interactive or still_format == "jpeg":
        import simplejpeg  # noqa: PLC0415

        q = jpeg_quality if interactive else 95
        return simplejpeg.encode_jpeg(np.ascontiguousarray(rgb), quality=q, colorspace="RGB",
                                      colorsubsampling="420" if interactive else "444", fastdct=interactive), \
            "image/jpeg"
    from PIL import Image  # noqa: PLC0415

    buf = io.BytesIO()
    Image.fromarray(rgb, mode="RGB").save(buf, format="PNG", compress_level=1)  # level 1: fast, still lossless
    return buf.getvalue(), "image/png"


def _mid(volume) -> float:
    """The isosurface slider's start: the middle of the data range."""
    lo, hi = volume.value_range
    return 0.5 * (float(lo) + float(hi))


def default_preset(volume) -> str:
    return transfer.default_preset(volume)  # one decision for the renderer and the viewer


class Session:
    """A volume, its renderer and what the user set; renders and encodes frames.

    Args:
        volume: The :class:`Volume` to show.
        tf: A TransferFunction or preset name; the modality's preset when omitted.
        device: Warp device.
        size: Initial frame size (width, height); the page's widget size replaces it.
        still_format: ``"jpeg"`` (quality 95, 4:4:4; the default) or ``"png"`` (lossless) for frames at rest.
    """

    def __init__(self, volume, tf=None, device=None, size=(512, 512), settings: ViewSettings | None = None,
                 still_format: str = "jpeg"):
        preset = tf if isinstance(tf, str) else default_preset(volume)
        self.settings = settings or ViewSettings(preset=preset, isovalue=_mid(volume))
        self.device = device
        self.volume = volume
        self.renderer = frames.make_renderer(volume, tf if tf is not None else preset, device,
                                             self.settings.block_size)
        self.tf = self.renderer.tf
        self.trackball = Trackball(Camera.orbit(volume), size)
        self.still_format = still_format
        self.last_change = 0.0
        self.version = 0  # bumped on every change: a still frame of an unchanged view is not redrawn
        self.timings: dict = {}
        self._lock = threading.Lock()  # the renderer is swapped and used under it
        self._pending_tf: TransferFunction | None = None

    # -- what a script or the page sets --------------------------------------------------------
    @property
    def camera(self) -> Camera:
        return self.trackball.camera

    @camera.setter
    def camera(self, camera: Camera) -> None:
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a warpvol.Camera, got {type(camera).__name__}")
        self.trackball.camera = camera
        self.touch()

    @property
    def size(self) -> tuple[int, int]:
        return self.trackball.size

    def touch(self) -> None:
        """Note a change: frames stay coarse until nothing has changed for SETTLE_S."""
        self.last_change = time.monotonic()
        self.version += 1

    def invalidate(self) -> None:
        """Make the next frame at rest be drawn even though nothing changed."""
        self.version += 1

    def interactive(self) -> bool:
        return self.trackball.active or time.monotonic() - self.last_change < SETTLE_S

    def set_tf(self, tf: TransferFunction) -> None:
        if not isinstance(tf, TransferFunction):
            raise TypeError(f"tf must be a warpvol.TransferFunction, got {type(tf).__name__}")
        from ..transfer import _check_float32_domain  # noqa: PLC0415

        _check_float32_domain(tf)  # refuse here, on the caller's thread, not in the render loop
        self.tf = tf
        self._pending_tf = tf
        self.touch()

    def update(self, **changes) -> ViewSettings:
        """Validated settings change (ValueError on bad input, old settings kept); a new preset
        also replaces the transfer function; switching to isosurface turns shading on."""
        new = self.settings.replace(**changes)
        if new.blending == "isosurface" and self.settings.blending != "isosurface" and "shade" not in changes:
            new = new.replace(shade=True)  # unshaded, an isosurface is a flat silhouette (as RenderSettings)
        if "preset" in changes and (new.preset != self.settings.preset or self.tf.name != new.preset):
            self.set_tf(TransferFunction.preset(new.preset, value_range=self.volume.value_range))
        if "cmap" in changes or "preset" in changes:
            self._apply_cmap(new)
        self.settings = new
        self.touch()
        return new

    def _apply_cmap(self, s: ViewSettings) -> None:
        """Colour points from the chosen colour map (or the preset's own), opacity points kept."""
        preset = TransferFunction.preset(s.preset, value_range=self.volume.value_range)
        color = tf_to_nodes(preset)[0] if s.cmap == "preset" else colormap_nodes(s.cmap, self.tf.domain)
        opacity = tf_to_nodes(self.tf)[1]
        self.set_tf(nodes_to_tf(color, opacity, opacity_unit_distance=self.tf.opacity_unit_distance,
                                name=self.tf.name))

    def reset_camera(self) -> None:
        self.camera = Camera.orbit(self.volume)

    def swap_volume(self, volume) -> None:
        """Show another volume; on any error the current one stays."""
        from ..volume import Volume  # noqa: PLC0415

        if not isinstance(volume, Volume):
            raise TypeError(f"swap_volume needs a warpvol.Volume, got {type(volume).__name__}")
        preset = default_preset(volume)
        renderer = frames.make_renderer(volume, preset, self.device, self.settings.block_size)
        with self._lock:
            self.volume, self.renderer, self.tf = volume, renderer, renderer.tf
            self._pending_tf = None
            self.settings = self.settings.replace(preset=preset, isovalue=_mid(volume), cmap="preset")
            self.trackball.camera = Camera.orbit(volume)
        self.touch()

    # -- frames ------------------------------------------------------------------------------
    def frame_settings(self, interactive: bool) -> dict:
        w, h = self.size
        return render_settings(self.settings, w, h, default_step=self.renderer.default_step(),
                               tf_domain=self.tf.domain, interactive=interactive)

    def render(self, interactive: bool = False) -> np.ndarray:
        """(H, W, 3) uint8 of the current state; records ``timings["render_ms"]`` (and
        ``tf_ms`` when the transfer function changed: LUT upload + skip-map rebuild)."""
        with self._lock:
            camera = self.camera
            s = self.frame_settings(interactive)  # block size included: the renderer keeps maps per size
            tf, self._pending_tf = self._pending_tf, None
            if tf is not None:
                frames.set_transfer_function(self.renderer, tf)
            t0 = time.perf_counter()
            rgb = frames.render_frame(self.renderer, camera, s)
            self.timings["render_ms"] = (time.perf_counter() - t0) * 1e3
            if tf is not None:
                self.timings["tf_ms"] = frames.tf_update_ms(self.renderer)
        return rgb

    def frame(self, interactive: bool) -> tuple[bytes, dict]:
        """Render and encode: (bytes, trame-rca meta)."""
        rgb = self.render(interactive)
        t0 = time.perf_counter()
        content, mime = encode(rgb, interactive, still_format=self.still_format)
        self.timings["encode_ms"] = (time.perf_counter() - t0) * 1e3
        self.timings["interactive"] = interactive
        h, w = rgb.shape[:2]
        meta = dict(type=mime, codec="", w=w, h=h, st=int(time.time() * 1000), key="key",
                    quality=85 if interactive else 100)
        return content, meta

    def samples_per_ray(self) -> float:
        with self._lock:
            return frames.mean_samples(self.renderer, self.camera, self.frame_settings(False))

    def screenshot(self, size=None) -> np.ndarray:
        """The full-quality frame, (H, W, 3) uint8; ``size=(w, h)`` overrides the widget size."""
        if size is None:
            return self.render(False)
        old = self.trackball.size
        self.trackball.size = (int(size[0]), int(size[1]))
        try:
            return self.render(False)
        finally:
            self.trackball.size = old

    # -- trame-rca's RemoteControlledAreaProtocol ---------------------------------------------
    @property
    def img_cols_rows(self):
        rgb = self.render(False)
        return rgb, rgb.shape[1], rgb.shape[0]

    def process_resize_event(self, width: int, height: int) -> None:
        self.trackball.size = (max(16, int(width)), max(16, int(height)))
        self.invalidate()

    def process_interaction_event(self, event: dict) -> None:
        if self.trackball.handle(event):
            self.touch()


class FrameScheduler:
    """trame-rca's scheduler protocol: renders on request, newest state only, coarse then fine.

    ``on_frame(timings)`` and ``on_error(exc)`` run on the event loop after each frame / failure.
    """

    def __init__(self, session: Session, *, on_frame=None, on_error=None, on_samples=None, settle_s: float = SETTLE_S):
        self._rca = session
        self._push = None
        self.on_frame, self.on_error, self.on_samples = on_frame, on_error, on_samples
        self.settle_s = settle_s
        self.target_fps = 60.0
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="warpvol-render")
        self._event: asyncio.Event | None = None
        self._task = None
        self._still_timer = None
        self._still_version = None  # Session.version of the last frame at rest that was pushed
        self.frames_rendered = 0

    @property
    def rca(self) -> Session:
        return self._rca

    def set_push_callback(self, callback) -> None:
        self._push = callback

    def schedule_render(self) -> None:
        loop = asyncio.get_event_loop()
        if self._event is None:
            self._event = asyncio.Event()
        self._event.set()
        if self._task is None or self._task.done():
            self._task = loop.create_task(self._run())

    async def _run(self):
        loop = asyncio.get_running_loop()
        while True:
            await self._event.wait()
            self._event.clear()  # requests made while this frame renders coalesce into one
            interactive = self._rca.interactive()
            version = getattr(self._rca, "version", None)
            if not interactive and version is not None and version == self._still_version:
                continue  # that exact view is already on screen at full quality
            try:
                content, meta = await loop.run_in_executor(self._executor, self._rca.frame, interactive)
            except Exception as exc:  # noqa: BLE001  (a bad frame must not end the loop)
                if self.on_error:
                    self.on_error(exc)
                continue
            self.frames_rendered += 1
            if not interactive:
                self._still_version = version
            if self._push:
                self._push(content, meta)
            if self.on_frame:
                self.on_frame(dict(self._rca.timings))
            if interactive:
                self._arm_still(loop)
            elif self.on_samples and not self._event.is_set():
                try:
                    n = await loop.run_in_executor(self._executor, self._rca.samples_per_ray)
                    self.on_samples(n)
                except Exception:  # noqa: BLE001, S110  (a readout, never worth an error)
                    pass

    def _arm_still(self, loop):
        if self._still_timer is not None:
            self._still_timer.cancel()
        self._still_timer = loop.call_later(self.settle_s, self._maybe_still, loop)

    def _maybe_still(self, loop):
        self._still_timer = None
        if self._rca.interactive():
            self._arm_still(loop)
        else:
            self._event.set()

    def reset(self) -> None:
        """Nothing to reset for image frames."""

    async def close(self):
        if self._task is not None:
            self._task.cancel()
        self._executor.shutdown(wait=False)

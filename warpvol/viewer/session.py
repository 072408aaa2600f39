"""One volume on screen: the renderer, camera (a :class:`Trackball`), transfer function and
:class:`ViewSettings`, rendered and encoded to frames.

:class:`Session` is the "window" trame-rca drives (``img_cols_rows``, ``process_resize_event``,
``process_interaction_event``); :mod:`warpvol.viewer.scheduler` decides when it renders what.
Frame qualities (:data:`QUALITIES`): ``"interactive"`` (while moving: smaller and a longer step),
``"still"`` (full settings, at most ``max_pixels``) and ``"full"`` (the widget's size in device
pixels; also every screenshot and snapshot).
"""

from __future__ import annotations

import io
import logging
import math
import threading
import time

import numpy as np

from .. import transfer
from ..camera import Camera
from ..scene.clip import CropBox
from ..march import BLEND_MODES, BLENDINGS
from ..settings import RenderSettings
from ..transfer import TransferFunction
from . import frames
from .kernels import KernelPlan, describe
from .interaction import Trackball
from .state import ViewSettings, colormap_nodes, frame_settings, in_range, nodes_to_tf, tf_to_nodes

log = logging.getLogger("warpvol.viewer")

#: Seconds without a change before the full-quality frame is drawn.
SETTLE_S = 0.25
#: Frame qualities, coarse to fine.
QUALITIES = ("interactive", "still", "full")
#: The crop box's page controls and their world axis.
CROP_AXES = {"crop_x": 0, "crop_y": 1, "crop_z": 2}
#: Rays the samples-per-ray readout counts (a 128² sample of the view: the mean, at a fraction of a frame).
SAMPLES_PIXELS = 128 * 128
#: Pixel cap of "full" frames, whatever size a page claims its widget has: a 4K screen's worth on a
#: GPU, 1920×1200 on the CPU (about 4 µs a pixel on two cores: 10 s for such a frame).
FULL_PIXELS = {"cuda": 3840 * 2160, "cpu": 1920 * 1200}


def fit(width: int, height: int, max_pixels: int | None) -> tuple[int, int]:
    """(width, height) scaled down, aspect kept, to at most ``max_pixels`` pixels (None: as is)."""
    if not max_pixels or width * height <= max_pixels:
        return int(width), int(height)
    k = (max_pixels / (width * height)) ** 0.5
    return max(1, int(width * k)), max(1, int(height * k))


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
        max_pixels: Pixel cap of interactive and first still frames (None: none); the last still
            frame and screenshots are at the widget's full size.
        labels: A :class:`~warpvol.LabelMap` (or integer array) on the volume's grid, drawn over it;
            the blendings offered are then those that draw label maps.
    """

    def __init__(self, volume, tf=None, device=None, size=(512, 512), settings: ViewSettings | None = None,
                 still_format: str = "jpeg", max_pixels: int | None = None, render: RenderSettings | None = None,
                 labels=None):
        preset = tf if isinstance(tf, str) else default_preset(volume)
        if settings is None:  # the library's settings (or the caller's), an isovalue to start from
            base = RenderSettings() if render is None else render
            if not isinstance(base, RenderSettings):
                raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(base).__name__}")
            iso = base.isovalue or (_mid(volume),)
            settings = ViewSettings(render=base.replace(pixel="uint8", isovalue=iso), preset=preset)
        self.settings = settings
        self.device = device
        self.volume = volume
        self.renderer = frames.make_renderer(volume, tf if tf is not None else preset, device,
                                             self.settings.block_size, labels)
        self.tf = self.renderer.tf
        self._set_layers()
        self.trackball = Trackball(Camera.orbit(volume), size)
        self.still_format = still_format
        self.max_pixels = max_pixels
        self.last_change = 0.0
        self.version = 0  # bumped on every change: a still frame of an unchanged view is not redrawn
        self.timings: dict = {}
        self._lock = threading.RLock()  # the renderer is swapped and used under it (screenshot nests it)
        self._pending_tf: TransferFunction | None = None
        self.kernels = KernelPlan(self._config)  # built here, and what to build ahead of use

    # -- what a script or the page sets --------------------------------------------------------
    @property
    def camera(self) -> Camera:
        return self.trackball.camera

    @camera.setter
    def camera(self, camera: Camera) -> None:
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a warpvol.Camera, got {type(camera).__name__}")
        self.trackball.home(camera)  # zoom limits follow a camera set from code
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
        from ..transfer import check_float32_domain  # noqa: PLC0415

        check_float32_domain(tf)  # refuse here, on the caller's thread, not in the render loop
        self.tf = tf
        self._pending_tf = tf
        self.touch()

    def control(self, name: str):
        """The value a page control shows: a ViewSettings field or control, ``step_factor``
        (the step in units of the smallest voxel spacing) or ``crop_x``/``crop_y``/``crop_z`` (the
        crop box's [min, max] along that world axis, mm; the volume's bounds when not cropped)."""
        if name in CROP_AXES:
            return self._crop_bounds()[CROP_AXES[name]]
        if name == "step_factor":
            # rounded: the mm step is float32, and the page's slider moves in 0.05 voxels
            return round(self.settings.render.step_for(self.volume.spacing) / float(min(self.volume.spacing)), 6)
        return getattr(self.settings, name)

    def update(self, **changes) -> ViewSettings:
        """Validated settings change (ValueError on bad input, old settings kept); a new preset
        also replaces the transfer function; switching to isosurface turns shading on."""
        if "step_factor" in changes:  # the page's step is in voxels: RenderSettings' is in mm
            changes["step"] = in_range("step_factor", changes.pop("step_factor")) * float(min(self.volume.spacing))
        if any(k in changes for k in CROP_AXES):
            changes["crop_box"] = self._crop_box({k: changes.pop(k) for k in list(changes) if k in CROP_AXES})
        new = self.settings.replace(**changes)
        if new.blending not in self.blendings:
            raise ValueError(f"blending={new.blending!r} cannot draw the label map; use {', '.join(self.blendings)}")
        if new.blending == "isosurface" and self.settings.blending != "isosurface" and "shade" not in changes:
            # shading back to "auto": on for the isosurface (a flat silhouette otherwise), off again after
            new = new.replace(render=new.render.replace(shade=None))
        if "preset" in changes and (new.preset != self.settings.preset or self.tf.name != new.preset):
            self.set_tf(TransferFunction.preset(new.preset, value_range=self.volume.value_range))
        if "cmap" in changes or "preset" in changes:
            self._apply_cmap(new)
        self.settings = new
        self.touch()
        return new

    # -- the crop box's sliders (docs/scene.md) --------------------------------------------------
    def _crop_bounds(self) -> list:
        box = self.settings.render.crop_box
        b = self.volume.bounds if box is None else box.bounds
        return [[float(b[2 * i]), float(b[2 * i + 1])] for i in range(3)]

    def _crop_box(self, axes: dict):
        """The crop box with the page's ranges for ``axes`` ({"crop_x": [lo, hi], ...}), clamped to the
        volume; None (no clipping compiled in) when it covers the whole volume."""
        bounds = self._crop_bounds()
        whole = self.volume.bounds
        for key, value in axes.items():
            i = CROP_AXES[key]
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"{key} must be [min, max] in mm, got {value!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{key} must be two finite numbers with min < max (mm), got {value!r}")
            bounds[i] = [max(lo, whole[2 * i]), min(hi, whole[2 * i + 1])]
            if not bounds[i][0] < bounds[i][1]:
                raise ValueError(f"{key} {value!r} lies outside the volume's [{whole[2 * i]:g}, {whole[2 * i + 1]:g}] mm")
        eps = 1e-6 * max(whole[1] - whole[0], whole[3] - whole[2], whole[5] - whole[4])  # box centre ± half rounds
        if all(lo <= whole[2 * i] + eps and hi >= whole[2 * i + 1] - eps for i, (lo, hi) in enumerate(bounds)):
            return None
        return CropBox.from_bounds([v for pair in bounds for v in pair])

    # -- label maps (docs/labels.md) -------------------------------------------------------------
    def _set_layers(self) -> None:
        layers = self.renderer.layers
        self.labels = None if layers is None else layers.labels
        self.blendings = tuple(b for b in BLENDINGS if self.labels is None or BLEND_MODES[b].labels)

    def set_labels(self, labels) -> None:
        """Another table for the label map (hide, show, recolour): a table upload, no new kernel."""
        with self._lock:
            self.renderer.set_labels(labels)
            self.labels = self.renderer.layers.labels
        self.touch()

    def show_labels(self, visible) -> None:
        """Show the labels in ``visible`` (label numbers), hide every other one."""
        if self.labels is None:
            raise ValueError("this view has no label map")
        self.set_labels(self.labels.only(*(int(v) for v in visible)))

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
        from ..streaming.dispatch import StreamedVolume  # noqa: PLC0415
        from ..volume import Volume  # noqa: PLC0415

        if not isinstance(volume, (Volume, StreamedVolume)):  # a streamed pyramid as wv.Viewer shows it
            raise TypeError(f"swap_volume needs a warpvol.Volume (or a StreamedVolume), got {type(volume).__name__}")
        preset = default_preset(volume)
        renderer = frames.make_renderer(volume, preset, self.device, self.settings.block_size)
        with self._lock:
            self.volume, self.renderer, self.tf = volume, renderer, renderer.tf
            self._pending_tf = None
            self._set_layers()  # a new scan comes without the old one's label map
            # the step follows the new voxels (None: half the smallest spacing), as a new Renderer's would
            self.settings = self.settings.replace(preset=preset, isovalue=_mid(volume), cmap="preset", step=None)
            self.trackball.home(Camera.orbit(volume))
            self.kernels.reset()  # its blendings (no labels) and settings decide what to build ahead
        self.touch()

    # -- frames ------------------------------------------------------------------------------
    def frame_size(self, quality: str = "full") -> tuple[int, int]:
        """The size a frame of ``quality`` is rendered at (before ``interactive_scale``)."""
        if quality not in QUALITIES:
            raise ValueError(f"quality must be one of {', '.join(QUALITIES)}, got {quality!r}")
        w, h = self.size
        full = FULL_PIXELS["cpu" if self.renderer.device.is_cpu else "cuda"]
        return fit(w, h, full if quality == "full" else min(self.max_pixels or full, full))

    def refining(self) -> bool:
        """Whether a streamed volume's bricks are still arriving (the scheduler draws again)."""
        return frames.refining(self.renderer)

    def refines(self) -> bool:
        """Whether a still frame at the pixel cap is smaller than the full-resolution one."""
        return self.frame_size("still") != self.frame_size("full")

    def frame_settings(self, quality="full") -> RenderSettings:
        """The :class:`RenderSettings` of a frame of ``quality`` (size, step, 8-bit output)."""
        w, h = self.frame_size(quality)
        return frame_settings(self.settings, w, h, self.settings.render.step_for(self.volume.spacing),
                              interactive=quality == "interactive")

    def render(self, quality="full", size=None) -> np.ndarray:
        """(H, W, 3) uint8 of the current state (``size=(w, h)``: exactly that size); records
        ``timings["render_ms"]`` (and ``tf_ms`` when the transfer function changed: LUT upload +
        skip-map rebuild)."""
        with self._lock:
            camera = self.camera
            s = self.frame_settings(quality)  # block size included: the renderer keeps maps per size
            if size is not None:
                s = s.replace(width=int(size[0]), height=int(size[1]))
            tf, self._pending_tf = self._pending_tf, None
            if tf is not None:
                frames.set_transfer_function(self.renderer, tf)
            t0 = time.perf_counter()
            rgb = frames.render_frame(self.renderer, camera, s, interactive=quality == "interactive")
            self.timings["render_ms"] = (time.perf_counter() - t0) * 1e3
            self.kernels.built.add(self.renderer.config(s))
            if frames.refining(self.renderer):
                self.invalidate()  # a streamed volume: the same view again once its bricks arrive
            if tf is not None:
                self.timings["tf_ms"] = frames.tf_update_ms(self.renderer)
        return rgb

    def frame(self, quality="still") -> tuple[bytes, dict]:
        """Render and encode: (bytes, trame-rca meta)."""
        interactive = quality == "interactive"
        rgb = self.render(quality)
        t0 = time.perf_counter()
        content, mime = encode(rgb, interactive, still_format=self.still_format)
        self.timings["encode_ms"] = (time.perf_counter() - t0) * 1e3
        self.timings["interactive"] = interactive
        self.timings["quality"] = quality
        h, w = rgb.shape[:2]
        self.timings["size"] = (w, h)
        meta = dict(type=mime, codec="", w=w, h=h, st=int(time.time() * 1000), key="key",
                    quality=85 if interactive else 100)
        return content, meta

    # -- kernels: which are built, which to build ahead (kernels.py) ----------------------------
    def _config(self, quality, stats=False, **changes):
        s = self.settings.replace(**changes) if changes else self.settings
        fs = frame_settings(s, *self.frame_size(quality), s.render.step_for(self.volume.spacing),
                            interactive=quality == "interactive")
        return self.renderer.config(fs.replace(stats=True) if stats else fs)

    def needs_compile(self, quality) -> str:
        """What a frame of ``quality`` would compile first (e.g. ``"isosurface, shaded"``), or ""."""
        cfg = self._config(quality)
        return "" if cfg in self.kernels.built else describe(cfg)

    def warm_up_pending(self) -> bool:
        """Whether kernels a viewer is likely to need are left to build ahead of use."""
        return self.kernels.pending(self.blendings)

    def warm_up_next(self) -> str:
        """What :meth:`warm_up_one` builds next (for the page's chip), or ""."""
        cfg = self.kernels.next() if self.warm_up_pending() else None
        return "" if cfg is None else describe(cfg)

    def warm_up_one(self) -> str:
        """Build one more kernel (on the render thread, between frames); returns what it built."""
        if not self.warm_up_pending():
            return ""
        cfg = self.kernels.pop()
        with self._lock:
            try:
                t0 = time.perf_counter()
                self.renderer.prepare(cfg)
                self.kernels.built.add(cfg)
                log.debug("built %s ahead of use in %.1f s", describe(cfg), time.perf_counter() - t0)
            except Exception as exc:  # noqa: BLE001  (ahead of use: a real frame will report it)
                self.kernels.failed.add(cfg)
                log.debug("could not build %s ahead of use: %s", describe(cfg), exc)
        return describe(cfg)

    def samples_per_ray(self) -> float | None:
        """Mean samples per ray of the still frame's view, from at most :data:`SAMPLES_PIXELS` of its
        rays (the counters cost a render). None, and the counter kernel built next while idle, when
        it is not built yet: a readout never makes the view wait for a compile."""
        with self._lock:
            s = self.frame_settings("still")
            w, h = fit(s.width, s.height, SAMPLES_PIXELS)
            s = s.replace(width=w, height=h)
            cfg = self.renderer.config(s.replace(stats=True))
            if cfg not in self.kernels.built:
                if cfg in self.kernels.failed:
                    raise RuntimeError(f"the samples-per-ray counter kernel ({describe(cfg)}) could not be built")
                self.kernels.first(cfg)
                return None
            return frames.mean_samples(self.renderer, self.camera, s)

    def screenshot(self, size=None) -> np.ndarray:
        """The full-quality frame at the widget's full resolution (within :data:`FULL_PIXELS`),
        (H, W, 3) uint8; ``size=(w, h)`` renders exactly that size instead. A streamed volume's is
        its converged frame."""
        rgb = self.render("full", size)
        for _ in range(16):  # streaming (issue #20): until the bricks it asked for have arrived
            if not self.refining():
                break
            rgb = self.render("full", size)
        return rgb

    # -- trame-rca's RemoteControlledAreaProtocol ---------------------------------------------
    @property
    def img_cols_rows(self):
        rgb = self.render("still")
        return rgb, rgb.shape[1], rgb.shape[0]

    def process_resize_event(self, width: int, height: int) -> None:
        """The widget's size in device pixels (checked and capped by the adapter)."""
        self.trackball.size = (max(16, int(width)), max(16, int(height)))
        self.invalidate()

    def process_interaction_event(self, event: dict) -> None:
        if self.trackball.handle(event):
            self.touch()

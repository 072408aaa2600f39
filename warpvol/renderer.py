"""The :class:`Renderer` (settings, transfer function, frames) and the one-call :func:`render`.

The device resources it keeps across frames (texture, skip maps, recorded launches) are in
:mod:`warpvol.resources`.
"""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import warp as wp

from .camera import Camera
from .conventions import default_step
from .frame import Frame, FrameStats, pixel_type
from .inputs import as_volume
from .scene.labels import as_label_map, scene_inputs
from .scene.layers import Layers, set_channel_tfs, set_labels
from .limits import INT32_MAX, check_strides
from .log import logger
from .march import get_kernel, launch_dim
from .march.kernel import built_configs
from .march.params import RayParams, VolumeGeometry, property_params, ray_params
from .resources import _TEXTURE_SCALE, DeviceResources, _device
from .settings import RenderSettings
from .transfer import (  # noqa: F401  (default_/resolve_transfer_function: warpvol.renderer's names before)
    LUT_SIZE, TransferFunction, check_float32_domain, default_transfer_function, resolve_transfer_function)
from .volume import Volume

__all__ = ["FrameStats", "Renderer", "check_volume", "default_transfer_function", "render",
           "resolve_transfer_function"]


def check_volume(volume: Volume, who: str) -> None:
    """TypeError unless ``volume`` is a :class:`Volume`; ValueError when 32-bit indexing cannot reach it."""
    if not isinstance(volume, Volume):
        raise TypeError(f"{who} needs a warpvol.Volume, got {type(volume).__name__}; warpvol.as_volume makes one")
    nz, ny, nx = volume.shape
    if nz * ny * nx > INT32_MAX:
        raise ValueError(
            f"volume {volume.dims} has {nz * ny * nx} voxels, over the 2**31 - 1 that 32-bit indexing reaches"
        )
    # The float32 copy of the values (exact interpolation, skip maps) is the widest array made of it.
    check_strides(f"volume {volume.dims}", volume.shape, 4, "crop or downsample it")


_check_volume = check_volume  # the name before 0.3


class Renderer(DeviceResources):
    """Renders one volume repeatedly, keeping its device resources.

    The volume is uploaded once (a ``wp.Texture3D`` for ``interpolation="texture"``, a float32
    ``wp.array3d`` for ``"exact"`` and for the skip maps); a transfer-function change rebuilds
    only the lookup table and the skip maps.

    Args:
        volume: The :class:`Volume` to draw, or what :func:`~warpvol.as_volume` turns into one: a
            path, a NumPy array indexed (z, y, x), a ``pyvista.ImageData``.
        tf: A :class:`TransferFunction` or preset name; chosen from the data when omitted
            (:meth:`TransferFunction.default_for`).
        device: Warp device (``"cpu"``, ``"cuda:0"``); Warp's default when omitted.
        settings: The :class:`RenderSettings` frames use unless told otherwise.
        spacing, origin: (x, y, z) mm of an array (PyVista's ``ImageData`` order); ``scale``,
            ``translate``: the same in napari's (z, y, x) order. See :func:`~warpvol.as_volume`.
        **defaults: Setting fields to change in ``settings`` (e.g. ``skip="anisotropic"``,
            ``block_size=2``, ``interpolation="exact"``); see :class:`RenderSettings`.
        memory_budget: Bytes (or ``"4 GiB"``) of a brick pool: the volume (a
            :class:`MultiscaleVolume` or OME-Zarr path) is then streamed, and ``Renderer(...)``
            returns a :class:`~warpvol.streaming.StreamingRenderer`; it also does, with a default
            budget, for one whose level 0 does not fit in memory (docs/large-volumes.md).

    Attributes:
        settings: The default settings of :meth:`render` and :meth:`render_device`.
        stats, depth: Host copies from the last :meth:`render` with ``stats=True`` /
            ``depth=True`` (None otherwise).
        last_tf_update_ms: Time of the last skip-map rebuild after a transfer-function change.
        last_launch_ms: Host ms of the last :meth:`render_device`'s launch call alone (the bench's
            launch clock; on the CPU the march runs inside it).

    Threads: one Renderer may be shared between threads. Each call holds the renderer's lock
    (a ``threading.RLock``) while it refills the shared ray parameters, rebuilds skip maps and
    launches, and :meth:`set_transfer_function` holds it while it swaps the lookup table, so
    every frame is made from one camera and one transfer function, exactly as a
    single-threaded call would make it. Frames are not rendered in parallel: calls on one
    renderer take turns (on CUDA they queue on the device's stream anyway); the copy to the
    host happens outside the lock, into arrays of the call's own. Uncontended, the lock costs
    1–2 µs per :meth:`render` on a 2 GHz server core (two acquisitions of 0.4–0.8 µs), against
    at least 185 µs for the whole call at 4×4 pixels on the CPU (docs/robustness.md).
    :attr:`stats` and :attr:`depth` belong to the last :meth:`render` of any thread; threads
    that need a frame's counts should take them from :meth:`render_device`'s :class:`Frame`.
    On CUDA, render from the device's default stream (Warp's current stream is per device,
    not per thread).
    """

    #: The label map and channels (:class:`~warpvol.scene.layers.Layers`), None without; a class default
    #: so that subclasses with their own ``__init__`` (the streamed renderer) have none.
    layers = None

    def __new__(cls, volume=None, *args, memory_budget=None, **kwargs):
        # Streaming (issue #20, warpvol/streaming): a MultiscaleVolume that does not fit, or any
        # memory_budget, gets a StreamingRenderer; everything else is built exactly as before.
        if cls is Renderer:
            from .streaming.dispatch import streams  # noqa: PLC0415

            if streams(volume, memory_budget):
                from .streaming import StreamingRenderer  # noqa: PLC0415

                return super().__new__(StreamingRenderer)
        return super().__new__(cls)

    def __init__(self, volume: Volume, tf=None, *, device=None, settings: RenderSettings | None = None,
                 spacing=None, origin=None, scale=None, translate=None, labels=None, memory_budget=None,
                 **defaults):
        if memory_budget is not None:  # (Renderer(...) itself hands such a call to StreamingRenderer)
            raise ValueError(f"{type(self).__name__} renders in core; memory_budget is for a streamed "
                             "MultiscaleVolume: call warpvol.Renderer(multiscale, memory_budget=...)")
        volume, tf, labels, channels = scene_inputs(volume, tf, labels)  # label maps, channels (layers.py)
        volume = as_volume(volume, "Renderer", spacing=spacing, origin=origin, scale=scale, translate=translate)
        labels = None if labels is None else as_label_map(labels, volume)  # on the volume's grid
        check_volume(volume, "Renderer")
        if volume.data.dtype.kind == "f" and not np.all(np.isfinite(volume.data)):
            bad = int(np.count_nonzero(~np.isfinite(volume.data)))
            raise ValueError(f"volume holds {bad} NaN or infinite voxels; replace them first, e.g. "
                             "np.nan_to_num(data, nan=data_min, posinf=data_max, neginf=data_min)")
        if settings is not None and not isinstance(settings, RenderSettings):
            raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(settings).__name__}")
        self.settings = RenderSettings.from_kwargs(settings, **defaults)
        # Held around everything that reads or refills the shared per-renderer state (ray
        # parameters, recorded launches, LUT, skip maps, lazily made device copies).
        self._lock = threading.RLock()
        self.volume = volume
        self.device = _device(device)
        self.geometry = VolumeGeometry(volume)
        self._vscale = _TEXTURE_SCALE.get(volume.data.dtype, 1.0)
        self._init_resources()  # texture, values, skip maps, meshes, recorded launches (resources.py)
        self._property_cache = (None, None)  # ((step, settings.appearance), PropertyParams)
        self._rp = None  # the last frame's RayParams, refilled with the next camera
        self.stats: FrameStats | None = None
        self.depth: np.ndarray | None = None
        self.last_tf_update_ms: float | None = None
        self.last_launch_ms: float | None = None
        self.tf = None
        self.layers = None if labels is None and channels is None else Layers(volume, labels, channels, self.device)
        self.set_transfer_function(resolve_transfer_function(volume, tf))
        logger.debug("Renderer on %s: %r, transfer function %r", self.device, volume, self.tf)

    # -- compatibility views of the default settings ------------------------------------------
    @property
    def skip(self) -> str:
        return self.settings.skip

    @property
    def block_size(self) -> int:
        return self.settings.block_size

    @property
    def interpolation(self) -> str:
        return self.settings.interpolation

    # -- transfer function --------------------------------------------------------------------
    def set_transfer_function(self, tf) -> None:
        """Swap the transfer function: re-bakes the LUT; skip maps rebuild on the next frame.

        Safe to call while other threads render: a frame uses either the old function or the
        new one, never parts of both.
        """
        tf = resolve_transfer_function(self.volume, tf)
        check_float32_domain(tf)
        lut = wp.array(tf.lut(), dtype=wp.vec4, device=self.device)
        with self._lock:
            self.tf = tf
            self._lut = lut if self.layers is None or self.layers.n_channels == 1 else self.layers.lut(tf)
            self._skip_keys.clear()
            self._property_cache = (None, None)  # its LUT scale and opacity exponent come from the tf

    # -- configuration ------------------------------------------------------------------------
    def frame_settings(self, settings: RenderSettings | None = None, **kwargs) -> RenderSettings:
        """``settings`` (the renderer's when None) with ``kwargs`` applied, validated."""
        if settings is not None and not isinstance(settings, RenderSettings):
            raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(settings).__name__}")
        return (self.settings if settings is None else settings).replace(**kwargs)

    def config(self, settings: RenderSettings | None = None, **kwargs):
        """The :class:`~warpvol.RenderConfig` (which kernel) a frame with these settings uses."""
        return self._config(self.frame_settings(settings, **kwargs))

    def _config(self, s: RenderSettings):
        """The settings' kernel configuration with this renderer's label map and channels."""
        cfg = s.config()
        return cfg if self.layers is None else self.layers.config(cfg)

    def set_channel_transfer_functions(self, tfs) -> None:
        """Every channel's transfer function (objects or preset names), channel 0's included: the
        tables are re-baked and the skip maps rebuild next frame; no new kernel."""
        set_channel_tfs(self, tfs)

    def set_labels(self, labels) -> None:
        """Swap the label map's table (hide, show, recolour: :class:`LabelMap`'s copies): a
        table upload, no new kernel; new label data is uploaded too. Skip maps rebuild next frame."""
        set_labels(self, labels)

    def prepare(self, *configs) -> None:
        """Build every kernel the given configurations (or settings) need before the first frame."""
        for cfg in configs:
            cfg = self._config(cfg) if isinstance(cfg, RenderSettings) else cfg
            with self._lock:
                wp.load_module(get_kernel(cfg).module, device=self.device)

    @staticmethod
    def kernel_variants() -> dict[str, tuple[str, ...]]:
        """Every kernel built so far in this process: config key → what it leaves out."""
        return {cfg.key(): cfg.left_out() for cfg in built_configs()}

    def default_step(self) -> float:
        """Half the smallest voxel spacing, mm."""
        return default_step(self.volume.spacing)

    def _step(self, settings: RenderSettings) -> float:
        step = settings.step_for(self.volume.spacing)
        # The longest chord through the box decides the worst ray; refuse before launching.
        worst = self.geometry.chord / step + 2
        if worst > settings.max_samples:
            raise ValueError(
                f"step {step:g} mm needs up to {worst:.3g} samples per ray across the {self.geometry.chord:.4g} mm "
                f"diagonal of the volume, over max_samples={settings.max_samples}; use a larger step or raise "
                "max_samples"
            )
        return step

    def _property(self, settings: RenderSettings, step: float):
        # property_params reads only the appearance: (step, appearance) is its whole key.
        key = (step, settings.appearance)
        if self._property_cache[0] != key:
            pp = property_params(settings.appearance, self.tf, LUT_SIZE, self.geometry, step, self._vscale)
            self._property_cache = (key, pp)
        return self._property_cache[1]

    # -- rendering ----------------------------------------------------------------------------
    def render_device(self, camera: Camera | None = None, settings: RenderSettings | None = None, *,
                      out: wp.array | None = None, **kwargs) -> Frame:
        """Render into device arrays; nothing is copied to the host.

        Args:
            camera: A :class:`Camera`; :meth:`Camera.orbit` of the volume when omitted.
            settings: :class:`RenderSettings`; the renderer's when omitted.
            out: A device array to render into, (H, W) ``wp.vec4`` (float32 frames) or ``uint32``
                (uint8 frames); reused as it is, so the returned frame shares its memory.
            **kwargs: Setting fields to change for this frame (see :class:`RenderSettings`).

        Returns:
            A :class:`Frame` holding the image (and stats / depth when asked) on the device.
            Its arrays are its own (new for this call, or the ``out`` you passed): no later
            call, in this thread or another, writes into them, so a frame stays valid while
            other threads render. On CUDA the launch is asynchronous; :meth:`Frame.numpy`
            waits for it. The renderer's lock is held from the ray set-up to the launch.
        """
        s = self.frame_settings(settings, **kwargs)
        cam = Camera.orbit(self.volume) if camera is None else camera
        if not isinstance(cam, Camera):
            raise TypeError(f"camera must be a warpvol.Camera, got {type(cam).__name__}")
        cfg = self._config(s)
        step = self._step(s)  # refused before anything is allocated
        shape = s.output.shape
        dtype = pixel_type(cfg.output)
        if out is None:
            out = wp.empty(shape, dtype=dtype, device=self.device)
        elif out.shape != shape or out.dtype != dtype or out.device != self.device:
            raise ValueError(f"out must be a {shape} array of {dtype.__name__} on {self.device}, got {out.shape} "
                             f"{out.dtype.__name__} on {out.device}")
        stats = wp.empty((*shape, 3), dtype=wp.int32, device=self.device) if cfg.stats else None
        depth = wp.empty(shape, dtype=wp.float32, device=self.device) if cfg.depth else None
        with self._lock:  # the rays are refilled in place and the recorded launch is shared
            pp, maps, vol = self._inputs(s, cfg, step)
            rp = self._rp = ray_params(cam, s.width, s.height, self.geometry, step, s.seed, s.max_samples, self._rp,
                                       clip=self._clipping(s))
            t0 = time.perf_counter()
            self._launch_kernel(cfg, shape, [vol, rp, pp, maps, self._lut, out, stats, depth])
            self.last_launch_ms = (time.perf_counter() - t0) * 1e3
        return Frame(out, s, stats, depth)

    def render(self, camera: Camera | None = None, settings: RenderSettings | None = None, **kwargs) -> np.ndarray:
        """Render one frame and copy it to the host.

        Args:
            camera: A :class:`Camera`; :meth:`Camera.orbit` of the volume when omitted.
            settings: :class:`RenderSettings`; the renderer's when omitted.
            **kwargs: Setting fields to change for this frame: ``width``, ``height``,
                ``blending``, ``step``, ``skip``, ``shade`` (with ``ambient``, ``diffuse``,
                ``specular``, ``specular_power``, ``light_direction``), ``isovalue``,
                ``pixel``, ``background``, ``stats``, ``depth``, ... (see :class:`RenderSettings`).

        Returns:
            A new (height, width, 4) array: float32 premultiplied RGBA (``pixel="float32"``, the
            default: for analysis) or uint8 RGBA on the background (``pixel="uint8"``: for
            display and movies). Row 0 is the top of the image. With ``stats=True`` /
            ``depth=True`` the counts and hit distances land in :attr:`stats` / :attr:`depth`.
        """
        frame = self.render_device(camera, settings, **kwargs)
        stats, depth = frame.stats, frame.depth  # host copies of this call's own arrays: no lock needed
        with self._lock:  # the pair always comes from one frame
            self.stats, self.depth = stats, depth
        return frame.numpy()

    def render_batch(self, cameras, settings: RenderSettings | None = None, **kwargs) -> np.ndarray:
        """Render N cameras in one launch (launch dim (N, H, W)) and copy them to the host at once.

        For contact sheets and datasets of views; :meth:`render_many` streams instead.

        Returns:
            A new (N, H, W, 4) array, float32 or uint8 as :meth:`render`.
        """
        s = self.frame_settings(settings, **kwargs)
        cams = [Camera.orbit(self.volume) if c is None else c for c in cameras]
        if not cams:
            raise ValueError("render_batch needs at least one camera")
        bad = next((c for c in cams if not isinstance(c, Camera)), None)
        if bad is not None:
            raise TypeError(f"cameras must be warpvol.Camera objects, got {type(bad).__name__}")
        if s.stats or s.depth:
            raise ValueError("render_batch records no stats or depth; use render for those frames")
        cfg = dataclasses.replace(self._config(s), batched=True)
        step = self._step(s)
        shape = (len(cams), s.height, s.width)
        if len(cams) * s.height * s.width > INT32_MAX:  # as width * height for one frame (RenderSettings)
            raise ValueError(f"render_batch of {len(cams)} {s.width}x{s.height} frames is {len(cams) * s.height * s.width} "
                             f"pixels, over the 2**31 - 1 one launch may index; give at most "
                             f"{INT32_MAX // (s.height * s.width)} cameras a batch, or use render_many (one frame at a time)")
        check_strides(f"render_batch of {len(cams)} {s.width}x{s.height} {s.pixel} frames", shape, s.pixel_bytes,
                      "one frame of a batch must stay under 2**31 bytes: use fewer pixels, pixel='uint8' (4 bytes a "
                      "pixel), or render_many (one frame at a time)")
        out = wp.empty(shape, dtype=pixel_type(cfg.output), device=self.device)
        with self._lock:  # skip maps, LUT and shading of one transfer function
            pp, maps, vol = self._inputs(s, cfg, step)
            clip = self._clipping(s)
            rays = [ray_params(c, s.width, s.height, self.geometry, step, s.seed, s.max_samples, clip=clip)
                    for c in cams]
            rays = wp.array(rays, dtype=RayParams, device=self.device)
            wp.launch(get_kernel(cfg), dim=launch_dim(shape), inputs=[vol, rays, pp, maps, self._lut, out, None, None],
                      device=self.device)
        return Frame(out, s).numpy()

    def render_many(self, cameras, settings: RenderSettings | None = None, *, reuse_buffers: bool = False,
                    **kwargs):
        """Render a sequence of cameras; returns a generator of host images (like :meth:`render`),
        in order.

        A generator, not a list: frames are made as they are asked for, so an orbit of any length
        holds two frames at a time (``len()`` is not defined: ``len(cameras)`` is the count, and
        ``list(r.render_many(cameras))`` keeps every frame). The settings are checked here, when
        it is called, not at the first frame. On a CUDA device the march of frame k + 1 overlaps
        the copy of frame k to pinned host memory (two device buffers, two pinned buffers, a copy
        stream); on the CPU frames are rendered one after another.

        Args:
            cameras: An iterable of :class:`Camera`.
            settings, **kwargs: As :meth:`render`; the same for every frame.
            reuse_buffers: Yield views of the two pinned buffers instead of new arrays: faster
                (no host copy), but a yielded image is only valid until the next one is asked
                for; use (or copy) it first. Off by default, so no two frames share memory.

        Each frame takes the renderer's lock as :meth:`render_device` does (not the whole
        sequence, so other threads' frames and transfer-function changes may come between
        two frames; a change applies from the next frame on). The buffers are this call's own.
        """
        s = self.frame_settings(settings, **kwargs)
        if s.stats or s.depth:
            raise ValueError("render_many does not record stats or depth; use render for those frames")
        from .pipeline import overlapped_frames  # noqa: PLC0415

        return overlapped_frames(self, cameras, s, reuse_buffers)


def render(volume: Volume, tf=None, camera: Camera | None = None, *, device=None, cmap=None, clim=None,
           opacity=None, opacity_unit_distance: float | None = None, settings: RenderSettings | None = None,
           spacing=None, origin=None, scale=None, translate=None, memory_budget=None, **kwargs) -> np.ndarray:
    """Render ``volume`` once and return a (height, width, 4) image (see :meth:`Renderer.render`).

    ``volume`` is a :class:`Volume`, a path, a NumPy array indexed (z, y, x) or a
    ``pyvista.ImageData`` (:func:`~warpvol.as_volume`), an array placed by ``spacing`` /
    ``origin`` in (x, y, z) or napari's ``scale`` / ``translate`` in (z, y, x).
    ``tf`` is a :class:`TransferFunction` or preset name; alternatively give PyVista's ``cmap``,
    ``clim``, ``opacity`` and ``opacity_unit_distance``. Other keyword arguments are
    :class:`RenderSettings` fields. For several frames of one volume, keep a :class:`Renderer`.
    A :class:`MultiscaleVolume` (or OME-Zarr path) whose level 0 does not fit in memory, or any
    ``memory_budget`` (bytes or ``"4 GiB"``), is rendered streamed until converged (docs/large-volumes.md).
    """
    labels = kwargs.pop("labels", None)
    from .streaming.dispatch import streams  # noqa: PLC0415  (issue #20: a volume that does not fit streams)

    if streams(volume, memory_budget):
        if labels is not None:
            raise ValueError("a streamed volume takes no label map yet; render the label map with an in-core volume")
        placed = sorted(k for k, v in dict(spacing=spacing, origin=origin, scale=scale, translate=translate).items()
                        if v is not None)
        if placed:
            raise ValueError(f"{', '.join(placed)} cannot be given with a multiscale volume: it carries its own geometry")
        s = RenderSettings.from_kwargs(settings, **kwargs)
        pyvista_style = any(v is not None for v in (cmap, clim, opacity, opacity_unit_distance))
        r = Renderer(volume, None if pyvista_style else tf, device=device, settings=s, memory_budget=memory_budget)
        try:
            if pyvista_style:
                r.set_transfer_function(resolve_transfer_function(r._proxy, tf, cmap, clim, opacity,
                                                                  opacity_unit_distance))
            return r.render(camera)
        finally:
            r.close()
    volume, tf, labels, channels = scene_inputs(volume, tf, labels)  # label maps, channels (layers.py)
    volume = as_volume(volume, "render", spacing=spacing, origin=origin, scale=scale, translate=translate)
    check_volume(volume, "render")  # before the default transfer function scans the values
    tf = resolve_transfer_function(volume, tf, cmap, clim, opacity, opacity_unit_distance)
    s = RenderSettings.from_kwargs(settings, **kwargs)
    scene = volume if channels is None else channels
    return Renderer(scene, tf, device=device, settings=s, labels=labels).render(camera)

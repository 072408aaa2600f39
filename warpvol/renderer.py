"""The :class:`Renderer` (settings, transfer function, frames) and the one-call :func:`render`.

What to launch with comes from the renderer's volume source (:mod:`warpvol.sources`): the in-core
resources (texture, skip maps, recorded launches: :mod:`warpvol.resources`) or a brick stream
(:mod:`warpvol.streaming`, registered there; this module does not import it).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import warp as wp

from .camera import Camera
from .conventions import check_step, default_step
from .frame import Frame, FrameStats, pixel_type
from .inputs import as_volume
from .scene.labels import scene_inputs
from .scene.layers import Layers, set_channel_tfs, set_labels
from .log import logger
from .march.config import RenderConfig
from .march.kernel import built_configs
from .march.params import VolumeGeometry, property_params, ray_params
from .resources import InCoreSource, _device, _in_core_volume, check_volume
from .settings import RenderSettings
from .skipmaps.occupancy import LABELS_RULE, occupancy_kernel
from .sources import SourceDoors, claimed_source
from .transfer import (  # noqa: F401  (default_/resolve_transfer_function: warpvol.renderer's names before)
    LUT_SIZE, TransferFunction, check_float32_domain, default_transfer_function, resolve_transfer_function)
from .volume import Volume

__all__ = ["FrameStats", "Renderer", "check_volume", "default_transfer_function", "render",
           "resolve_transfer_function"]


_check_volume = check_volume  # the name before 0.3 (now in resources.py)


class Renderer(SourceDoors):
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
            :class:`MultiscaleVolume` or OME-Zarr path) is then streamed: the renderer's
            :attr:`source` is a brick stream (``isinstance(r, warpvol.StreamingRenderer)``); it
            is also, with a default budget, for one whose level 0 does not fit in memory
            (docs/large-volumes.md). ``workers``: the stream's prefetch threads (4).

    Attributes:
        source: Where the voxels come from (:mod:`warpvol.sources`): the in-core resources
            (``r.texture``, ``r.values``) or a brick stream (``r.pool``, ``r.table``, ...).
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

    def __init__(self, volume: Volume, tf=None, *, device=None, settings: RenderSettings | None = None,
                 spacing=None, origin=None, scale=None, translate=None, labels=None, memory_budget=None,
                 **defaults):
        kind = claimed_source(volume, memory_budget)  # a brick stream (warpvol/streaming) or in core
        # Held around everything that reads or refills the shared per-renderer state (ray
        # parameters, recorded launches, LUT, skip maps, lazily made device copies, the pool).
        self._lock = threading.RLock()
        channels = None
        if kind is None:
            if memory_budget is not None:  # (no stream is registered: warpvol.streaming was not imported)
                raise ValueError(f"{type(self).__name__} renders in core; memory_budget is for a streamed "
                                 "MultiscaleVolume: call warpvol.Renderer(multiscale, memory_budget=...)")
            volume, tf, labels, channels = _in_core_volume(volume, tf, labels, spacing, origin, scale, translate)
        else:
            placed = sorted(k for k, v in dict(spacing=spacing, origin=origin, scale=scale,
                                               translate=translate).items() if v is not None)
            if placed:
                raise ValueError(f"{', '.join(placed)} cannot be given with a multiscale volume: it carries its own "
                                 "geometry")
            options = {k: defaults.pop(k) for k in kind.takes if k in defaults}
        if settings is not None and not isinstance(settings, RenderSettings):
            raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(settings).__name__}")
        if settings is None and kind is not None:
            defaults = {**dict(kind.defaults), **defaults}
        self.settings = RenderSettings.from_kwargs(settings, **defaults)
        self.device = _device(device)
        if kind is None:
            self.source = InCoreSource(volume, self.device, self._lock)
        else:
            if labels is not None:  # the label map rides in an in-core volume argument
                kind.support.check(RenderConfig(labels="nearest"))
            self.source = kind.open(volume, device=self.device, lock=self._lock, memory_budget=memory_budget,
                                    **options)
        self.volume = self.source.volume  # a stream's level 0: geometry only
        self.geometry = VolumeGeometry(self.volume)
        self._vscale = self.source.value_scale
        self._property_cache = (None, None)  # ((step, settings.appearance), PropertyParams)
        self._rp = None  # the last frame's RayParams, refilled with the next camera
        self.stats: FrameStats | None = None
        self.depth: np.ndarray | None = None
        self.last_launch_ms: float | None = None
        self.tf = None
        #: The label map and channels (:class:`~warpvol.layers.Layers`), None without.
        self.layers = None if labels is None and channels is None else Layers(volume, labels, channels, self.device)
        self.set_transfer_function(tf)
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
        tf = resolve_transfer_function(self.source.value_source, tf)  # a stream's: a sample of the values
        check_float32_domain(tf)
        lut = wp.array(tf.lut(), dtype=wp.vec4, device=self.device)
        with self._lock:
            self.tf = tf
            self._lut = lut if self.layers is None or self.layers.n_channels == 1 else self.layers.lut(tf)
            self.source.changed_tf()  # skip maps (a stream: which bricks are empty) rebuild next frame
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

    def _frame_config(self, s: RenderSettings):
        """The configuration the source's kernel runs: its support table asked (a refused feature
        raises before anything is allocated; one taken another way is replaced)."""
        return self.source.frame_config(self._config(s))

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
                wp.load_module(self.source.kernel(self.source.frame_config(cfg)).module, device=self.device)
                if cfg.skip != "none":  # the occupancy rules the skip maps are built by
                    for rule in (cfg.mode.occupancy,) + ((LABELS_RULE,) if cfg.labels else ()):
                        wp.load_module(occupancy_kernel(rule).module, device=self.device)

    @staticmethod
    def kernel_variants() -> dict[str, tuple[str, ...]]:
        """Every kernel built so far in this process: config key → what it leaves out."""
        return {cfg.key(): cfg.left_out() for cfg in built_configs()}

    def default_step(self) -> float:
        """Half the smallest voxel spacing, mm."""
        return default_step(self.volume.spacing)

    def checked_step(self, settings: RenderSettings) -> float:
        """The step (mm) of a frame of ``settings``, refused (ValueError) when the volume's longest
        chord would need more than ``settings.max_samples`` samples (:func:`~warpvol.conventions.check_step`)."""
        return check_step(settings.step_for(self.volume.spacing), self.geometry.chord, settings.max_samples)

    # -- launch doors: what a kernel outside the frame paths (the adjoint, bench/) is launched with

    @property
    def lock(self):
        """The renderer's ``threading.RLock``: hold it from the inputs below to the launch."""
        return self._lock

    @property
    def lut(self) -> wp.array:
        """The baked device lookup table of the current transfer function (vec4 rows)."""
        return self._lut

    def skip_maps(self, settings: RenderSettings, skip: str):
        """The in-core skip-map struct of skip mode ``skip`` (lock held)."""
        return self.source.maps(settings, skip, self.tf, self.layers)

    def launch_inputs(self, s: RenderSettings, cfg, step: float):
        """In core: (property struct, skip maps, volume argument) of a launch of ``cfg`` (lock held)."""
        return (self.property_struct(s, step), *self.source.inputs(s, cfg, step, self.tf, self.layers))

    def _outputs(self, cfg, s: RenderSettings, out):
        """(image, stats, depth) device arrays of one frame; ``out`` checked when given."""
        shape = s.output.shape
        dtype = pixel_type(cfg.pixel)
        if out is None:
            out = wp.empty(shape, dtype=dtype, device=self.device)
        elif out.shape != shape or out.dtype != dtype or out.device != self.device:
            raise ValueError(f"out must be a {shape} array of {dtype.__name__} on {self.device}, got {out.shape} "
                             f"{out.dtype.__name__} on {out.device}")
        stats = wp.empty((*shape, 3), dtype=wp.int32, device=self.device) if cfg.stats else None
        depth = wp.empty(shape, dtype=wp.float32, device=self.device) if cfg.depth else None
        return out, stats, depth

    def property_struct(self, settings: RenderSettings, step: float):
        """The kernel's property struct of ``settings`` at ``step`` mm (lock held)."""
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
        options, kwargs = self._options("render_device", kwargs)  # a stream's max_bricks
        s = self.frame_settings(settings, **kwargs)
        cam = Camera.orbit(self.volume) if camera is None else camera
        if not isinstance(cam, Camera):
            raise TypeError(f"camera must be a warpvol.Camera, got {type(cam).__name__}")
        cfg = self._frame_config(s)
        step = self.checked_step(s)  # refused before anything is allocated
        shape = s.output.shape
        out, stats, depth = self._outputs(cfg, s, out)
        with self._lock:  # the rays are refilled in place and the recorded launch is shared
            # before the frame: the source's volume argument and skip maps (a stream places the
            # bricks that arrived and uploads its page tables)
            vol, maps, clip = self.source.begin_frame(self, s, cfg, step, cam, shape, options)
            pp = self.property_struct(s, step)
            rp = self._rp = ray_params(cam, s.width, s.height, self.geometry, step, s.seed, s.max_samples, self._rp,
                                       clip=clip)
            t0 = time.perf_counter()
            self.source.launch(cfg, shape, [vol, rp, pp, maps, self._lut, out, stats, depth])
            self.last_launch_ms = (time.perf_counter() - t0) * 1e3
            return self.source.end_frame(out, s, stats, depth, options)  # a stream asks for bricks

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
        options, kwargs = self._options("render", kwargs)  # a stream's max_frames, strict
        frame, stats = self.source.still(self, camera, settings, kwargs, options)  # a stream: until converged
        depth = frame.depth  # host copies of this call's own arrays: no lock needed
        with self._lock:  # the pair always comes from one frame
            self.stats, self.depth = stats, depth
        self.source.after_still(self, options)  # a stream: warns (or raises) when not at full detail
        return frame.numpy()

    def render_batch(self, cameras, settings: RenderSettings | None = None, **kwargs) -> np.ndarray:
        """Render N cameras in one launch (launch dim (N, H, W)) and copy them to the host at once.

        For contact sheets and datasets of views; :meth:`render_many` streams instead.

        Returns:
            A new (N, H, W, 4) array, float32 or uint8 as :meth:`render`.
        """
        cams = list(cameras)
        if not cams:
            raise ValueError("render_batch needs at least one camera")
        if not self.source.support.takes("batched"):  # (a stream: each camera to convergence)
            return np.stack([self.render(c, settings, **kwargs) for c in cams])
        return self.source.batch(self, cams, self.frame_settings(settings, **kwargs))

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
        if self.progressive:  # each frame converged (render); nothing to overlap
            return (self.render(cam, s) for cam in cameras)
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
    kind = claimed_source(volume, memory_budget)  # issue #20: a volume that does not fit streams
    if kind is not None:
        if labels is not None:
            kind.support.check(RenderConfig(labels="nearest"))  # refused before anything is read
        placed = sorted(k for k, v in dict(spacing=spacing, origin=origin, scale=scale, translate=translate).items()
                        if v is not None)
        if placed:
            raise ValueError(f"{', '.join(placed)} cannot be given with a multiscale volume: it carries its own geometry")
        s = RenderSettings.from_kwargs(settings, **kwargs)
        pyvista_style = any(v is not None for v in (cmap, clim, opacity, opacity_unit_distance))
        r = Renderer(volume, None if pyvista_style else tf, device=device, settings=s, memory_budget=memory_budget)
        try:
            if pyvista_style:
                r.set_transfer_function(resolve_transfer_function(r.source.value_source, tf, cmap, clim, opacity,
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

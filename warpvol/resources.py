"""The in-core volume source of a :class:`~warpvol.Renderer` (:class:`InCoreSource`).

The volume's texture and float32 copy, the skip maps (rebuilt only when what they depend on
changes), the uploaded meshes and the recorded launches live here; the renderer keeps the
settings, the transfer function and the frame paths, and asks its source (the protocol of
:mod:`warpvol.sources`) what to launch with. The in-core march's support table
(:data:`IN_CORE`) is declared here too. Imports nothing from :mod:`warpvol.renderer` (no cycle).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import warp as wp

from .camera import Camera
from .frame import Frame, pixel_type
from .inputs import as_volume
from .scene.labels import as_label_map, scene_inputs
from .limits import INT32_MAX, check_strides
from .log import init_warp, logger
from .march import get_kernel, launch_dim
from .march.mesh import MeshUploads
from .march.params import RayParams, ray_params
from .modes.registry import SKIP_MODES
from .settings import RenderSettings
from .support import FEATURES, SUPPORTED, PathSupport
from .volume import Volume

#: The in-core march takes every scene feature.
IN_CORE = PathSupport("the in-core march", "in-core volumes", dict.fromkeys(FEATURES, SUPPORTED))

# Texture reads of normalised integer types come back in [0, 1] or [-1, 1].
_TEXTURE_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0, np.dtype(np.int16): 32767.0,
                  np.dtype(np.float32): 1.0}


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




def _in_core_volume(volume, tf, labels, spacing, origin, scale, translate):
    """(volume, tf, label map, channels) of an in-core renderer, checked."""
    volume, tf, labels, channels = scene_inputs(volume, tf, labels)  # label maps, channels (layers.py)
    volume = as_volume(volume, "Renderer", spacing=spacing, origin=origin, scale=scale, translate=translate)
    labels = None if labels is None else as_label_map(labels, volume)  # on the volume's grid
    check_volume(volume, "Renderer")
    if volume.data.dtype.kind == "f" and not np.all(np.isfinite(volume.data)):
        bad = int(np.count_nonzero(~np.isfinite(volume.data)))
        raise ValueError(f"volume holds {bad} NaN or infinite voxels; replace them first, e.g. "
                         "np.nan_to_num(data, nan=data_min, posinf=data_max, neginf=data_min)")
    return volume, tf, labels, channels


def _device(device):
    """``wp.get_device(device)``, with an error that names the device and lists the valid ones."""
    init_warp()  # the runtime's start, without the CUDA-driver warning of a CPU-only machine
    try:
        return wp.get_device(device)
    except Exception as exc:  # Warp raises ValueError or RuntimeError depending on the name
        valid = ", ".join(repr(d.alias) for d in wp.get_devices())
        raise ValueError(f"unknown or unavailable device {device!r}; available devices are {valid}") from exc


class InCoreSource:
    """A whole :class:`~warpvol.Volume` on the device: what an in-core renderer launches with.

    Device copies and caches made on first use and reused across frames. It reads its
    renderer's ``tf`` and ``layers`` (handed to the methods that need them) and shares the
    renderer's lock; callers of the methods that rebuild shared state hold it.
    """

    support = IN_CORE
    progressive = False  # one frame is the frame: nothing arrives later
    defaults: dict = {}
    frame_options: dict = {}
    #: What the renderer hands on (``r.texture``; the private ones for tests and the adjoint).
    exports = frozenset({"texture", "values", "_skipmaps", "_skip_keys", "_launches"})
    absent: dict = {}

    def __init__(self, volume, device, lock) -> None:
        self.volume = volume
        self.value_source = volume  # what transfer-function defaults read
        self.value_scale = _TEXTURE_SCALE.get(volume.data.dtype, 1.0)
        self.device = device
        self._lock = lock
        self.last_tf_update_ms: float | None = None
        self._texture = None
        self._values = None
        self._skipmaps = {}  # block size → SkipMaps
        self._skip_keys = {}  # block size → (settings.skipping, map names) its maps were last built for
        self._launches = {}  # recorded launches, by what they were recorded for
        self._meshes = MeshUploads(self.device)
        self._no_maps = {}  # skip name → its (empty) map struct, made once so recorded launches replay

    # -- the protocol (warpvol.sources.VolumeSource) --------------------------------------------
    def options(self, call: str, kwargs: dict) -> dict:
        return {}  # every keyword is a setting field

    def frame_config(self, cfg):
        self.support.check(cfg)
        return cfg

    def kernel(self, cfg):
        return get_kernel(cfg)

    def changed_tf(self) -> None:
        self._skip_keys.clear()

    def begin_frame(self, r, s: RenderSettings, cfg, step: float, cam, shape, options):
        maps, vol = self.inputs(s, cfg, step, r.tf, r.layers)
        return vol, maps, self._meshes.clipping(s)

    def end_frame(self, out, s, stats, depth, options) -> Frame:
        return Frame(out, s, stats, depth)

    def still(self, r, camera, settings, kwargs, options):
        """The frame :meth:`~warpvol.Renderer.render` returns: one frame, and its stats."""
        frame = r.render_device(camera, settings, **kwargs)
        return frame, frame.stats

    def after_still(self, r, options) -> None:
        pass

    def batch(self, r, cams: list, s):
        """:meth:`~warpvol.Renderer.render_batch` of renderer ``r`` (this source takes camera
        batches): (N, H, W, 4) from one launch over the rays of ``cams`` with settings ``s``."""
        cams = [Camera.orbit(r.volume) if c is None else c for c in cams]
        bad = next((c for c in cams if not isinstance(c, Camera)), None)
        if bad is not None:
            raise TypeError(f"cameras must be warpvol.Camera objects, got {type(bad).__name__}")
        if s.stats or s.depth:
            raise ValueError("render_batch records no stats or depth; use render for those frames")
        cfg = self.frame_config(dataclasses.replace(r._config(s), batched=True))
        step = r.checked_step(s)
        shape = (len(cams), s.height, s.width)
        if len(cams) * s.height * s.width > INT32_MAX:  # as width * height for one frame (RenderSettings)
            raise ValueError(f"render_batch of {len(cams)} {s.width}x{s.height} frames is {len(cams) * s.height * s.width} "
                             f"pixels, over the 2**31 - 1 one launch may index; give at most "
                             f"{INT32_MAX // (s.height * s.width)} cameras a batch, or use render_many (one frame at a time)")
        check_strides(f"render_batch of {len(cams)} {s.width}x{s.height} {s.pixel} frames", shape, s.pixel_bytes,
                      "one frame of a batch must stay under 2**31 bytes: use fewer pixels, pixel='uint8' (4 bytes a "
                      "pixel), or render_many (one frame at a time)")
        out = wp.empty(shape, dtype=pixel_type(cfg.pixel), device=r.device)
        with r.lock:  # skip maps, LUT and shading of one transfer function
            vol, maps, clip = self.begin_frame(r, s, cfg, step, None, shape, {})
            pp = r.property_struct(s, step)
            rays = [ray_params(c, s.width, s.height, r.geometry, step, s.seed, s.max_samples, clip=clip)
                    for c in cams]
            rays = wp.array(rays, dtype=RayParams, device=r.device)
            wp.launch(self.kernel(cfg), dim=launch_dim(shape),
                      inputs=[vol, rays, pp, maps, r.lut, out, None, None], device=r.device)
        return Frame(out, s).numpy()

    refining = False

    def wait_for_bricks(self) -> int:
        return 0

    def close(self) -> None:
        pass

    @property
    def texture(self) -> wp.Texture3D:
        """The volume as a trilinear ``wp.Texture3D`` in its native dtype (made on first use)."""
        with self._lock:
            if self._texture is None:
                self._texture = wp.Texture3D(
                    np.ascontiguousarray(self.volume.data), filter_mode=wp.TextureFilterMode.LINEAR,
                    address_mode=wp.TextureAddressMode.CLAMP, normalized_coords=False, device=self.device,
                )
            return self._texture

    @property
    def values(self) -> wp.array3d:
        """The volume as float32 ``wp.array3d`` (z, y, x) on the device (made on first use)."""
        with self._lock:
            if self._values is None:
                data = np.ascontiguousarray(self.volume.data, dtype=np.float32)
                self._values = wp.array(data, dtype=wp.float32, device=self.device, copy=True)
            return self._values

    def maps(self, settings: RenderSettings, skip: str, tf, layers):
        """The typed skip-map struct for ``skip``, rebuilding the maps if what they depend on changed.

        What they depend on is ``settings.skipping`` (block edge, occupancy rule and what it reads)
        and the transfer function; the maps already built for it are kept, so switching between
        skip modes builds only the map the new one lacks."""
        from .skipmaps import SkipMaps  # noqa: PLC0415

        mode = SKIP_MODES[skip]
        if mode.build is None:
            if skip not in self._no_maps:
                self._no_maps[skip] = mode.maps()
            return self._no_maps[skip]
        key = settings.skipping
        B = key.block_size
        if B not in self._skipmaps:
            # Block min/max need the values once; a texture-only renderer does not keep them.
            src = self._values if self._values is not None else self.volume
            self._skipmaps[B] = SkipMaps(src, B, device=self.device)
        maps = self._skipmaps[B]
        built_key, built = self._skip_keys.get(B, (None, frozenset()))
        if built_key != key or not mode.needs <= built:
            needs = mode.needs | (built if built_key == key else frozenset())
            wp.synchronize_device(self.device)
            t0 = time.perf_counter()
            extra = None if layers is None else layers.occupancy(key)
            maps.update(tf, rule=key.occupancy, isovalue=key.isovalue, window=key.window, needs=needs,
                        extra=extra)
            wp.synchronize_device(self.device)
            self.last_tf_update_ms = (time.perf_counter() - t0) * 1e3
            self._skip_keys[B] = (key, needs)
            logger.debug("skip maps (block %d, %s) built in %.1f ms", B, ", ".join(sorted(needs)) or "bounds",
                         self.last_tf_update_ms)
        return maps.struct(skip)

    def inputs(self, s: RenderSettings, cfg, step: float, tf, layers):
        """(skip maps, volume argument) of a launch. Reads and rebuilds shared state: lock held."""
        vol = self.texture if cfg.interpolation == "texture" else self.values
        if layers is not None:  # the label map and channels ride in the volume argument
            vol = layers.struct(cfg, vol, step)
        return self.maps(s, cfg.skip, tf, layers), vol

    def launch(self, cfg, shape, args) -> None:
        """Launch, replaying the recorded launch when only the camera or the output arrays changed
        (less host work). ``args``: volume, rays, shading, skip maps, LUT, image, stats, depth."""
        key = (cfg, shape, id(args[0]), *(id(a) for a in args[2:5]))
        hit = self._launches.get(key)
        if hit is not None:
            launch, kept = hit
            launch.set_param_at_index(1, args[1])  # the rays: one struct, refilled for every camera
            for i in (5, 6, 7):  # a new image, stats or depth array (render allocates one a frame)
                if args[i] is not kept[i]:
                    launch.set_param_at_index(i, args[i])
                    kept[i] = args[i]
            launch.launch()
            return
        launch = wp.launch(get_kernel(cfg), dim=launch_dim(shape), inputs=args, device=self.device, record_cmd=True)
        launch.launch()
        if len(self._launches) >= 4:  # a few configurations (sizes, blendings) in turn
            self._launches.pop(next(iter(self._launches)))
        # The arguments are kept with the key: an id cannot be reused while its array is cached.
        self._launches[key] = (launch, args)

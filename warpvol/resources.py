"""The device resources an in-core :class:`~warpvol.Renderer` keeps across frames.

The volume's texture and float32 copy, the skip maps (rebuilt only when what they depend on
changes), the uploaded meshes and the recorded launches live here, in :class:`DeviceResources`,
a base of :class:`~warpvol.Renderer`; the renderer itself keeps the settings, the transfer
function and the frame paths. Imports nothing from :mod:`warpvol.renderer` (no cycle).
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from .log import init_warp, logger
from .march import get_kernel, launch_dim
from .modes.registry import SKIP_MODES
from .settings import RenderSettings

# Texture reads of normalised integer types come back in [0, 1] or [-1, 1].
_TEXTURE_SCALE = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0, np.dtype(np.int16): 32767.0,
                  np.dtype(np.float32): 1.0}


def _device(device):
    """``wp.get_device(device)``, with an error that names the device and lists the valid ones."""
    init_warp()  # the runtime's start, without the CUDA-driver warning of a CPU-only machine
    try:
        return wp.get_device(device)
    except Exception as exc:  # Warp raises ValueError or RuntimeError depending on the name
        valid = ", ".join(repr(d.alias) for d in wp.get_devices())
        raise ValueError(f"unknown or unavailable device {device!r}; available devices are {valid}") from exc


class DeviceResources:
    """Device copies and caches of one renderer, made on first use and reused across frames.

    A base class, not a renderer: it reads the renderer's ``volume``, ``device``, ``tf``,
    ``layers``, ``_lock`` and ``_property``, and sets ``last_tf_update_ms``;
    :meth:`_init_resources` makes its empty caches. Callers of the methods that rebuild shared
    state hold the lock.
    """

    def _init_resources(self) -> None:
        self._texture = None
        self._values = None
        self._skipmaps = {}  # block size → SkipMaps
        self._skip_keys = {}  # block size → (settings.skipping, map names) its maps were last built for
        self._launches = {}  # recorded launches, by what they were recorded for
        self._meshes = (None, None)  # ((meshes, light direction), DeviceMeshes) of the last frame with meshes
        self._no_maps = {}  # skip name → its (empty) map struct, made once so recorded launches replay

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

    def _maps(self, settings: RenderSettings, skip: str):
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
            extra = None if self.layers is None else self.layers.occupancy(key)
            maps.update(self.tf, rule=key.occupancy, isovalue=key.isovalue, window=key.window, needs=needs,
                        extra=extra)
            wp.synchronize_device(self.device)
            self.last_tf_update_ms = (time.perf_counter() - t0) * 1e3
            self._skip_keys[B] = (key, needs)
            logger.debug("skip maps (block %d, %s) built in %.1f ms", B, ", ".join(sorted(needs)) or "bounds",
                         self.last_tf_update_ms)
        return maps.struct(skip)

    def _inputs(self, s: RenderSettings, cfg, step: float):
        """(property struct, skip maps, volume): what a launch takes besides rays and outputs.

        Reads and rebuilds shared state: call it with the lock held."""
        vol = self.texture if cfg.interpolation == "texture" else self.values
        if self.layers is not None:  # the label map and channels ride in the volume argument
            vol = self.layers.struct(cfg, vol, step)
        return self._property(s, step), self._maps(s, cfg.skip), vol

    def _clipping(self, s: RenderSettings) -> tuple:
        """What fills the rays' clip struct: planes, box and (uploaded once per mesh tuple and light) meshes."""
        if not s.meshes:
            return s.clipping
        key = (s.meshes, s.lighting.direction)
        if self._meshes[0] != key:
            from .march.mesh import DeviceMeshes  # noqa: PLC0415

            self._meshes = (key, DeviceMeshes(s.meshes, s.lighting, self.device))
        return s.clipping + (self._meshes[1],)

    def _launch_kernel(self, cfg, shape, args) -> None:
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

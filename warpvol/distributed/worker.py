"""What runs inside a Dask worker: slab renders, "over", whole frames, and the resident caches.

Each worker process keeps what it loaded (a slab's voxels on its device, or a whole-volume
:class:`~warpvol.Renderer`) between tasks, keyed by the source and the slab, so the bricks are
read once and stay resident; a task that lands on a worker without them (a new worker, or a
re-run after a fault) reads them again from the source. Only plain functions of this module are
sent as tasks: no Dask import is needed here.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import threading
from collections import OrderedDict

import numpy as np

from ..conventions import check_step

__all__ = ["SlabRenderer", "describe_worker", "over", "render_frame", "render_slab"]

_RESIDENT: OrderedDict = OrderedDict()  # key -> SlabRenderer or Renderer, most recent last
_MAX_RESIDENT = 4
_LOCK = threading.Lock()


def describe_worker(device) -> dict:
    """What the probe reports: warpvol's version and path, the devices Warp sees, and whether
    ``device`` (when given) exists here, with its memory."""
    import warp as wp  # noqa: PLC0415

    from ..identity import PACKAGE_FILE, version  # noqa: PLC0415
    from ..log import init_warp  # noqa: PLC0415

    init_warp()
    info = {"ok": True, "version": version(), "file": PACKAGE_FILE, "host": socket.gethostname(),
            "pid": os.getpid(), "devices": [d.alias for d in wp.get_devices()], "cuda": wp.get_cuda_device_count()}
    if device is not None:
        try:
            dev = wp.get_device(device)
        except Exception as exc:  # noqa: BLE001  (Warp raises ValueError or RuntimeError)
            info["device_error"] = f"{type(exc).__name__}: {exc}"
        else:
            info["device"] = dev.alias
            if dev.is_cuda:
                info["total_memory"], info["free_memory"] = int(dev.total_memory), int(dev.free_memory)
    return info


def _remember(key, make):
    with _LOCK:
        if key in _RESIDENT:
            _RESIDENT.move_to_end(key)
            return _RESIDENT[key]
    obj = make()
    with _LOCK:
        _RESIDENT[key] = obj
        while len(_RESIDENT) > _MAX_RESIDENT:
            _RESIDENT.popitem(last=False)
    return obj


def forget_resident(tokens) -> int:
    """Drop what this worker holds for the given source tokens (its device memory goes with it)."""
    tokens = set(tokens)
    with _LOCK:
        gone = [k for k in _RESIDENT if k[1] in tokens]
        for k in gone:
            del _RESIDENT[k]
    return len(gone)


def resident_keys() -> list:
    """What this worker holds (for tests: ``client.run(resident_keys)``)."""
    with _LOCK:
        return list(_RESIDENT)


class SlabRenderer:
    """One slab on one device: its voxels (float32, with apron) and the launch of its kernel.

    The rays, lattice, lookup table and shading are made exactly as :class:`~warpvol.Renderer`
    makes them for the whole volume (same :class:`~warpvol.march.params.RayParams`,
    :class:`~warpvol.march.params.PropertyParams` and geometry); only the volume argument differs
    (:class:`~warpvol.march.slab.SlabVolume`).
    """

    def __init__(self, level, slab, data: np.ndarray, device=None):
        import warp as wp  # noqa: PLC0415

        from ..march.params import VolumeGeometry  # noqa: PLC0415
        from ..march.mesh import MeshUploads  # noqa: PLC0415
        from ..march.slab import SlabVolume  # noqa: PLC0415
        from ..renderer import _device  # noqa: PLC0415

        self.level, self.slab = level, slab
        self.device = _device(device)
        self.geometry = VolumeGeometry(level)
        want = tuple(b - a for a, b in zip(slab.read_start, slab.read_stop))
        if tuple(data.shape) != want:
            raise ValueError(f"slab {slab.index} read {data.shape} voxels, expected {want}")
        values = np.ascontiguousarray(data, dtype=np.float32)
        try:
            arr = wp.array(values, dtype=wp.float32, device=self.device, copy=True)
        except Exception as exc:  # noqa: BLE001  (Warp reports a failed allocation as RuntimeError)
            raise MemoryError(_oom_text(slab, values.nbytes, self.device, exc)) from exc
        sv = SlabVolume()
        sv.data = arr
        sv.offset = wp.vec3i(*[int(v) for v in slab.read_start[::-1]])
        sv.dims = wp.vec3i(*[int(v) for v in level.dims])
        sv.own_lo = wp.vec3d(*slab.own_lo)
        sv.own_hi = wp.vec3d(*slab.own_hi)
        self.volume = sv
        self._tf_key, self._lut = None, None
        self._meshes = MeshUploads(self.device)
        self._lock = threading.Lock()

    def render(self, camera, settings, tf, *, stats: bool = False):
        """The slab's partial image: (H, W, 4) float32 premultiplied RGBA, alpha 0 where the
        slab adds nothing. ``settings`` must already be a slab's (see DistributedRenderer).
        ``stats=True`` also returns the (H, W, 3) counts (samples, lookups, lattice steps marched)."""
        import warp as wp  # noqa: PLC0415

        from ..march import get_kernel, launch_dim  # noqa: PLC0415
        from ..march.params import property_params, ray_params  # noqa: PLC0415
        from ..modes.registry import SKIP_MODES  # noqa: PLC0415
        from ..transfer import LUT_SIZE  # noqa: PLC0415

        cfg = dataclasses.replace(settings.config(), slab=True, stats=bool(stats))
        step = check_step(settings.step_for(self.level.spacing), self.geometry.chord, settings.max_samples)
        with self._lock:
            key = _tf_token(tf)
            if key != self._tf_key:
                self._lut = wp.array(tf.lut(), dtype=wp.vec4, device=self.device)
                self._tf_key = key
            pp = property_params(settings.appearance, tf, LUT_SIZE, self.geometry, step, 1.0)
            rp = ray_params(camera, settings.width, settings.height, self.geometry, step, settings.seed,
                            settings.max_samples, clip=self._meshes.clipping(settings))
            out = wp.empty((settings.height, settings.width), dtype=wp.vec4, device=self.device)
            counts = wp.empty((*out.shape, 3), dtype=wp.int32, device=self.device) if stats else None
            wp.launch(get_kernel(cfg), dim=launch_dim(out.shape), device=self.device,
                      inputs=[self.volume, rp, pp, SKIP_MODES["none"].maps(), self._lut, out, counts, None])
        image = out.numpy().reshape(settings.height, settings.width, 4)
        return (image, counts.numpy()) if stats else image


def _tf_token(tf):
    return (tf.color_values.tobytes(), tf.colors.tobytes(), tf.opacity_values.tobytes(), tf.opacities.tobytes(),
            tf.opacity_unit_distance)


def _oom_text(slab, nbytes, device, exc) -> str:
    budget = ""
    if getattr(device, "is_cuda", False):
        budget = f" ({device.free_memory / 2**30:.2f} GiB free of {device.total_memory / 2**30:.2f} GiB)"
    return (f"slab {slab.index} ({slab.read_start}..{slab.read_stop} voxels (z, y, x), {nbytes / 2**30:.2f} GiB as "
            f"float32) does not fit on {device}{budget} of worker pid {os.getpid()}: {exc}; use more workers "
            "(smaller slabs) or a coarser level")


def render_slab(source, level, slab, camera, settings, tf, device=None) -> np.ndarray:
    """Task: slab ``slab``'s partial image (its voxels read from ``source`` on first use)."""
    key = ("slab", source.token, slab.read_start, slab.read_stop, slab.own_lo, slab.own_hi, str(device))
    sr = _remember(key, lambda: SlabRenderer(level, slab, source.read(slab.read_start, slab.read_stop), device))
    return sr.render(camera, settings, tf)


def over(front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Task: premultiplied ``front`` over ``back``, float32 as the kernel composites (within one
    float32 rounding, 1.2e-7, of float64 arithmetic; 2.5x faster than it for a 1024² frame on a
    CPU core: two passes, no float64 copies)."""
    f = np.asarray(front, dtype=np.float32)
    out = np.subtract(np.float32(1.0), f[..., 3:4]) * np.asarray(back, dtype=np.float32)
    out += f
    return out


def render_frame(source, tf, camera, settings, device=None) -> np.ndarray:
    """Task: one whole frame of the whole volume with a resident :class:`~warpvol.Renderer`
    (frame-parallel movies); ``source`` has ``token`` and ``whole()`` (see :mod:`.sources`)."""
    from ..renderer import Renderer  # noqa: PLC0415

    r = _remember(("frame", source.token, str(device)), lambda: Renderer(source.whole(), tf, device=device))
    with r.lock:
        if _tf_token(r.tf) != _tf_token(tf):
            r.set_transfer_function(tf)
        return r.render(camera, settings)

"""The :class:`StreamingRenderer`: a :class:`~warpvol.Renderer` over a MultiscaleVolume that need not fit.

Per frame (:meth:`StreamingRenderer.render_device`): bricks the prefetch thread finished are
copied into the pool (evicting the least recently used ones the last frame did not touch), the
page tables go to the device, the streamed kernel marches, and the bricks its rays asked for
(plus their missing ancestors, coarsest first) go to the prefetch thread, as many as the pool can
take without evicting a brick the frame used, and, into free slots only, their non-empty
neighbours (the halo: a camera moved by less than a brick then reads nothing).
:meth:`~StreamingRenderer.render` repeats frames until one asks for nothing the pool can take:
*converged*. Every frame says what was read for it (``frame.stats.bytes_read``).
"""

from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np
import warp as wp

from ..camera import Camera
from ..frame import pixel_type
from ..log import logger
from ..march.kernel import launch_dim
from ..march.params import VolumeGeometry, ray_params
from ..march.skipping import fill_block_fields
from ..modes.registry import SKIP_MODES
from ..renderer import Renderer, _device, resolve_transfer_function
from ..settings import RenderSettings
from ..skipmaps.occupancy import occupied_box
from ..transfer import LUT_SIZE, check_float32_domain
from .budget import StreamBudgetError, default_budget, shortfall_text
from .dispatch import StreamedVolume
from .frames import StreamFrame, StreamStats  # noqa: F401  (warpvol.streaming.renderer.StreamStats: the older place)
from .kernel import get_stream_kernel, stream_struct
from .lod import camera_footprint
from .loader import BrickLoader
from .pagetable import PageTable
from .pool import BrickPool, parse_bytes


class StreamingRenderer(Renderer):
    """Renders a :class:`~warpvol.MultiscaleVolume` from a fixed-size pool of bricks on the device.

    ``Renderer(multiscale, memory_budget=...)`` makes one (and ``Renderer(multiscale)`` does when
    level 0 does not fit in memory). Frames sample the pool by exact trilinear interpolation
    (``interpolation="texture"`` is taken as ``"exact"``: there is no texture pool yet); with the
    wanted bricks resident at level 0 a frame equals the in-core ``Renderer(...,
    interpolation="exact")``'s exactly.

    Args:
        volume: A :class:`~warpvol.MultiscaleVolume`, an OME-Zarr path, or a zarr / dask array
            (:func:`~warpvol.open_multiscale`).
        tf, device, settings, **defaults: As :class:`~warpvol.Renderer`.
        memory_budget: Bytes of the brick pool (an int or ``"4 GiB"``); :func:`default_budget`
            when None. Resident bricks never exceed it.
        workers: Prefetch threads reading bricks.

    Attributes:
        pool: The :class:`~warpvol.streaming.pool.BrickPool`.
        table: The :class:`~warpvol.streaming.pagetable.PageTable`.
        loader: The :class:`~warpvol.streaming.loader.BrickLoader` (``loader.log``: every brick read).
        request_log: Every page-table entry handed to the loader, in order.
        frames_to_converge: Frames the last :meth:`render` took.
        coarse_pixels: Pixels of the last :meth:`render` that used coarser data than wanted.
        bricks_read, bytes_read: What the last :meth:`render` read from the store (all its frames;
            a frame's own are ``frame.stats.bytes_read``). 0 once the view's bricks are resident: a
            camera moved by less than a brick (the level hysteresis of :mod:`.lod`, the halo of
            neighbours read into free slots) or a tf edit that only empties bricks reads nothing.
    """

    def __init__(self, volume, tf=None, *, device=None, settings: RenderSettings | None = None,
                 memory_budget=None, workers: int = 4, **defaults):
        from .dispatch import as_multiscale  # noqa: PLC0415

        ms = as_multiscale(volume)
        if memory_budget is None and isinstance(volume, StreamedVolume):
            memory_budget = volume.memory_budget  # e.g. --memory-budget for the viewer
        if settings is not None and not isinstance(settings, RenderSettings):
            raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(settings).__name__}")
        if settings is None and "interpolation" not in defaults:
            defaults["interpolation"] = "exact"
        self.settings = RenderSettings.from_kwargs(settings, **defaults)
        self._lock = threading.RLock()
        self.multiscale = ms
        self.volume = ms.levels[0]  # geometry only (a Level is a GridGeometry, as a Volume is)
        self.device = _device(device)
        self.geometry = VolumeGeometry(self.volume)
        self._vscale = 1.0
        self._property_cache = (None, None)
        self._no_maps = {}
        self._skip_structs = {}
        self.stats = self.depth = None
        self.last_tf_update_ms = None
        # Every size is checked from the levels' metadata before the table or pool is allocated.
        budget = default_budget(self.device) if memory_budget is None else parse_bytes(memory_budget)
        slot_shape = PageTable.slot_shape(ms.levels)
        probe = BrickPool(0, slot_shape, ms.dtype, self.device)
        nslots = budget // probe.slot_bytes
        coarsest = ms.levels[-1].nbricks
        if nslots < coarsest + 8:
            raise ValueError(
                f"memory_budget {budget} bytes holds {nslots} bricks of {probe.slot_bytes} bytes; the coarsest level "
                f"alone has {coarsest} (kept resident) and a frame needs a few more: give at least "
                f"{(coarsest + 8) * probe.slot_bytes} bytes, or a store with more levels (warpvol convert --levels)")
        PageTable.check_size(ms.levels, budget, ms.metadata.get("source") or repr(ms))
        self.table = PageTable(ms, self.device)
        nslots = min(nslots, self.table.size)  # never more slots than bricks
        self.pool = BrickPool(nslots, slot_shape, ms.dtype, self.device)
        self.memory_budget = budget
        self.loader = BrickLoader(ms, self.table, workers)
        self.request_log: list[int] = []
        self._reads = [0, 0]  # bricks and bytes arrived since the last frame was launched
        self._clip = ((), None)  # the last frame's clip planes and crop box (the halo keeps inside them)
        #: Bricks and bytes the last :meth:`render` read from the store (all its frames).
        self.bricks_read = self.bytes_read = 0
        self._frame_no = 0
        self._scheduled = 0
        #: Levels coarser than wanted every sample starts from: raised when the view wants more
        #: bricks than the pool holds, lowered on a camera move when 8x the bricks in use would fit.
        self.bias = 0
        self._last_camera = None
        self.unserved = 0
        self._deferred = 0  # bricks the last frame wanted and left for a later one (max_bricks)
        self._wanted = 0  # most bricks the view wanted at once (bias 0) since the camera last moved
        self.frames_to_converge = None
        self.coarse_pixels = None
        self._proxy = StreamedVolume(ms)  # what tf defaults read: a sample of the values
        self.tf = None
        self.set_transfer_function(tf)
        logger.debug("StreamingRenderer on %s: %r, pool %d slots of %s (%d bytes)", self.device, ms, nslots,
                     slot_shape, self.pool.nbytes)

    # -- what the in-core renderer has and a streamed one does not ------------------------------
    @property
    def texture(self):
        raise AttributeError("a StreamingRenderer keeps bricks in its pool (.pool), not a whole-volume texture")

    @property
    def values(self):
        raise AttributeError("a StreamingRenderer keeps bricks in its pool (.pool), not a whole-volume array")

    def set_transfer_function(self, tf) -> None:
        """Swap the transfer function: which bricks are empty is recomputed from their min/max on
        the next frame, without reading a voxel."""
        tf = resolve_transfer_function(self._proxy, tf)
        check_float32_domain(tf)
        lut = wp.array(tf.lut(), dtype=wp.vec4, device=self.device)
        with self._lock:
            self.tf = tf
            self._lut = lut
            self._skip_structs = {}
            self._property_cache = (None, None)

    def prepare(self, *configs) -> None:
        for cfg in configs:
            cfg = cfg.config() if isinstance(cfg, RenderSettings) else cfg
            wp.load_module(get_stream_kernel(cfg, self.pool.wdtype).module, device=self.device)

    # -- bricks -------------------------------------------------------------------------------
    def _update_emptiness(self, s: RenderSettings) -> bool:
        key = s.skipping
        changed = self.table.set_emptiness(self.tf, key.occupancy, key.isovalue, key.window)
        if changed:
            self._skip_structs = {}
            self._ensure_coarsest()
        return changed

    def _ensure_coarsest(self) -> None:
        """Read the coarsest level's wanted bricks now and pin them: every ray has data to fall back on."""
        t = self.table
        k = len(t.levels) - 1
        entries = [e for e in range(int(t.offsets[k]), int(t.offsets[k + 1]))
                   if t.slot_of[e] < 0 and not t.empty[e]]
        if not entries:
            return
        self.request_log.extend(entries)
        self.loader.request(entries)
        arrived = self.loader.collect(wait=True)
        self._place(arrived, pin=set(entries))

    def _place(self, arrived, pin=frozenset()) -> int:
        """Put arrived bricks into slots; returns how many were dropped for want of a slot."""
        if not arrived:
            return 0
        self._reads[0] += len(arrived)  # read from the store for the next frame (dropped ones too)
        self._reads[1] += sum(int(d.nbytes) for _, d in arrived)
        t, pool = self.table, self.pool
        slots = pool.evictable(self._frame_no)
        arrived = [(e, d) for e, d in arrived if t.slot_of[e] < 0]
        take = min(len(arrived), len(slots))
        use = slots[:take]
        for (entry, _), slot in zip(arrived[:take], use):
            old = pool.owner[slot]
            if old >= 0:
                t.slot_of[old] = -1
            pool.owner[slot] = entry
            pool.last_used[slot] = self._frame_no
            pool.pinned[slot] = entry in pin
            t.slot_of[entry] = slot
        pool.upload(use, [d for _, d in arrived[:take]])
        t.dirty = True
        return len(arrived) - take

    def _schedule(self, requested: np.ndarray, limit: int | None = None) -> int:
        """Hand the loader the requested bricks and their missing ancestors (coarsest first), as many
        as slots not used by the last frame can take and at most ``limit`` (the rest are asked for
        again by a later frame); returns how many were handed over."""
        t = self.table
        inflight = self.loader.in_flight_entries()

        def missing(e):
            e = e[(t.slot_of[e] < 0) & ~t.empty[e]]
            return e[~np.isin(e, inflight)] if inflight.size else e

        direct = missing(np.unique(requested.astype(np.int64)))
        self.unserved = self._deferred = 0
        if not direct.size:
            return 0
        capacity = max(len(self.pool.evictable(self._frame_no)) - self.loader.pending, 0)
        if self.bias == 0:  # what the view wants at the level it asks for: the bricks used and those missing
            used = int(np.count_nonzero((self.pool.last_used == self._frame_no) & ~self.pool.pinned))
            self._wanted = max(self._wanted, used + int(direct.size))
        order = direct.tolist()
        if direct.size > capacity and self.bias < len(t.levels) - 1:
            # The view wants more bricks than the pool holds besides those it uses: from the next
            # frame on every sample starts as many levels coarser as it takes for the wanted
            # bricks' ancestors to fit (8x fewer a level), and those are read now.
            up = direct
            while up.size > capacity and self.bias < len(t.levels) - 1:
                up = t.parents[up]
                up = np.unique(up[up >= 0])
                self.bias += 1
            order = missing(up).tolist()
            logger.debug("stream: %d bricks wanted, %d slots free: level bias now %d", direct.size, capacity,
                         self.bias)
        take = order[:capacity]
        self.unserved = len(order) - len(take)  # for want of slots (what shortfall() reports)
        if limit is not None and len(take) > limit:  # for want of frame time: not a budget shortfall
            self._deferred, take = len(take) - limit, take[:limit]
        elif self.bias == 0 and not self.unserved:
            # The halo: the wanted bricks' non-empty neighbours, into free slots only (never evicting):
            # a camera moved by less than a brick crosses no brick outside it, so it reads nothing.
            free = int(np.count_nonzero(self.pool.owner < 0)) - self.loader.pending - len(take)
            if free > 0:
                halo = missing(t.neighbours(direct))
                halo = halo[~t.cut_away(halo, *self._clip)]  # what the clip planes / crop box cut away is never read
                take += halo[:free].tolist()
        self.request_log.extend(take)
        self.loader.request(take)
        return len(take)

    # -- frames -------------------------------------------------------------------------------
    def _skip_struct(self, s: RenderSettings, skip: str):
        mode = SKIP_MODES[skip]
        if mode.build is None:
            if skip not in self._no_maps:
                self._no_maps[skip] = mode.maps()
            return self._no_maps[skip]
        if skip not in self._skip_structs:
            lev = self.volume
            B = math.gcd(*lev.chunk_shape)
            occ = self.table.occupied_level0()
            for a in range(3):
                occ = np.repeat(occ, lev.chunk_shape[a] // B, axis=a)
            nb = tuple(-(-n // B) for n in lev.shape)
            occ = np.ascontiguousarray(occ[: nb[0], : nb[1], : nb[2]]).astype(np.uint8)
            occ_d = wp.array(occ, dtype=wp.uint8, device=self.device)
            st = mode.maps()
            st.map = mode.map_builder.build(occ_d)
            fill_block_fields(st, B, nb, occupied_box(occ_d))
            self._skip_structs[skip] = st
        return self._skip_structs[skip]

    def _stream_arg(self, cam: Camera, s: RenderSettings):
        sv = stream_struct(self.pool.wdtype)()
        t = self.table
        sv.pool = self.pool.array
        sv.table = t.table
        sv.rep = t.rep
        sv.requests = t.requests
        sv.used = self.pool.used
        sv.frame = self._frame_no
        sv.nlevels = len(t.levels)
        for name, arr in t.level_arrays.items():
            setattr(sv, name, arr)
        sv.lod = float(s.lod_factor)
        sv.bias = int(self.bias)
        fp, parallel = camera_footprint(cam, s.width, s.height)
        w2i = self.volume.world_to_index
        eye = w2i[:3, :3] @ np.asarray(cam.position, dtype=np.float64) + w2i[:3, 3]
        sv.eye = wp.vec3(*map(float, eye))
        sv.i2w = wp.mat33(*map(float, self.volume.index_to_world[:3, :3].reshape(-1)))
        sv.footprint = float(fp)
        sv.parallel = int(parallel)
        return sv

    def render_device(self, camera: Camera | None = None, settings: RenderSettings | None = None, *,
                      out: wp.array | None = None, max_bricks: int | None = None, **kwargs) -> StreamFrame:
        """One frame from the bricks resident now (progressive: no waiting for reads); see
        :meth:`Renderer.render_device`. The bricks it asked for are being read when it returns:
        at most ``max_bricks`` of them (an interactive frame's budget: draw what is resident, and
        refine at rest with a frame without it; :attr:`refining` stays True for those deferred)."""
        if max_bricks is not None and (isinstance(max_bricks, bool) or not isinstance(max_bricks, (int, np.integer))
                                       or max_bricks < 0):
            raise ValueError(f"max_bricks must be a whole number of bricks >= 0 (or None: no limit), got "
                             f"{max_bricks!r}")
        s = self.frame_settings(settings, **kwargs)
        cam = Camera.orbit(self.volume) if camera is None else camera
        if not isinstance(cam, Camera):
            raise TypeError(f"camera must be a warpvol.Camera, got {type(cam).__name__}")
        cfg = s.config()
        if cfg.meshes:  # clip planes and the crop box cut the rays as in core; meshes are not built in
            raise ValueError("streamed volumes do not take meshes yet; render a level that fits in memory "
                             "(ms.to_volume(level)) with a Renderer for those")
        if cfg.interpolation != "exact":
            # No texture pool yet: the pool is sampled by exact trilinear interpolation (never
            # worse than the texture path, which filters with 8-bit weights on CUDA).
            cfg = dataclasses.replace(cfg, interpolation="exact")
        step = self._step(s)
        shape = s.output.shape
        dtype = pixel_type(cfg.output)
        if out is None:
            out = wp.empty(shape, dtype=dtype, device=self.device)
        elif out.shape != shape or out.dtype != dtype or out.device != self.device:
            raise ValueError(f"out must be a {shape} array of {dtype.__name__} on {self.device}, got {out.shape} "
                             f"{out.dtype.__name__} on {out.device}")
        stats = wp.empty((*shape, 3), dtype=wp.int32, device=self.device) if cfg.stats else None
        depth = wp.empty(shape, dtype=wp.float32, device=self.device) if cfg.depth else None
        coarse = wp.empty(shape, dtype=wp.int32, device=self.device)
        with self._lock:
            self._update_emptiness(s)
            if cam != self._last_camera:
                self._relax_bias()
                self._last_camera = cam
                self._wanted = 0
            self._place(self.loader.collect(wait=False))
            self.table.upload()
            (nbricks, nbytes), self._reads = self._reads, [0, 0]
            self._frame_no += 1
            pp = self._property(s, step)
            maps = self._skip_struct(s, cfg.skip)
            sv = self._stream_arg(cam, s)
            sv.coarse = coarse
            self._clip = s.clipping
            # the in-core rays: the same clip planes and crop box cut the same interval (march/clip.py)
            rp = ray_params(cam, s.width, s.height, self.geometry, step, s.seed, s.max_samples, clip=s.clipping)
            wp.launch(get_stream_kernel(cfg, self.pool.wdtype), dim=launch_dim(shape),
                      inputs=[sv, rp, pp, maps, self._lut, out, stats, depth], device=self.device)
            self.pool.refresh_use()  # waits for the frame: its requests and slot use are read now
            self._scheduled = self._schedule(self.table.take_requests(), max_bricks)
        return StreamFrame(out, s, stats, depth, coarse, bytes_read=nbytes, bricks_read=nbricks)

    def _relax_bias(self) -> None:
        # After a camera move, one level finer when 8x the bricks the last frame used would fit in
        # half the pool (a margin against raising it again at once).
        if self.bias > 0:
            used = int(np.count_nonzero((self.pool.last_used == self._frame_no) & ~self.pool.pinned))
            if 8 * used <= (self.pool.nslots - int(self.pool.pinned.sum())) // 2:
                self.bias -= 1

    def wait_for_bricks(self) -> int:
        """Wait for the bricks being read and put them in the pool (the next frame uses them);
        returns how many arrived."""
        with self._lock:
            arrived = self.loader.collect(wait=True)
            self._place(arrived)
            return len(arrived)

    @property
    def refining(self) -> bool:
        """True while bricks the last frame asked for are still being read (another frame will be sharper)."""
        return self._scheduled > 0 or self._deferred > 0 or self.loader.pending > 0

    def render(self, camera: Camera | None = None, settings: RenderSettings | None = None, *,
               max_frames: int = 16, strict: bool = False, **kwargs) -> np.ndarray:
        """Render until converged (a frame that asks for nothing the pool can take) and return it.

        :attr:`frames_to_converge` and :attr:`coarse_pixels` describe the result; see
        :meth:`Renderer.render`. When the result is not the full-detail frame (the wanted bricks do
        not fit in the pool, so ``coarse_pixels > 0``, or ``max_frames`` ran out while refining) a
        warning says so and which ``memory_budget`` would hold them; ``strict=True`` raises
        :class:`StreamBudgetError` instead.
        """
        nbricks = nbytes = 0
        for i in range(max_frames):
            frame = self.render_device(camera, settings, **kwargs)
            nbricks, nbytes = nbricks + frame.bricks_read, nbytes + frame.bytes_read
            if not self.refining:
                break
            self.wait_for_bricks()
        self.frames_to_converge = i + 1
        self.bricks_read, self.bytes_read = nbricks, nbytes
        st = dataclasses.replace(frame.stats, bricks_read=nbricks, bytes_read=nbytes)
        self.coarse_pixels = st.coarse_pixels
        with self._lock:
            self.stats = st if frame.stats_array is not None else None
            self.depth = frame.depth
        problem = self.shortfall()
        if problem:
            if strict:
                raise StreamBudgetError(problem)
            import warnings  # noqa: PLC0415

            warnings.warn(problem, stacklevel=2)
        return frame.numpy()

    def shortfall(self, frame: StreamFrame | None = None) -> str | None:
        """Why the last frame (of :meth:`render`, or ``frame``, the last :meth:`render_device`) is not
        the full-detail one, with the budget it needs; None when it is."""
        source = self.multiscale.metadata.get("source") or "the volume"
        coarse = self.coarse_pixels if frame is None else frame.coarse_pixels
        if self.refining:
            return (f"{source}: not converged (bricks are still being read): {coarse} pixels are drawn from coarser "
                    "levels than wanted; render more frames (render(..., max_frames=...))")
        if not coarse or not (self.bias > 0 or self.unserved > 0):
            return None
        return shortfall_text(self, coarse)

    def render_batch(self, cameras, settings: RenderSettings | None = None, **kwargs) -> np.ndarray:
        """Each camera rendered to convergence (one launch per camera), stacked (N, H, W, 4)."""
        cams = list(cameras)
        if not cams:
            raise ValueError("render_batch needs at least one camera")
        return np.stack([self.render(c, settings, **kwargs) for c in cams])

    def render_many(self, cameras, settings: RenderSettings | None = None, *, reuse_buffers: bool = False,
                    **kwargs):
        """A generator of converged frames, one per camera (see :meth:`Renderer.render_many`)."""
        s = self.frame_settings(settings, **kwargs)
        if s.stats or s.depth:
            raise ValueError("render_many does not record stats or depth; use render for those frames")

        def frames():
            for cam in cameras:
                yield self.render(cam, s)

        return frames()

    def close(self) -> None:
        """Stop the prefetch threads."""
        self.loader.close()

    def __del__(self):
        loader = self.__dict__.get("loader")
        if loader is not None:
            loader._pool.shutdown(wait=False, cancel_futures=True)

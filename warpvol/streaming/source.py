"""The brick stream: a :class:`~warpvol.Renderer`'s volume source over a MultiscaleVolume that need not fit.

Per frame (:meth:`BrickStream.begin_frame` / :meth:`BrickStream.end_frame`, around the
renderer's launch): bricks the prefetch thread finished are copied into the pool (evicting the
least recently used ones the last frame did not touch), the page tables go to the device, the
streamed kernel marches, and the bricks its rays asked for (plus their missing ancestors,
coarsest first) go to the prefetch thread, as many as the pool can take without evicting a
brick the frame used, and, into free slots only, their non-empty neighbours (the halo: a camera
moved by less than a brick then reads nothing). :meth:`~BrickStream.still` (what
:meth:`Renderer.render` asks) repeats frames until one asks for nothing the pool can take:
*converged*. Every frame says what was read for it (``frame.stats.bytes_read``).
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import warp as wp

from ..camera import Camera
from ..log import logger
from ..march.kernel import launch_dim
from ..march.mesh import MeshUploads
from ..march.skipping import fill_block_fields
from ..modes.registry import SKIP_MODES
from ..settings import RenderSettings
from ..skipmaps.occupancy import occupied_box
from .budget import StreamBudgetError, default_budget, shortfall_text
from .dispatch import StreamedVolume, as_multiscale
from .frames import StreamFrame
from .kernel import STREAMED, get_stream_kernel, stream_struct
from .lod import camera_footprint
from .loader import BrickLoader
from .pagetable import PageTable
from .pool import BrickPool, parse_bytes

_POOL_ONLY = "a streamed Renderer keeps bricks in its pool (.pool), not a whole-volume {}"


class BrickStream:
    """A fixed-size pool of bricks on the device and the page tables over a
    :class:`~warpvol.MultiscaleVolume`: the source of a streamed :class:`~warpvol.Renderer`
    (the protocol of :mod:`warpvol.sources`).

    Args:
        volume: A :class:`~warpvol.MultiscaleVolume`, an OME-Zarr path, or a
            :class:`~warpvol.streaming.dispatch.StreamedVolume` (whose ``memory_budget`` is used
            when none is given).
        device: The Warp device. lock: the renderer's lock.
        memory_budget: Bytes of the brick pool (an int or ``"4 GiB"``); :func:`default_budget`
            when None. Resident bricks never exceed it.
        workers: Prefetch threads reading bricks.
    """

    support = STREAMED
    progressive = True  # frames refine as bricks arrive
    frame_options = {"render_device": ("max_bricks",), "render": ("max_frames", "strict")}
    exports = frozenset({"pool", "table", "loader", "request_log", "memory_budget", "multiscale", "bias", "unserved",
                         "frames_to_converge", "coarse_pixels", "bricks_read", "bytes_read", "shortfall",
                         "_frame_no", "_wanted", "_proxy"})
    absent = {"texture": _POOL_ONLY.format("texture"), "values": _POOL_ONLY.format("array")}
    value_scale = 1.0
    last_tf_update_ms = None

    def __init__(self, volume, *, device, lock, memory_budget=None, workers: int = 4):
        ms = as_multiscale(volume)
        if memory_budget is None and isinstance(volume, StreamedVolume):
            memory_budget = volume.memory_budget  # e.g. --memory-budget for the viewer
        self._lock = lock
        self.multiscale = ms
        self.volume = ms.levels[0]  # geometry only (a Level is a GridGeometry, as a Volume is)
        self.device = device
        self._no_maps = {}
        self._skip_structs = {}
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
        self._meshes = MeshUploads(self.device)
        #: Bricks and bytes the last :meth:`still` read from the store (all its frames).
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
        self._frame = None  # (coarse array, bricks, bytes) of the frame being made
        # what tf defaults read: a sample of the values
        self._proxy = self.value_source = volume if isinstance(volume, StreamedVolume) else StreamedVolume(ms)
        logger.debug("stream on %s: %r, pool %d slots of %s (%d bytes)", self.device, ms, nslots, slot_shape,
                     self.pool.nbytes)

    # -- the protocol (warpvol.sources.VolumeSource) --------------------------------------------
    def options(self, call: str, kwargs: dict) -> dict:
        """This call's options (popped from ``kwargs``), checked."""
        opts = {k: kwargs.pop(k) for k in self.frame_options.get(call, ()) if k in kwargs}
        mb = opts.get("max_bricks")
        if mb is not None and (isinstance(mb, bool) or not isinstance(mb, (int, np.integer)) or mb < 0):
            raise ValueError(f"max_bricks must be a whole number of bricks >= 0 (or None: no limit), got {mb!r}")
        return opts

    def frame_config(self, cfg):
        self.support.check(cfg)  # clip planes and the crop box cut the rays as in core
        if "texture" in self.support.instead(cfg):
            cfg = dataclasses.replace(cfg, interpolation="exact")
        return cfg

    def kernel(self, cfg):
        return get_stream_kernel(cfg, self.pool.wdtype)

    def changed_tf(self) -> None:
        """Which bricks are empty is recomputed from their min/max on the next frame, without reading a voxel."""
        self._skip_structs = {}

    def begin_frame(self, r, s: RenderSettings, cfg, step: float, cam, shape, options):
        coarse = wp.empty(shape, dtype=wp.int32, device=self.device)
        self._update_emptiness(s, r.tf)
        if cam != self._last_camera:
            self._relax_bias()
            self._last_camera = cam
            self._wanted = 0
        self._place(self.loader.collect(wait=False))
        self.table.upload()
        (nbricks, nbytes), self._reads = self._reads, [0, 0]
        self._frame_no += 1
        maps = self._skip_struct(s, cfg.skip)
        sv = self._stream_arg(cam, s)
        sv.coarse = coarse
        self._clip = s.clipping
        self._frame = (coarse, nbricks, nbytes)
        # the in-core rays: the same clip planes, crop box and meshes cut the same interval (march/clip.py)
        return sv, maps, self._meshes.clipping(s)

    def launch(self, cfg, shape, args) -> None:
        wp.launch(self.kernel(cfg), dim=launch_dim(shape), inputs=args, device=self.device)

    def end_frame(self, out, s, stats, depth, options) -> StreamFrame:
        coarse, nbricks, nbytes = self._frame
        self.pool.refresh_use()  # waits for the frame: its requests and slot use are read now
        self._scheduled = self._schedule(self.table.take_requests(), options.get("max_bricks"))
        return StreamFrame(out, s, stats, depth, coarse, bytes_read=nbytes, bricks_read=nbricks)

    def still(self, r, camera, settings, kwargs, options):
        """Frames until converged (one that asks for nothing the pool can take): the last, and its stats."""
        nbricks = nbytes = 0
        for i in range(options.get("max_frames", 16)):
            frame = r.render_device(camera, settings, **kwargs)
            nbricks, nbytes = nbricks + frame.bricks_read, nbytes + frame.bytes_read
            if not self.refining:
                break
            self.wait_for_bricks()
        self.frames_to_converge = i + 1
        self.bricks_read, self.bytes_read = nbricks, nbytes
        st = dataclasses.replace(frame.stats, bricks_read=nbricks, bytes_read=nbytes)
        self.coarse_pixels = st.coarse_pixels
        return frame, (st if frame.stats_array is not None else None)

    def after_still(self, r, options) -> None:
        """Warn (or with ``strict=True`` raise :class:`StreamBudgetError`) when the frame is not full detail."""
        problem = self.shortfall()
        if problem:
            if options.get("strict", False):
                raise StreamBudgetError(problem)
            warnings.warn(problem, stacklevel=3)  # the caller of Renderer.render

    # -- bricks -------------------------------------------------------------------------------
    def _update_emptiness(self, s: RenderSettings, tf) -> bool:
        changed = self.table.set_emptiness(tf, s.skipping)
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

    def close(self) -> None:
        """Stop the prefetch threads."""
        self.loader.close()

    def __del__(self):
        loader = self.__dict__.get("loader")
        if loader is not None:
            loader._pool.shutdown(wait=False, cancel_futures=True)

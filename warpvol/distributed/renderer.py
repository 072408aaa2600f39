""":class:`DistributedRenderer`: sort-last rendering of one volume over the workers of a Dask cluster."""

from __future__ import annotations

import logging
import uuid
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..settings import RenderSettings
from ..support import FEATURES, SUPPORTED, PathSupport, Refused
from .decompose import apron_for, kd_decompose, occupied_bricks, visibility_order
from .sources import ArraySource, MemorySource, StoreSource, brick_ranges_of, level_of_volume

__all__ = ["DistributedRenderer", "resolve_source"]

logger = logging.getLogger("warpvol")

_NO_COUNTS = Refused("use a Renderer for those frames", "a DistributedRenderer records no stats or depth")
#: What sort-last slabs take (warpvol/support.py), asked of the settings (a composite config
#: switches depth off). Adding a scene feature is its entry here plus the slab kernel's code.
SORT_LAST = PathSupport("sort-last slabs", "sort-last slabs", {
    **dict.fromkeys(FEATURES, SUPPORTED),
    "blending": Refused("render other blendings frame-parallel (write_orbit(..., client=client)) or with a Renderer",
                        "partial images composite with 'over': blending='composite' only"),
    "texture": Refused("leave it out or pass interpolation='exact'",
                       "slabs sample with interpolation='exact', the whole volume's trilinear at global indices"),
    "stats": _NO_COUNTS, "depth": _NO_COUNTS,
    "batched": Refused("render the cameras in turn (render_many)"),
    # Clip planes, the crop box and meshes cut each slab's rays as they cut the whole volume's: the
    # slab keeps the owned part of the clipped lattice (march/slab.py counts from its first
    # sample), and the slab that owns a mesh hit draws its colour under its partial.
    "labels": Refused("render the label map with a Renderer"),
    "channels": Refused("render the channels with a Renderer"),
})


def resolve_source(source, *, brick=None, strict=None, spacing=None, origin=None):
    """(kind, source, level, volume) for what :class:`DistributedRenderer` takes: ``"store"`` (an
    OME-Zarr path or a MultiscaleVolume opened from one), ``"array"`` (a dask / zarr array, or a
    MultiscaleVolume wrapping one) or ``"memory"`` (a Volume or what :func:`~warpvol.as_volume` takes).
    ``volume`` is the MultiscaleVolume or Volume (for value ranges and default cameras)."""
    import os  # noqa: PLC0415

    from ..inputs import as_volume  # noqa: PLC0415
    from ..multiscale import MultiscaleVolume, open_multiscale  # noqa: PLC0415
    from ..volume import Volume  # noqa: PLC0415

    if isinstance(source, (str, os.PathLike)) and os.fspath(source).rstrip("/").endswith(".zarr"):
        source = open_multiscale(source, strict=strict)
    if _chunked(source):
        if brick is not None:
            raise ValueError("brick= is for in-memory volumes; a chunked array's bricks are its chunks (rechunk it)")
        source = open_multiscale(source, strict=strict, spacing=spacing, origin=origin)
    if isinstance(source, MultiscaleVolume):
        path = source.metadata.get("source")
        reader_array = getattr(source._reader, "_array", None)  # a wrapped dask / zarr array
        if path and os.path.exists(str(path)):
            return "store", StoreSource(path, strict=source.strict), source.level(0), source
        if reader_array is not None:
            return "array", ArraySource(reader_array, source.level(0)), source.level(0), source
        raise ValueError("this MultiscaleVolume has neither a store path nor an array the workers can read; open it "
                         "with wv.open_multiscale(path or dask array)")
    vol = source if isinstance(source, Volume) else as_volume(source, "DistributedRenderer", spacing=spacing,
                                                               origin=origin)
    return "memory", None, level_of_volume(vol, 32 if brick is None else brick), vol


def _chunked(obj) -> bool:
    from ..io.zarr_chunks import is_chunked_array  # noqa: PLC0415

    return is_chunked_array(obj)


class DistributedRenderer:
    """Renders one volume split over the workers of a Dask cluster (sort-last), like :class:`~warpvol.Renderer`.

    The level-0 brick grid is cut into ``parts`` convex slabs by a k-d split balanced on the
    bricks the transfer function makes visible; slab i belongs to one worker, which reads its
    bricks (plus an apron of a few voxels) from the source itself and keeps them on its device.
    Each frame, every worker renders its slab's samples of the global lattice to a float32
    premultiplied RGBA partial, and a tree of ``over`` tasks (the k-d tree, children in the
    camera's visibility order) composites them; the driver receives one image.

    Args:
        client: A ``distributed.Client``.
        source: An OME-Zarr path or :class:`~warpvol.MultiscaleVolume`, a dask or zarr array
            (z, y, x; its chunks are the bricks), or an in-memory :class:`~warpvol.Volume` /
            NumPy array (cut into ``brick``-voxel bricks on the driver; each task carries its slab).
        tf: :class:`~warpvol.TransferFunction` or preset name (required for a store or array:
            picking a default would read the data).
        parts: Number of slabs P; the number of workers when omitted. At most the number of bricks.
        device: Warp device on the workers (``"cuda"`` with one GPU per worker, as dask-cuda
            starts them); Warp's default when omitted.
        settings, **defaults: As :class:`~warpvol.Renderer` (``interpolation`` defaults to
            ``"exact"``, the only one slabs use).
        brick: Brick edge (voxels, or (x, y, z)) of an in-memory volume; 32 when omitted.

    What differs from :class:`~warpvol.Renderer`: only ``blending="composite"`` (the "over"
    of partials is composite's); slabs march without empty-space skipping (skipping is lossless,
    so the image is the same) and without early ray termination (a slab cannot know what lies in
    front of it: the result then differs from a single-process render *with* termination by at
    most ``1 - early_termination`` in opacity, 1/512 by default); no stats or depth.
    """

    def __init__(self, client, source, tf=None, *, parts: int | None = None, device=None,
                 settings: RenderSettings | None = None, brick=None, strict=None, spacing=None, origin=None,
                 **defaults):
        from ..renderer import resolve_transfer_function  # noqa: PLC0415
        from .cluster import check_workers  # noqa: PLC0415

        self.client = client
        self.device = device
        self.reports = check_workers(client, device)  # before any data is read
        kind, src, self.level, self.volume = resolve_source(source, brick=brick, strict=strict, spacing=spacing,
                                                            origin=origin)
        if tf is None and kind != "memory":
            raise ValueError("give tf (a TransferFunction or preset name) for a store or array source; the default "
                             "transfer function would have to read the whole volume")
        self.tf = resolve_transfer_function(self.volume, tf)
        defaults.setdefault("interpolation", "exact")
        self.settings = RenderSettings.from_kwargs(settings, **defaults)
        self._check(self.settings)
        if kind == "memory":
            ranges = brick_ranges_of(self.volume.data, self.level.chunk_shape)
        else:
            ranges = self.volume.brick_ranges(0)
        P = len(self.reports) if parts is None else parts
        self.tree, self.slabs = kd_decompose(self.level, occupied_bricks(ranges, self.tf), P, apron_for(True))
        self._check_budget()
        token = uuid.uuid4().hex
        self._sources = []
        for sl in self.slabs:
            if kind == "memory":
                box = tuple(slice(a, b) for a, b in zip(sl.read_start, sl.read_stop))
                self._sources.append(MemorySource(self.volume.data[box], sl.read_start, sl.read_stop, token))
            else:
                self._sources.append(src)
        self.kind = kind
        #: Seconds between checks that the workers a frame is pinned to are alive.
        self.poll_s = 0.5
        self._owners = {}
        self._scattered = {}  # slab -> (worker, future of its MemorySource)
        self._assign()

    # -- set-up ---------------------------------------------------------------------------------
    def _check(self, s: RenderSettings) -> None:
        if not isinstance(s, RenderSettings):
            raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(s).__name__}")
        SORT_LAST.check(s)

    def _check_budget(self) -> None:
        for addr, info in self.reports.items():
            free = info.get("free_memory")
            big = max(self.slabs, key=lambda sl: sl.nbytes32)
            if free is not None and big.nbytes32 > free:
                raise MemoryError(f"{big!r} needs {big.nbytes32 / 2**30:.2f} GiB as float32 but worker {addr} has "
                                  f"{free / 2**30:.2f} GiB free on {info.get('device')}; use more workers (parts=) "
                                  "or a coarser level")

    def _assign(self, gone=frozenset()) -> dict:
        """slab -> worker address: kept while the worker lives; a slab whose worker left goes to
        the live worker holding the fewest slabs (it reads the slab from the source). ``gone``:
        workers known to have left that the scheduler may still list."""
        from .cluster import live_workers  # noqa: PLC0415

        live = sorted(set(live_workers(self.client)) - set(gone))
        if not live:
            raise RuntimeError("the Dask cluster has no workers left; start some to go on rendering")
        load = {a: 0 for a in live}
        for i, a in list(self._owners.items()):
            if a in load:
                load[a] += 1
            else:
                del self._owners[i]
        for sl in self.slabs:
            if sl.index not in self._owners:
                a = min(live, key=lambda w: (load[w], live.index(w)))
                self._owners[sl.index] = a
                load[a] += 1
        return self._owners

    def frame_settings(self, settings: RenderSettings | None = None, **kwargs) -> RenderSettings:
        """``settings`` (the renderer's when None) with ``kwargs`` applied, validated for slabs."""
        s = (self.settings if settings is None else settings).replace(**kwargs)
        self._check(s)
        return s

    def set_transfer_function(self, tf) -> None:
        """Use ``tf`` from the next frame on (the slabs keep the split made for the first one)."""
        from ..renderer import resolve_transfer_function  # noqa: PLC0415

        self.tf = resolve_transfer_function(self.volume, tf)

    # -- frames -----------------------------------------------------------------------------------
    def submit(self, camera: Camera | None = None, settings: RenderSettings | None = None, **kwargs):
        """Send one frame's tasks; returns the Dask future of its float32 premultiplied image.

        Slab tasks are pinned to their worker (strictly: Dask's work stealing would otherwise
        move a slab to a second worker, which would read it again and keep a second copy). If
        that worker dies, the frame waits; :meth:`render` and :meth:`render_many` notice, give
        its slabs to live workers and send the frame again. A future from here does not."""
        s = self.frame_settings(settings, **kwargs)
        return self._submit(self._camera(camera), s).final

    def _camera(self, camera):
        cam = Camera.orbit(self.volume) if camera is None else camera
        if not isinstance(cam, Camera):
            raise TypeError(f"camera must be a warpvol.Camera, got {type(cam).__name__}")
        return cam

    def _submit(self, cam, s):
        from .worker import over, render_slab  # noqa: PLC0415

        slab_s = s.replace(skip="none", early_termination=None, pixel="float32")
        owners, sources = self._place()
        frame = uuid.uuid4().hex[:12]
        parts = {}
        for sl in self.slabs:
            src = sources[sl.index]
            parts[sl.index] = self.client.submit(
                render_slab, src, self.level, sl, cam, slab_s, self.tf, self.device, key=f"warpvol-slab-{frame}-{sl.index}",
                workers=[owners[sl.index]], allow_other_workers=False, pure=False)
        tasks = list(parts.values())

        def reduce(node):
            if isinstance(node, (int, np.integer)):
                return parts[int(node)]
            front, back = reduce(node[0]), reduce(node[1])
            tasks.append(self.client.submit(over, front, back, key=f"warpvol-over-{frame}-{len(tasks)}", pure=False))
            return tasks[-1]

        final = reduce(visibility_order(self.tree, cam, self.level.world_to_index))
        return _Frame(cam, s, final, tasks, dict(owners))

    def _place(self, tries: int = 4):
        """(owners, sources) of every slab. Scattering to a worker that has just left fails before
        the scheduler lists it as gone (a KeyError or a closed connection): that worker is left
        out and the slabs placed again, a few times."""
        gone = set()
        for attempt in range(tries):
            owners = self._assign(gone)
            sources, lost = {}, None
            try:
                for sl in self.slabs:
                    lost = owners[sl.index]  # the worker being sent to, should it fail
                    sources[sl.index] = self._slab_source(sl, lost)
                return owners, sources
            except (KeyError, OSError, TimeoutError) as exc:  # distributed's CommClosedError is an OSError
                if attempt == tries - 1:
                    raise RuntimeError(f"could not send the slabs to the cluster's workers ({exc!r}); "
                                       "the cluster keeps losing workers") from exc
                logger.warning("worker %s left while its slab was sent (%r); placing the slabs again", lost, exc)
                gone.add(lost)
                self._owners = {i: a for i, a in self._owners.items() if a != lost}
        raise AssertionError("unreachable")

    def _slab_source(self, sl, owner):
        """What a slab task reads from. In-memory voxels are sent to the slab's worker once (not
        with every frame) and again only when the slab moved to another worker."""
        if self.kind != "memory":
            return self._sources[sl.index]
        held = self._scattered.get(sl.index)
        if held is None or held[0] != owner or held[1].status != "finished":
            fut = self.client.scatter(self._sources[sl.index], workers=[owner], hash=False)
            self._scattered[sl.index] = held = (owner, fut)
        return held[1]

    def _result(self, frame) -> np.ndarray:
        """The frame's image; sent again (to live workers) if a worker it was pinned to left."""
        from distributed.client import FutureCancelledError  # noqa: PLC0415

        from .cluster import live_workers  # noqa: PLC0415

        resent = 0
        while True:
            try:
                return _finish(frame.final.result(timeout=self.poll_s), frame.settings)
            except FutureCancelledError as exc:  # a result lost with its worker, not re-run by Dask
                resent += 1
                if resent > 3:
                    raise RuntimeError(f"a frame was lost {resent} times ({exc}); the cluster keeps losing workers") \
                        from exc
                logger.warning("a frame was lost with a worker (%s); sending it again", exc)
                frame = self._submit(frame.camera, frame.settings)
                continue
            except TimeoutError:
                live = live_workers(self.client)
                if all(a in live for a in frame.owners.values()):
                    continue  # still rendering
                self.client.cancel(frame.tasks)
                lost = sorted({a for a in frame.owners.values() if a not in live})
                logger.warning("worker(s) %s left; sending the frame's slabs to live workers", ", ".join(lost))
                frame = self._submit(frame.camera, frame.settings)

    def render(self, camera: Camera | None = None, settings: RenderSettings | None = None, **kwargs) -> np.ndarray:
        """One frame on the driver: (H, W, 4) float32 premultiplied RGBA, or uint8 as :meth:`Renderer.render`."""
        s = self.frame_settings(settings, **kwargs)
        return self._result(self._submit(self._camera(camera), s))

    def render_many(self, cameras, settings: RenderSettings | None = None, *, in_flight: int = 3,
                    reuse_buffers: bool = False, **kwargs):
        """A generator of frames in camera order (as :meth:`render`), ``in_flight`` frames sent ahead.

        ``reuse_buffers`` is taken for :meth:`Renderer.render_many`'s signature: every frame here
        is an array of its own either way."""
        s = self.frame_settings(settings, **kwargs)
        if in_flight < 1:
            raise ValueError(f"in_flight must be at least 1 frame, got {in_flight!r}")
        return _ordered(self, iter(cameras), s, int(in_flight))

    def close(self) -> None:
        """Free the slabs on the workers (their resident copies and device memory)."""
        from .worker import forget_resident  # noqa: PLC0415

        tokens = sorted({src.token for src in self._sources})
        self.client.cancel([fut for _, fut in self._scattered.values()])
        self._scattered.clear()
        self.client.run(forget_resident, tokens)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self) -> str:
        return f"DistributedRenderer({len(self.slabs)} slabs over {len(set(self._owners.values()))} workers, {self.level!r})"


@dataclass
class _Frame:
    camera: Camera
    settings: RenderSettings
    final: object  # the future of the composited image
    tasks: list  # every future of the frame (to cancel them)
    owners: dict  # slab -> worker it was pinned to


def _ordered(dr, cameras, s, in_flight):
    queue = deque()
    for cam in cameras:
        queue.append(dr._submit(dr._camera(cam), s))
        if len(queue) >= in_flight:
            yield dr._result(queue.popleft())
    while queue:
        yield dr._result(queue.popleft())


def _finish(image: np.ndarray, s: RenderSettings) -> np.ndarray:
    """The composited float32 image as the pixel type asked for (uint8: the kernel's encoding, on the background)."""
    if s.pixel == "float32":
        return image
    c = image.astype(np.float32, copy=True)
    if s.background is not None:
        k = np.float32(1.0) - c[..., 3:4]
        c[..., :3] = c[..., :3] + k * np.asarray(s.background, dtype=np.float32)
        c[..., 3] = 1.0
    return (np.clip(c, 0.0, 1.0) * np.float32(255.0) + np.float32(0.5)).astype(np.uint8)

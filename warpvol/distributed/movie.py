"""Movies on a Dask cluster: frames spread over the workers, or sort-last when the volume is too big.

:func:`write_orbit_distributed` is what ``write_orbit(..., client=client)`` and ``warpvol orbit
--scheduler ADDRESS`` run. Frame-parallel: every worker keeps the whole volume in a resident
:class:`~warpvol.Renderer` and renders whole frames, so a frame is the same bytes
:meth:`Renderer.render_many` makes. A frame's task that was on a worker that died is re-run by
Dask on another worker (tasks are pure functions of the camera): the movie is the same.
"""

from __future__ import annotations

import logging
import uuid
from collections import deque

__all__ = ["orbit_frames", "write_orbit_distributed"]

logger = logging.getLogger("warpvol")

PARALLEL = ("auto", "frames", "sort-last")

_RETRIES = 3  # times a frame lost with a worker is sent again


def orbit_frames(client, source, tf, cameras, settings, *, device=None, in_flight: int | None = None):
    """A generator of whole frames rendered on the workers, in camera order.

    ``source``: a :class:`~warpvol.Volume` (scattered to every worker once) or a source of
    :mod:`warpvol.distributed.sources` (each worker reads it whole once). ``in_flight``: frames
    sent ahead (twice the workers when omitted).
    """
    from ..volume import Volume  # noqa: PLC0415
    from .cluster import live_workers  # noqa: PLC0415
    from .sources import VolumeSource  # noqa: PLC0415
    from .worker import render_frame  # noqa: PLC0415

    from distributed.client import FutureCancelledError  # noqa: PLC0415

    cameras = list(cameras)
    volume = source if isinstance(source, Volume) else None
    held = {"source": None}

    def shared():
        # One copy per worker: a worker that dies loses only its copy, a re-run reads another.
        if volume is None:
            return source
        if held["source"] is None or held["source"].status != "finished":
            held["source"] = client.scatter(VolumeSource(volume), broadcast=True, hash=False)
        return held["source"]

    ahead = in_flight or max(2, 2 * len(live_workers(client)))
    movie = uuid.uuid4().hex[:12]

    def submit(i, attempt=0):
        return client.submit(render_frame, shared(), tf, cameras[i], settings, device,
                             key=f"warpvol-frame-{movie}-{i}-{attempt}", pure=False)

    def result(i, fut):
        # Dask re-runs a task whose worker died; a frame whose result or input was lost with it
        # can come back cancelled instead: it is sent again (a pure function of the camera).
        for attempt in range(1, _RETRIES + 1):
            try:
                return fut.result()
            except FutureCancelledError as exc:
                logger.warning("frame %d was lost with a worker (%s); sending it again", i, exc)
                fut = submit(i, attempt)
        return fut.result()

    def frames():
        queue = deque()
        for i in range(len(cameras)):
            queue.append((i, submit(i)))
            if len(queue) >= ahead:
                yield result(*queue.popleft())
        while queue:
            yield result(*queue.popleft())

    return frames()


def write_orbit_distributed(client, volume, path, tf=None, *, frames: int, fps: float, azimuth: float,
                            elevation: float, zoom: float, device=None, progress: bool = True, settings=None,
                            parallel: str = "auto", **setting_kwargs):
    """``write_orbit`` on a cluster (see :func:`warpvol.write_orbit`; ``volume`` may also be an
    OME-Zarr path, a MultiscaleVolume or a dask array).

    ``parallel``: ``"frames"`` (whole frames per worker), ``"sort-last"`` (a
    :class:`DistributedRenderer`), or ``"auto"``: frames when the volume fits half the smallest
    worker's budget (free GPU memory on CUDA, its Dask memory limit otherwise), sort-last when not.
    """
    from ..camera import orbit_cameras  # noqa: PLC0415
    from ..movie_file import _check_fps, check_frames, check_movie, check_movie_path, write_movie  # noqa: PLC0415
    from ..renderer import Renderer, check_volume, resolve_transfer_function  # noqa: PLC0415
    from ..settings import RenderSettings  # noqa: PLC0415
    from .cluster import check_workers, worker_budget  # noqa: PLC0415
    from .renderer import DistributedRenderer, resolve_source  # noqa: PLC0415

    if parallel not in PARALLEL:
        raise ValueError(f"parallel must be one of {', '.join(PARALLEL)}, got {parallel!r}")
    if isinstance(volume, Renderer):
        raise ValueError("write_orbit(..., client=...) takes the volume (or its store), not a Renderer: the workers "
                         "make their own")
    path = check_movie_path(path)
    fps = _check_fps(fps, path.suffix.lower())
    check_frames(frames)
    for name in ("pixel", "dtype"):
        if setting_kwargs.get(name, "uint8") != "uint8":
            raise ValueError(f"movies are made of uint8 frames; {name}={setting_kwargs[name]!r} cannot be used")
    setting_kwargs.pop("dtype", None)
    setting_kwargs["pixel"] = "uint8"
    if settings is not None and not isinstance(settings, RenderSettings):
        raise TypeError(f"settings must be a warpvol.RenderSettings, got {type(settings).__name__}")
    s = RenderSettings.from_kwargs(settings, **setting_kwargs)
    check_movie(path, s.width, s.height, frames, fps)
    reports = check_workers(client, device)
    kind, src, level, vol = resolve_source(volume)
    if kind == "memory":
        check_volume(vol, "write_orbit")
    elif tf is None:
        raise ValueError("give tf (a TransferFunction or preset name) for a store or array source")
    tf = resolve_transfer_function(vol, tf)
    cameras = orbit_cameras(vol, int(frames), azimuth=azimuth, elevation=elevation, zoom=zoom)
    fits = level.nbytes * 2 <= worker_budget(client, reports, device)  # values + texture
    mode = parallel if parallel != "auto" else ("frames" if fits else "sort-last")
    logger.info("write_orbit on %d workers: %s (level 0 is %.1f MiB)", len(reports), mode, level.nbytes / 2**20)
    if mode == "frames":
        images = orbit_frames(client, vol if kind == "memory" else src, tf, cameras, s, device=device)
    else:
        if s.interpolation != "exact":
            logger.info("sort-last movie: slabs sample with interpolation='exact' (asked: %r)", s.interpolation)
        dr = DistributedRenderer(client, volume if kind != "memory" else vol, tf, device=device,
                                 settings=s.replace(interpolation="exact"))
        images = dr.render_many(cameras)
    return write_movie(path, images, fps, n_frames=len(cameras), progress=progress)

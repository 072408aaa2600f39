"""Frame timing of warpvol for the benchmarks, and the orbit cameras they time over (one copy).

:func:`measure` is what every benchmark row comes from. Per frame it records

* ``frame_ms``: host clock of ``Renderer.render`` (march + copy into a new host array);
* ``kernel_ms``: host clock of ``render_device`` + device synchronisation, into one reused buffer;
* ``gpu_ms``: the GPU time of the kernels one ``render_device`` launches, from Warp's activity
  timing (``wp.timing_begin``: events recorded by Warp's native launch right around
  ``cuLaunchKernel``, so the Python set-up stays out; None on CPU), in a loop of its own so its
  bookkeeping stays out of ``kernel_ms``;
* the breakdown, each frame after a synchronisation so the GPU is idle: ``host_ms`` (Python time
  in ``render_device`` before it returns, launch included), ``launch_ms`` (the part spent in the
  launch call itself: :attr:`warpvol.Renderer.last_launch_ms`) and ``copy_ms`` (device → pinned
  host buffer: Warp's activity timing of the memcpy on CUDA, the host clock of the copy on CPU);
* ``mean_samples`` / ``mean_lookups`` / ``mean_steps`` per ray from one extra frame rendered with
  ``stats=True``, so the timed frames carry no counting.

Nothing here asserts or interprets timings; the report does that.
"""

from __future__ import annotations

import time

import warp as wp

import warpvol as wv
from warpvol.metrics import median  # noqa: F401  (the benchmarks' name for it)

#: Elevation (degrees) of every benchmark orbit.
ELEVATION = 15.0
#: Azimuth (degrees) of the first orbit camera: the one images and errors are measured from.
AZIMUTH0 = 30.0


def orbit(volume: wv.Volume, frames: int, *, elevation: float = ELEVATION, zoom: float = 1.0,
          parallel_projection: bool = False) -> list[wv.Camera]:
    """:func:`warpvol.orbit_cameras` from AZIMUTH0 at the benchmarks' elevation."""
    return wv.orbit_cameras(volume, int(frames), azimuth=AZIMUTH0, elevation=elevation, zoom=zoom,
                            parallel_projection=parallel_projection)


def gpu_activity_ms(fn, flag=wp.TIMING_KERNEL) -> float:
    """GPU ms of the ``flag`` activities (kernels, memcpys) that ``fn()`` enqueues on a CUDA device.

    Warp's native launch and memcpy record the events right around the CUDA call, so the host's
    Python work before it is not counted (events recorded here, on an idle GPU, would count it)."""
    wp.timing_begin(cuda_filter=flag)
    try:
        fn()
    finally:
        results = wp.timing_end()
    return sum(r.elapsed for r in results if r.filter & flag)


def time_warpvol(renderer: wv.Renderer, cameras, *, warmup: int = 1, read_back: bool = True,
                 gpu_ms: list | None = None, **render_kwargs) -> tuple[list, list]:
    """Per-camera ms ``(frame_ms, kernel_ms)``: ``render`` (empty unless ``read_back``) and
    ``render_device`` + sync. A list passed as ``gpu_ms`` receives the CUDA-event time of each
    frame's kernel (nothing on CPU). ``warmup`` frames of the first camera run first."""
    cameras = list(cameras)
    dev = renderer.device
    s = renderer.frame_settings(**render_kwargs)
    out = None
    for cam in cameras[:1] * int(warmup):
        out = renderer.render_device(cam, s, out=out).image
        if read_back:
            renderer.render(cam, s)
    kernel = []
    for cam in cameras:
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        renderer.render_device(cam, s, out=out)
        wp.synchronize_device(dev)
        kernel.append((time.perf_counter() - t0) * 1e3)
    for cam in cameras if gpu_ms is not None and wp.get_device(dev).is_cuda else ():
        gpu_ms.append(gpu_activity_ms(lambda c=cam: renderer.render_device(c, s, out=out)))
    full = []
    for cam in cameras if read_back else ():
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        renderer.render(cam, s)
        full.append((time.perf_counter() - t0) * 1e3)
    return full, kernel


def breakdown(renderer: wv.Renderer, cameras, settings: wv.RenderSettings) -> dict:
    """Per-frame host set-up, launch and copy times (lists, ms), the GPU idle before each frame."""
    dev = renderer.device
    out = renderer.render_device(cameras[0], settings).image
    pinned = wp.empty(out.shape, dtype=out.dtype, device="cpu", pinned=wp.get_device(dev).is_cuda)
    host, launch, copy = [], [], []
    for cam in cameras:
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        renderer.render_device(cam, settings, out=out)
        host.append((time.perf_counter() - t0) * 1e3)
        launch.append(renderer.last_launch_ms)
        wp.synchronize_device(dev)
        if wp.get_device(dev).is_cuda:
            copy.append(gpu_activity_ms(lambda: wp.copy(pinned, out), wp.TIMING_MEMCPY))
        else:
            t0 = time.perf_counter()
            wp.copy(pinned, out)
            copy.append((time.perf_counter() - t0) * 1e3)
    return dict(host_ms_all=host, launch_ms_all=launch, copy_ms_all=copy)


def host_work(renderer: wv.Renderer, camera: wv.Camera, settings: wv.RenderSettings, calls: int = 200) -> dict:
    """Host ms per ``render_device`` call, same ``out`` buffer, no synchronisation inside the loop.

    ``busy``: back to back, so the GPU is still marching earlier frames while Python sets up the
    next; ``idle``: a synchronisation before each call (the GPU has nothing queued). On the CPU
    device the march runs inside the call, so these are whole frames there.
    """
    dev = renderer.device
    out = renderer.render_device(camera, settings).image
    wp.synchronize_device(dev)
    busy = []
    for _ in range(int(calls)):
        t0 = time.perf_counter()
        renderer.render_device(camera, settings, out=out)
        busy.append((time.perf_counter() - t0) * 1e3)
    wp.synchronize_device(dev)
    idle = []
    for _ in range(int(calls)):
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        renderer.render_device(camera, settings, out=out)
        idle.append((time.perf_counter() - t0) * 1e3)
    wp.synchronize_device(dev)
    return dict(calls=int(calls), host_busy_ms=median(busy), host_idle_ms=median(idle),
                host_busy_ms_all=busy, host_idle_ms_all=idle)


def ray_stats(renderer: wv.Renderer, camera: wv.Camera, settings: wv.RenderSettings) -> dict:
    """Mean samples / lookups / steps per ray of one separate ``stats=True`` frame."""
    st = renderer.render_device(camera, settings.replace(stats=True, pixel="float32")).stats
    return dict(mean_samples=st.mean_samples, mean_lookups=st.mean_lookups, mean_steps=st.mean_steps)


def measure(renderer: wv.Renderer, cameras, settings: wv.RenderSettings | None = None, *, read_back: bool = True,
            with_breakdown: bool = True, with_stats: bool = True, **kwargs) -> dict:
    """Every timing of one configuration over ``cameras`` (see the module docstring).

    Returns medians (``frame_ms``, ``kernel_ms``, ``gpu_ms``, ``host_ms``, ``launch_ms``,
    ``copy_ms``), the per-frame lists they come from (``*_all``), and the ray statistics.
    """
    cameras = list(cameras)
    s = renderer.frame_settings(settings, **kwargs).replace(stats=False, depth=False)
    gpu = []
    full, kernel = time_warpvol(renderer, cameras, read_back=read_back, gpu_ms=gpu, settings=s)
    rec = dict(frames=len(cameras), frame_ms=median(full), kernel_ms=median(kernel), gpu_ms=median(gpu),
               frame_ms_all=full, kernel_ms_all=kernel, gpu_ms_all=gpu or None)
    if with_breakdown:
        b = breakdown(renderer, cameras, s)
        rec.update(b, host_ms=median(b["host_ms_all"]), launch_ms=median(b["launch_ms_all"]),
                   copy_ms=median(b["copy_ms_all"]))
    if with_stats:
        rec.update(ray_stats(renderer, cameras[0], s))
    return rec

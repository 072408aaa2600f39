"""Frames of many cameras: one launch over a batch (:meth:`warpvol.Renderer.render_batch`,
:func:`batch_frames`), and frames in flight, the march of frame k + 1 overlapping the copy of
frame k to the host (:func:`overlapped_frames`).

Used by :meth:`warpvol.Renderer.render_many`. On a CUDA device two device buffers and two
pinned host buffers are reused across frames; the march runs on the device's stream and each
copy on a second stream, ordered by events. On the CPU frames are simply rendered in turn.
"""

from __future__ import annotations

import dataclasses

import warp as wp

from .camera import Camera
from .frame import Frame, pixel_type, rgba_view
from .limits import INT32_MAX, check_strides
from .march import launch_dim
from .march.params import RayParams, ray_params


def batch_frames(r, cams: list, s):
    """The body of :meth:`~warpvol.Renderer.render_batch` where the source takes camera batches:
    (N, H, W, 4) from one launch over the rays of ``cams`` with settings ``s``."""
    cams = [Camera.orbit(r.volume) if c is None else c for c in cams]
    bad = next((c for c in cams if not isinstance(c, Camera)), None)
    if bad is not None:
        raise TypeError(f"cameras must be warpvol.Camera objects, got {type(bad).__name__}")
    if s.stats or s.depth:
        raise ValueError("render_batch records no stats or depth; use render for those frames")
    cfg = r.source.frame_config(dataclasses.replace(r._config(s), batched=True))
    step = r._step(s)
    shape = (len(cams), s.height, s.width)
    if len(cams) * s.height * s.width > INT32_MAX:  # as width * height for one frame (RenderSettings)
        raise ValueError(f"render_batch of {len(cams)} {s.width}x{s.height} frames is {len(cams) * s.height * s.width} "
                         f"pixels, over the 2**31 - 1 one launch may index; give at most "
                         f"{INT32_MAX // (s.height * s.width)} cameras a batch, or use render_many (one frame at a time)")
    check_strides(f"render_batch of {len(cams)} {s.width}x{s.height} {s.pixel} frames", shape, s.pixel_bytes,
                  "one frame of a batch must stay under 2**31 bytes: use fewer pixels, pixel='uint8' (4 bytes a "
                  "pixel), or render_many (one frame at a time)")
    out = wp.empty(shape, dtype=pixel_type(cfg.output), device=r.device)
    with r._lock:  # skip maps, LUT and shading of one transfer function
        vol, maps, clip = r.source.begin_frame(r, s, cfg, step, None, shape, {})
        pp = r._property(s, step)
        rays = [ray_params(c, s.width, s.height, r.geometry, step, s.seed, s.max_samples, clip=clip)
                for c in cams]
        rays = wp.array(rays, dtype=RayParams, device=r.device)
        wp.launch(r.source.kernel(cfg), dim=launch_dim(shape),
                  inputs=[vol, rays, pp, maps, r._lut, out, None, None], device=r.device)
    return Frame(out, s).numpy()


def overlapped_frames(renderer, cameras, settings, reuse_buffers: bool):
    """Yield host images for ``cameras``; see :meth:`warpvol.Renderer.render_many`."""
    device = renderer.device
    shape = settings.output.shape
    dtype = pixel_type(settings.output.pixel)
    outs = [wp.empty(shape, dtype=dtype, device=device) for _ in range(2)]
    if not device.is_cuda:
        # On the CPU the device arrays are host memory already: nothing to overlap.
        for k, cam in enumerate(cameras):
            img = rgba_view(renderer.render_device(cam, settings, out=outs[k % 2]).image.numpy())
            yield img if reuse_buffers else img.copy()
        return
    pinned = [wp.empty(shape, dtype=dtype, device="cpu", pinned=True) for _ in range(2)]
    hosts = [rgba_view(p.numpy()) for p in pinned]
    compute = device.stream
    copier = wp.Stream(device)
    copied = [None, None]  # event: copy out of outs[k % 2] into pinned[k % 2] finished
    pending = None  # index of the frame whose copy is in flight

    def finish(k):
        wp.synchronize_event(copied[k % 2])
        img = hosts[k % 2]
        return img if reuse_buffers else img.copy()

    try:
        for k, cam in enumerate(cameras):
            b = k % 2
            if copied[b] is not None:
                compute.wait_event(copied[b])  # the buffer's last copy must be done before it is overwritten
            renderer.render_device(cam, settings, out=outs[b])
            marched = compute.record_event()
            copier.wait_event(marched)
            wp.copy(pinned[b], outs[b], stream=copier)
            copied[b] = copier.record_event()
            if pending is not None:
                yield finish(pending)
            pending = k
        if pending is not None:
            yield finish(pending)
    finally:
        # A caller that stops early (break, an exception) must not free buffers a copy still reads.
        wp.synchronize_stream(copier)

"""Frames in flight: the march of frame k + 1 overlaps the copy of frame k to the host.

Used by :meth:`warpvol.Renderer.render_many`. On a CUDA device two device buffers and two
pinned host buffers are reused across frames; the march runs on the device's stream and each
copy on a second stream, ordered by events. On the CPU frames are simply rendered in turn.
"""

from __future__ import annotations

import warp as wp

from .frame import pixel_type, rgba_view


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

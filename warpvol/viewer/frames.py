"""The viewer's only contact with the renderer: build one, swap its transfer function, draw a frame.

Written against today's ``Renderer.render_device(camera, width=..., blending=..., ambient=...)``,
which gives float32 premultiplied RGBA on the device. When ``warpvol.RenderSettings`` lands, ``render_frame``
becomes ``renderer.render(camera, RenderSettings(**settings))`` with ``lighting=Lighting(**...)``
and ``dtype="uint8"`` (composited on ``background`` by the renderer); nothing else changes.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..renderer import Renderer


@wp.kernel
def _rgba_to_rgb8(src: wp.array2d(dtype=wp.vec4), bg: wp.vec3, out: wp.array3d(dtype=wp.uint8)):
    # Premultiplied RGBA over an opaque background, rounded to 8 bits, on the device: the host then
    # copies 3 bytes a pixel instead of 16 and does no per-pixel work (~30 ms at 1024² in NumPy).
    i, j = wp.tid()
    c = src[i, j]
    t = 1.0 - c[3]
    for k in range(3):
        v = wp.clamp(c[k] + t * bg[k], 0.0, 1.0)
        out[i, j, k] = wp.uint8(wp.int32(v * 255.0 + 0.5))


def make_renderer(volume, tf, device=None, block_size: int = 4) -> Renderer:
    return Renderer(volume, tf, device=device, block_size=block_size)


def _kwargs(settings: dict) -> dict:
    kw = {k: settings[k] for k in ("width", "height", "blending", "step", "interpolation", "skip", "shade")}
    kw.update(settings["lighting"])
    if settings.get("isovalue") is not None:
        kw["isovalue"] = settings["isovalue"]
    return kw


def render_frame(renderer: Renderer, camera, settings: dict) -> np.ndarray:
    """(H, W, 3) uint8 RGB on ``settings["background"]``; ``settings`` as from ``state.render_settings``.

    Until the renderer has its own 8-bit path, the composite and rounding run in a small kernel
    here; with ``RenderSettings(dtype="uint8")`` this becomes one ``renderer.render`` call.
    """
    rgba = renderer.render_device(camera, **_kwargs(settings))
    h, w = rgba.shape
    out = wp.empty((h, w, 3), dtype=wp.uint8, device=renderer.device)
    wp.launch(_rgba_to_rgb8, dim=(h, w), inputs=[rgba, wp.vec3(*map(float, settings["background"])), out],
              device=renderer.device)
    return out.numpy()


def mean_samples(renderer: Renderer, camera, settings: dict) -> float:
    """Mean volume samples per ray for this frame (renders it once more, with counters on)."""
    renderer.render_device(camera, **_kwargs(settings), stats=True)
    return renderer.stats.mean_samples


def set_transfer_function(renderer: Renderer, tf) -> None:
    renderer.set_transfer_function(tf)


def tf_update_ms(renderer: Renderer):
    return renderer.last_tf_update_ms

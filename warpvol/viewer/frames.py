"""The viewer's only contact with the renderer: build one, swap its transfer function, draw a frame.

Written against today's ``Renderer.render(camera, width=..., blending=..., ambient=...)`` that
returns float32 premultiplied RGBA. When ``warpvol.RenderSettings`` lands, ``render_frame``
becomes ``renderer.render(camera, RenderSettings(**settings))`` with ``lighting=Lighting(**...)``
and ``dtype="uint8"`` (composited on ``background`` by the renderer); nothing else changes.
"""

from __future__ import annotations

import numpy as np

from ..image import composite, to_uint8
from ..renderer import Renderer


def make_renderer(volume, tf, device=None, block_size: int = 4) -> Renderer:
    return Renderer(volume, tf, device=device, block_size=block_size)


def _kwargs(settings: dict) -> dict:
    kw = {k: settings[k] for k in ("width", "height", "blending", "step", "interpolation", "skip", "shade")}
    kw.update(settings["lighting"])
    if settings.get("isovalue") is not None:
        kw["isovalue"] = settings["isovalue"]
    return kw


def render_frame(renderer: Renderer, camera, settings: dict) -> np.ndarray:
    """(H, W, 3) uint8 RGB on ``settings["background"]``; ``settings`` as from ``state.render_settings``."""
    rgba = renderer.render(camera, **_kwargs(settings))
    return to_uint8(composite(rgba, settings["background"]))


def mean_samples(renderer: Renderer, camera, settings: dict) -> float:
    """Mean volume samples per ray for this frame (renders it once more, with counters on)."""
    renderer.render_device(camera, **_kwargs(settings), stats=True)
    return renderer.stats.mean_samples


def set_transfer_function(renderer: Renderer, tf) -> None:
    renderer.set_transfer_function(tf)


def tf_update_ms(renderer: Renderer):
    return renderer.last_tf_update_ms

"""The viewer's only contact with the renderer: build one, swap its transfer function, draw a frame.

A frame is ``renderer.render(camera, RenderSettings(..., pixel="uint8"))``: the march kernel
composites on the background and writes 8 bits itself, so the host copies 4 bytes a pixel and
does no per-pixel work.
"""

from __future__ import annotations

import numpy as np

from ..conventions import DEFAULT_BLOCK_SIZE
from ..renderer import Renderer
from ..settings import RenderSettings


def make_renderer(volume, tf, device=None, block_size: int = DEFAULT_BLOCK_SIZE, labels=None) -> Renderer:
    extra = {} if labels is None else {"labels": labels}  # a label map over the volume (docs/labels.md)
    return Renderer(volume, tf, device=device, block_size=block_size, **extra)


#: Bricks a streamed volume's frame may ask for while the view moves (issue #30: draw what is
#: resident, refine at rest). A drag then costs one frame of what is on the device plus this many
#: reads in the background, and never waits for them; the still frame asks for everything.
INTERACTIVE_BRICKS = 16


def render_frame(renderer: Renderer, camera, settings: RenderSettings, interactive: bool = False) -> np.ndarray:
    """(H, W, 3) uint8 RGB on ``settings.background``. A streamed volume's frame is progressive
    (:attr:`~warpvol.Renderer.progressive`): the bricks that arrived since the last frame, and
    requests for more (:func:`refining`); an ``interactive`` one (the view moving) waits for none
    and asks for at most :data:`INTERACTIVE_BRICKS`."""
    if renderer.progressive:  # streaming (issue #20): one frame, not render()'s converged one
        if interactive:
            frame = renderer.render_device(camera, settings, max_bricks=INTERACTIVE_BRICKS)
            return np.ascontiguousarray(frame.numpy()[..., :3])
        if renderer.refining:
            renderer.wait_for_bricks()
        return np.ascontiguousarray(renderer.render_device(camera, settings).numpy()[..., :3])
    return np.ascontiguousarray(renderer.render(camera, settings)[..., :3])


def refining(renderer: Renderer) -> bool:
    """True while a streamed volume's bricks are still arriving: the next frame will be sharper."""
    return bool(renderer.refining)


def mean_samples(renderer: Renderer, camera, settings: RenderSettings) -> float:
    """Mean volume samples per ray for this frame (renders it once more, with counters on)."""
    return renderer.render_device(camera, settings.replace(stats=True)).stats.mean_samples


def set_transfer_function(renderer: Renderer, tf) -> None:
    renderer.set_transfer_function(tf)


def tf_update_ms(renderer: Renderer):
    return renderer.last_tf_update_ms

"""Slice panes: axial, coronal and sagittal images through the camera's focal point (issue #23 item 5).

The three images are :func:`warpvol.slice` through the focal point (so panning moves them), in
the session's transfer function's colours, at most :data:`MAX_EDGE` pixels on their longer side
(isotropic pixels, so the page shows them undistorted). They are computed on the host, only for a
still frame, and only when the focal point, the transfer function or the volume changed; with
the page's "slices" switch off nothing is computed. The page shows PNG data URLs in the state
(``slice_axial``, ``slice_coronal``, ``slice_sagittal``).
"""

from __future__ import annotations

import base64
import io

import numpy as np
from trame.widgets import html

from ..scene import slices

#: The panes, left to right, with the world axis each plane's position is along (LPS).
PANES = (("axial", 2), ("coronal", 1), ("sagittal", 0))
#: Longest side of a pane's image, pixels.
MAX_EDGE = 192


def state_keys() -> list[str]:
    return [f"slice_{name}" for name, _ in PANES]


def pane_spacing(volume, name: str, position: float) -> float:
    """Isotropic pixel size (mm) giving at most MAX_EDGE pixels a side; never finer than the voxels."""
    plane = slices.slice_plane(volume, name, position=position)
    extent = max((n - 1) * s for n, s in zip(plane.shape[::-1], plane.spacing))
    sp = max(float(min(plane.spacing)), extent / (MAX_EDGE - 1))
    # The default grid's extent is floored to whole pixels: grow until the true box fits.
    while max(slices.slice_plane(volume, name, position=position, spacing=sp).shape) > MAX_EDGE:
        sp *= 1.01
    return sp


def to_uint8(rgba: np.ndarray) -> np.ndarray:
    """(H, W, 4) float premultiplied RGBA in 0..1 to uint8, rounded."""
    return np.round(np.clip(rgba, 0.0, 1.0) * 255.0).astype(np.uint8)


def png_data_url(rgba_u8: np.ndarray) -> str:
    from PIL import Image  # noqa: PLC0415

    buf = io.BytesIO()
    Image.fromarray(rgba_u8, "RGBA").save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def pane_images(volume, tf, focal_point) -> dict:
    """The three panes as uint8 RGBA arrays, keyed by view name."""
    out = {}
    for name, axis in PANES:
        pos = float(focal_point[axis])
        out[name] = to_uint8(slices.slice(volume, name, position=pos, tf=tf,
                                          spacing=pane_spacing(volume, name, pos)))
    return out


class SlicePanes:
    """What the page's slice panes show; recomputed only when what they depend on changed."""

    def __init__(self):
        self._key = None
        self._held = None  # keeps the keyed objects alive, so their ids stay theirs
        self.computed = 0  # how many times the panes were drawn (the tests count)

    def reset(self) -> dict:
        """Forget the panes (switch off): the page shows none."""
        self._key = self._held = None
        return {k: "" for k in state_keys()}

    def update(self, session) -> dict | None:
        """The state to push, or None when the panes already show this focal point and TF."""
        fp = tuple(round(float(x), 6) for x in session.camera.focal_point)
        key = (fp, id(session.tf), id(session.volume))
        if key == self._key:
            return None
        images = pane_images(session.volume, session.tf, fp)
        self._key, self._held = key, (session.tf, session.volume)
        self.computed += 1
        return {f"slice_{name}": png_data_url(img) for name, img in images.items()}


def widgets() -> None:
    """The strip of three panes (call below the view)."""
    with html.Div(v_if="slices", id="slice-panes",
                  style="display: flex; gap: 6px; padding: 4px; background: #111; justify-content: center;"):
        for name, _ in PANES:
            with html.Div(style="text-align: center; font: 11px sans-serif; color: #bbb;"):
                html.Img(src=(f"slice_{name}",), id=f"slice-{name}", v_if=f"slice_{name}",
                         style=f"max-width: {MAX_EDGE}px; max-height: {MAX_EDGE}px; image-rendering: pixelated; "
                               "display: block; background: #000;")
                html.Div(name)

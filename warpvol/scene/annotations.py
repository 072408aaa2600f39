"""What a picture needs beside the volume: an orientation marker, a scale bar, a colour bar.

Plain NumPy on the camera and the transfer function, so the viewer draws them over its frames
(issue #23, item 5) and a script can draw them on a saved image. Screen coordinates are the
image's: x to the right, y down, in pixels (or, for the triad, unit lengths).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Patient-space (LPS) axes and the letter of the side each one points to: warpvol's world frame is
#: DICOM's patient frame (+x to the patient's left, +y posterior, +z superior; docs/defaults.md).
PATIENT_AXES = (("L", (1.0, 0.0, 0.0), "#e53935"), ("P", (0.0, 1.0, 0.0), "#43a047"), ("S", (0.0, 0.0, 1.0), "#1e88e5"))


@dataclass(frozen=True)
class TriadAxis:
    """One arm of the orientation marker."""

    label: str
    """The side of the patient the arm points to (L, P or S)."""
    dx: float
    """Screen x of the arm's tip, unit length = the marker's radius (right positive)."""
    dy: float
    """Screen y of the arm's tip (down positive, as image rows)."""
    depth: float
    """Component along the view direction: > 0 points away from the viewer (drawn behind)."""
    color: str
    """CSS colour."""


def axes_triad(camera) -> list[TriadAxis]:
    """The patient axes as the camera sees them, back to front (draw in this order).

    Example:
        >>> import warpvol as wv
        >>> cam = wv.Camera(position=(0, -100, 0), focal_point=(0, 0, 0), view_up=(0, 0, 1))
        >>> [(a.label, round(a.dx, 3), round(a.dy, 3)) for a in axes_triad(cam)]
        [('P', 0.0, 0.0), ('L', 1.0, 0.0), ('S', 0.0, -1.0)]
    """
    forward, right, up = camera.basis()
    arms = []
    for label, axis, color in PATIENT_AXES:
        a = np.asarray(axis)
        # +0.0 turns a -0.0 into 0.0 so the page never shows "-0"
        arms.append(TriadAxis(label, float(a @ right) + 0.0, float(-(a @ up)) + 0.0, float(a @ forward) + 0.0, color))
    return sorted(arms, key=lambda t: -t.depth)


def mm_per_pixel(camera, height: int) -> float:
    """Size in mm of one pixel in the plane through the focal point, facing the camera.

    Perspective: the view angle spans ``2 d tan(angle / 2)`` mm at distance ``d``; parallel: the
    parallel scale is half the image height. Nearer things look bigger, farther smaller: a scale bar
    holds for the focal plane (where the viewer orbits about) and says so.
    """
    if height < 1:
        raise ValueError(f"height must be a positive number of pixels, got {height!r}")
    if camera.parallel_projection:
        half = camera.effective_parallel_scale
    else:
        half = camera.distance * math.tan(math.radians(camera.view_angle) / 2)
    return 2.0 * half / height


@dataclass(frozen=True)
class ScaleBar:
    """A bar of a round length in mm at the focal plane."""

    mm: float
    """Its length in mm: 1, 2 or 5 times a power of ten."""
    pixels: float
    """Its length on screen in pixels."""

    @property
    def label(self) -> str:
        return f"{self.mm / 10:g} cm" if self.mm >= 10 else f"{self.mm:g} mm"


def scale_bar(camera, width: int, height: int, fraction: float = 0.2) -> ScaleBar:
    """The longest 1/2/5 × 10^k mm bar no longer than ``fraction`` of the image width."""
    if width < 1 or not 0 < fraction <= 1:
        raise ValueError(f"width must be >= 1 and 0 < fraction <= 1, got {width!r}, {fraction!r}")
    per_px = mm_per_pixel(camera, height)
    target = fraction * width * per_px
    k = math.floor(math.log10(target))
    mm = max(m * 10.0**k for m in (1, 2, 5) if m * 10.0**k <= target * (1 + 1e-12))
    return ScaleBar(mm=mm, pixels=mm / per_px)


def color_bar(tf, stops: int = 16) -> dict:
    """The transfer function's colours as a CSS gradient over its domain, opacity as a second one.

    Returns ``{"domain": [lo, hi], "color": "linear-gradient(...)", "opacity": "linear-gradient(...)"}``
    with ``stops`` evenly spaced values (the ends included), colours as the table gives them.
    """
    if stops < 2:
        raise ValueError(f"stops must be >= 2, got {stops!r}")
    lo, hi = tf.domain
    values = np.linspace(lo, hi, stops)
    rgba = np.asarray(tf.evaluate(values), dtype=np.float64)
    pos = np.linspace(0, 100, stops)

    def css(r, g, b, a=1.0):
        return f"rgba({round(255 * r)},{round(255 * g)},{round(255 * b)},{a:.3f})"

    color = ", ".join(f"{css(*c[:3])} {p:.1f}%" for c, p in zip(rgba, pos))
    opacity = ", ".join(f"{css(1, 1, 1, float(c[3]))} {p:.1f}%" for c, p in zip(rgba, pos))
    return {"domain": [float(lo), float(hi)], "color": f"linear-gradient(to right, {color})",
            "opacity": f"linear-gradient(to right, {opacity})"}

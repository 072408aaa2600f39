"""Mouse interaction like VTK's ``vtkInteractorStyleTrackballCamera``, on a frozen :class:`Camera`.

Pure Python, no trame: every function takes a camera and returns a new one
(``dataclasses.replace``), so the math is unit-tested on its own. Positions are display pixels
with y up (VTK's and vtk-js's convention, which trame-rca's events use), in the frame's pixels.

VTK's constants: ``MotionFactor = 10``; a drag of dx pixels turns ``-20 / width * dx * 10``
degrees of azimuth (and likewise elevation over the height), a right-drag of dy pixels dollies by
``1.1 ** (10 * dy / (height / 2))`` and one wheel notch by ``1.1 ** 2``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .. import limits
from ..camera import Camera

MOTION_FACTOR = 10.0
#: Dolly factor per unit of wheel spin (VTK: 1.1 ** (MotionFactor * 0.2) per notch).
WHEEL_BASE = 1.1 ** (MOTION_FACTOR * 0.2)
#: Spins per event are clipped: a touchpad flick can report dozens at once.
MAX_SPIN = 5.0


def _rot(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rotate v about the unit axis by degrees (Rodrigues), as vtkTransform::RotateWXYZ does."""
    a = math.radians(degrees)
    return v * math.cos(a) + np.cross(axis, v) * math.sin(a) + axis * np.dot(axis, v) * (1 - math.cos(a))


def azimuth(camera: Camera, degrees: float) -> Camera:
    """``vtkCamera::Azimuth``: the position turns about the view up through the focal point."""
    _, _, up = camera.basis()
    fp = np.asarray(camera.focal_point)
    pos = fp + _rot(np.asarray(camera.position) - fp, up, degrees)
    return replace(camera, position=tuple(pos), view_up=tuple(up))


def elevation(camera: Camera, degrees: float) -> Camera:
    """``vtkCamera::Elevation`` then ``OrthogonalizeViewUp``: the position turns about -right.

    The view up turns with it, which is what orthogonalising the old up against the new view
    direction gives, and it never degenerates at the poles.
    """
    _, right, up = camera.basis()
    fp = np.asarray(camera.focal_point)
    pos = fp + _rot(np.asarray(camera.position) - fp, -right, degrees)
    return replace(camera, position=tuple(pos), view_up=tuple(_rot(up, -right, degrees)))


def roll(camera: Camera, degrees: float) -> Camera:
    """``vtkCamera::Roll``: the view up turns about the view direction."""
    forward, _, up = camera.basis()
    return replace(camera, view_up=tuple(_rot(up, forward, degrees)))


def rotate(camera: Camera, dx: float, dy: float, width: int, height: int) -> Camera:
    """A left-drag of (dx, dy) pixels (y up), as ``vtkInteractorStyleTrackballCamera::Rotate``."""
    rxf = dx * (-20.0 / width) * MOTION_FACTOR
    ryf = dy * (-20.0 / height) * MOTION_FACTOR
    return elevation(azimuth(camera, rxf), ryf)


def world_per_pixel(camera: Camera, height: int) -> float:
    """mm per pixel in the plane through the focal point (what VTK's Pan moves per pixel)."""
    if camera.parallel_projection:
        return 2.0 * camera.effective_parallel_scale / height
    return 2.0 * camera.distance * math.tan(math.radians(camera.view_angle) / 2) / height


def pan(camera: Camera, dx: float, dy: float, height: int) -> Camera:
    """A middle- or shift-drag: focal point and position move so the point under the mouse follows it."""
    _, right, up = camera.basis()
    motion = -(dx * right + dy * up) * world_per_pixel(camera, height)
    return replace(camera, position=tuple(np.asarray(camera.position) + motion),
                   focal_point=tuple(np.asarray(camera.focal_point) + motion))


def dolly(camera: Camera, factor: float) -> Camera:
    """``vtkCamera::Dolly`` (parallel: ``SetParallelScale(scale / factor)``); factor > 1 moves in."""
    if not (math.isfinite(factor) and factor > 0):
        raise ValueError(f"dolly factor must be a positive number, got {factor!r}")
    if camera.parallel_projection:
        return replace(camera, parallel_scale=camera.effective_parallel_scale / factor)
    fp = np.asarray(camera.focal_point)
    pos = fp + (np.asarray(camera.position) - fp) / factor
    return replace(camera, position=tuple(pos))


def drag_dolly(camera: Camera, dy: float, height: int) -> Camera:
    """A right-drag of dy pixels (up zooms in), as ``vtkInteractorStyleTrackballCamera::Dolly``."""
    e = MOTION_FACTOR * dy / (0.5 * height)
    return dolly(camera, 1.1 ** max(-100.0, min(100.0, e)))  # a wild drag must not overflow 1.1 ** e


def wheel(camera: Camera, spin: float) -> Camera:
    """A wheel or touchpad scroll; spin < 0 (wheel forward / scroll up) zooms in, fractions too."""
    s = max(-MAX_SPIN, min(MAX_SPIN, float(spin)))
    return dolly(camera, WHEEL_BASE ** (-s))


def spin(camera: Camera, x0: float, y0: float, x1: float, y1: float, width: int, height: int) -> Camera:
    """A ctrl-drag: roll by the angle swept about the image centre (``...TrackballCamera::Spin``)."""
    cx, cy = 0.5 * width, 0.5 * height
    new = math.degrees(math.atan2(y1 - cy, x1 - cx))
    old = math.degrees(math.atan2(y0 - cy, x0 - cx))
    return roll(camera, new - old)


#: Button → the motion it starts (VTK's trackball camera: shift+left pans, ctrl+left spins,
#: shift+ctrl+left dollies).
def _motion_for(button: str, shift: bool, ctrl: bool) -> str:
    if button == "left":
        if shift and ctrl:
            return "dolly"
        if shift:
            return "pan"
        return "spin" if ctrl else "rotate"
    return {"middle": "pan", "right": "dolly"}.get(button, "none")


class Trackball:
    """Turns trame-rca (vtk-js) mouse events into camera changes.

    Args:
        camera: The start camera.
        size: (width, height) of the frame in pixels, which event positions refer to.
    """

    #: How far the wheel and right-drag may zoom, as multiples of the start camera's distance (or
    #: parallel scale): the eye never reaches the focal point, nor flies off to infinity.
    ZOOM_RANGE = (1e-3, 1e3)

    def __init__(self, camera: Camera, size=(300, 300)):
        self.size = size
        self.motion = "none"
        self._last = (0.0, 0.0)
        self.home(camera)

    def home(self, camera: Camera) -> None:
        """Start from ``camera``, which also sets how far zooming may go from here."""
        self.camera = camera
        ref = camera.effective_parallel_scale if camera.parallel_projection else camera.distance
        self._zoom_limits = (ref * self.ZOOM_RANGE[0], ref * self.ZOOM_RANGE[1])

    def _zoom(self, new: Camera) -> Camera:
        """``new`` unless it zooms past the limits; then the camera at the nearest limit."""
        lo, hi = self._zoom_limits
        d = new.effective_parallel_scale if new.parallel_projection else new.distance
        if lo <= d <= hi:
            return new
        current = self.camera.effective_parallel_scale if self.camera.parallel_projection else self.camera.distance
        return dolly(self.camera, current / min(max(d, lo), hi))

    @property
    def active(self) -> bool:
        """True while a button is held (the viewer renders coarse frames meanwhile)."""
        return self.motion != "none"

    def press(self, button: str, x: float, y: float, shift=False, ctrl=False) -> None:
        self.motion = _motion_for(button, bool(shift), bool(ctrl))
        self._last = (float(x), float(y))

    def release(self) -> None:
        self.motion = "none"

    def move(self, x: float, y: float) -> bool:
        """Apply a drag to (x, y); returns whether the camera changed."""
        x, y = float(x), float(y)
        (x0, y0), self._last = self._last, (x, y)
        dx, dy = x - x0, y - y0
        w, h = self.size
        if self.motion == "none" or (dx == 0 and dy == 0):
            return False
        if self.motion == "rotate":
            self.camera = rotate(self.camera, dx, dy, w, h)
        elif self.motion == "pan":
            self.camera = pan(self.camera, dx, dy, h)
        elif self.motion == "dolly":
            self.camera = self._zoom(drag_dolly(self.camera, dy, h))
        else:
            self.camera = spin(self.camera, x0, y0, x, y, w, h)
        return True

    def scroll(self, spin_y: float) -> bool:
        self.camera = self._zoom(wheel(self.camera, spin_y))
        return True

    def handle(self, event: dict) -> bool:
        """Process one trame-rca event dict (``type``, ``x``, ``y``, ``shiftKey``, ``spinY``...).

        Returns whether the camera changed. Malformed events raise ValueError.
        """
        kind = event.get("type")
        if not isinstance(kind, str):
            raise ValueError(f"interaction event without a type: {event!r}")
        x, y = _finite(event.get("x", 0)), _finite(event.get("y", 0))
        for button in ("Left", "Middle", "Right"):
            if kind == f"{button}ButtonPress":
                self.press(button.lower(), x, y, event.get("shiftKey"), event.get("ctrlKey") or event.get("metaKey"))
                return False
            if kind == f"{button}ButtonRelease":
                self.release()
                return False
        if kind == "MouseMove":
            return self.move(x, y)
        if kind == "MouseWheel":  # vtk-js sends StartMouseWheel with the same spin first: not twice
            return self.scroll(_finite(event.get("spinY", 0)))
        return False  # Start/EndInteractionEvent, EndMouseWheel, gestures: nothing to do


def _finite(v) -> float:
    return limits.float32("interaction event coordinate", v)

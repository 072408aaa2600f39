"""The :class:`Camera`: PyVista's (VTK's) camera model in world millimetres.

``position`` looks at ``focal_point``; ``view_up`` is orthogonalised against the view direction.
``view_angle`` is the vertical field of view in degrees (perspective); ``parallel_scale`` is half
the image height in mm (parallel projection). Image row 0 is the top of the picture, column 0 the
left, as in a PNG and in ``Plotter.screenshot()``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .limits import FLOAT32_MAX, fits_float32


def _rotate(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rotate v about the unit axis by degrees (Rodrigues)."""
    a = math.radians(degrees)
    return v * math.cos(a) + np.cross(axis, v) * math.sin(a) + axis * np.dot(axis, v) * (1 - math.cos(a))


@dataclass(frozen=True)
class Camera:
    """A pinhole or parallel camera with PyVista's meaning.

    Args:
        position: Eye position (x, y, z) in world mm.
        focal_point: The point looked at (x, y, z) in world mm.
        view_up: Up direction; need not be orthogonal to the view direction, must not be parallel.
        view_angle: Vertical field of view in degrees, 0 < view_angle < 180 (perspective only).
        parallel_projection: Orthographic rays along the view direction when True.
        parallel_scale: Half the image height in mm for parallel projection; when omitted, half
            the distance from position to focal point times ``tan(view_angle / 2)`` … i.e. the
            height a perspective view would show at the focal point.
    """

    position: tuple = (0.0, 0.0, 1.0)
    focal_point: tuple = (0.0, 0.0, 0.0)
    view_up: tuple = (0.0, 1.0, 0.0)
    view_angle: float = 30.0
    parallel_projection: bool = False
    parallel_scale: float | None = None

    def __post_init__(self):
        for name in ("position", "focal_point", "view_up"):
            try:
                v = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                v = np.array([np.nan])
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError(f"Camera {name} must be 3 finite numbers, got {getattr(self, name)!r}")
            # World coordinates are float32 elsewhere (the volume's geometry): a point beyond
            # float32's range is no place to look from, and its distances overflow.
            if name != "view_up" and not all(fits_float32(float(x)) for x in v):
                raise ValueError(f"Camera {name} must lie within ±{FLOAT32_MAX:.8g} mm on every axis (float32's "
                                 f"range), got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        angle = float(self.view_angle)
        if not (0.0 < angle < 180.0):
            raise ValueError(f"view_angle must be in (0, 180) degrees, got {self.view_angle!r}")
        object.__setattr__(self, "view_angle", angle)
        if self.parallel_scale is not None:
            s = float(self.parallel_scale)
            if not (np.isfinite(s) and s > 0):
                raise ValueError(f"parallel_scale must be a positive number of mm, got {self.parallel_scale!r}")
            object.__setattr__(self, "parallel_scale", s)
        # Validates position != focal point and view_up not parallel to the view; cached because
        # the camera is immutable.
        object.__setattr__(self, "_basis", self._frame())

    # -- derived frame ----------------------------------------------------------------------
    @property
    def distance(self) -> float:
        """Distance from position to focal point in mm."""
        return float(np.linalg.norm(np.subtract(self.focal_point, self.position)))

    @property
    def direction(self) -> tuple[float, float, float]:
        """Unit view direction, position → focal point (``pyvista.Camera.direction``)."""
        return tuple(float(x) for x in self._basis[0])

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, up) unit vectors in world space, float64 (copies: the camera is frozen)."""
        return tuple(v.copy() for v in self._basis)

    def _frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # Plain-float 3-vector arithmetic: np.cross costs ~30 us a call, and a renderer asks for
        # the frame every frame.
        px, py, pz = self.position
        fx, fy, fz = self.focal_point
        dx, dy, dz = fx - px, fy - py, fz - pz
        dn = math.hypot(dx, dy, dz)  # hypot: no overflow or underflow in the squares
        if not dn > 0:
            raise ValueError(f"Camera position equals focal_point {self.focal_point}: no view direction")
        dx, dy, dz = dx / dn, dy / dn, dz / dn
        ux, uy, uz = self.view_up
        un = math.hypot(ux, uy, uz)
        if not (math.isfinite(un) and un > 0):
            raise ValueError(f"view_up must be a finite non-zero vector, got {list(self.view_up)}")
        ux, uy, uz = ux / un, uy / un, uz / un
        rx, ry, rz = dy * uz - dz * uy, dz * ux - dx * uz, dx * uy - dy * ux
        rn = math.hypot(rx, ry, rz)
        if rn < 1e-9:
            raise ValueError(f"view_up {self.view_up} is parallel to the view direction {[dx, dy, dz]}")
        rx, ry, rz = rx / rn, ry / rn, rz / rn
        up = (ry * dz - rz * dy, rz * dx - rx * dz, rx * dy - ry * dx)
        return np.array((dx, dy, dz)), np.array((rx, ry, rz)), np.array(up)

    @property
    def effective_parallel_scale(self) -> float:
        """Half the image height in mm used for parallel projection."""
        if self.parallel_scale is not None:
            return self.parallel_scale
        return self.distance * math.tan(math.radians(self.view_angle) / 2)

    def rays(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Ray origins and unit directions for every pixel, float64, each (height, width, 3).

        Pixel (row, col) goes through the pixel centre; row 0 is the top. The Warp kernel builds
        the same rays on the device from :meth:`kernel_params`; this is for the reference.
        """
        eye, du, dv, corner, parallel = self.kernel_params(width, height)
        cols = np.arange(width) + 0.5
        rows = np.arange(height) + 0.5
        plane = corner + cols[None, :, None] * du + rows[:, None, None] * dv
        if parallel:
            origins = eye + plane
            dirs = np.broadcast_to(self.basis()[0], origins.shape).copy()
        else:
            dirs = plane / np.linalg.norm(plane, axis=-1, keepdims=True)
            origins = np.broadcast_to(eye, dirs.shape).copy()
        return origins, dirs

    def kernel_params(self, width: int, height: int):
        """(eye, du, dv, corner, parallel): pixel (r, c) maps to ``corner + (c+.5) du + (r+.5) dv``.

        For perspective that is a direction from the eye through the image plane at unit
        distance; for parallel it is an offset from the eye in the image plane, and every ray
        travels along the view direction.
        """
        width, height = _check_size(width, height)
        forward, right, up = self._basis
        aspect = width / height
        if self.parallel_projection:
            half_h = self.effective_parallel_scale
            centre = np.zeros(3)
        else:
            half_h = math.tan(math.radians(self.view_angle) / 2)
            centre = forward
        half_w = half_h * aspect
        du = right * (2 * half_w / width)
        dv = -up * (2 * half_h / height)
        corner = centre - right * half_w + up * half_h
        return np.asarray(self.position), du, dv, corner, bool(self.parallel_projection)

    # -- PyVista interop --------------------------------------------------------------------
    def to_pyvista(self):
        """PyVista's camera position list ``[position, focal_point, view_up]`` (``cpos``).

        Apply ``view_angle``/``parallel_*`` with :meth:`apply_to`, which sets them all.
        """
        return [self.position, self.focal_point, self.view_up]

    def apply_to(self, plotter) -> None:
        """Set a ``pyvista.Plotter``'s camera to exactly this one, then reset only the clipping range.

        Only the projection flag is switched: ``Plotter.enable_parallel_projection`` /
        ``disable_parallel_projection`` would move the camera to keep the framing, so position,
        focal point, view up, view angle and parallel scale end up as given. The camera is marked
        as set so PyVista's first render does not reset it.
        """
        vc = plotter.camera
        # pyvista.Camera keeps its own copy of the flag: set it through the property (which only
        # calls SetParallelProjection), never through the plotter's enable/disable methods.
        vc.parallel_projection = bool(self.parallel_projection)
        vc.SetPosition(*self.position)
        vc.SetFocalPoint(*self.focal_point)
        vc.SetViewUp(*self.view_up)
        vc.SetViewAngle(self.view_angle)
        if self.parallel_projection:
            vc.SetParallelScale(self.effective_parallel_scale)
        vc.is_set = True
        plotter.renderer.ResetCameraClippingRange()

    @classmethod
    def from_pyvista(cls, cpos, view_angle: float = 30.0, parallel_projection: bool = False,
                     parallel_scale: float | None = None) -> Camera:
        """From a PyVista ``cpos`` (``[position, focal_point, view_up]``) or a ``pyvista.Camera``."""
        if hasattr(cpos, "focal_point") and hasattr(cpos, "position"):
            return cls(position=cpos.position, focal_point=cpos.focal_point, view_up=cpos.up,
                       view_angle=cpos.view_angle, parallel_projection=bool(cpos.parallel_projection),
                       parallel_scale=cpos.parallel_scale if cpos.parallel_projection else None)
        cpos = list(cpos)
        if len(cpos) != 3:
            raise ValueError(f"cpos must be [position, focal_point, view_up], got {cpos!r}")
        return cls(position=cpos[0], focal_point=cpos[1], view_up=cpos[2], view_angle=view_angle,
                   parallel_projection=parallel_projection, parallel_scale=parallel_scale)

    # -- framing ----------------------------------------------------------------------------
    @classmethod
    def orbit(cls, volume, azimuth: float = 0.0, elevation: float = 0.0, zoom: float = 1.0, *,
              view_angle: float = 30.0, parallel_projection: bool = False) -> Camera:
        """A camera framing ``volume``, seen from the front and turned by azimuth/elevation.

        The start view looks along +y at the volume centre with +z up: for DICOM (LPS) data
        that is the patient's face, head up. Like VTK's ``ResetCamera`` the whole bounding
        sphere fits the vertical field of view; ``azimuth`` (degrees) turns about the view up,
        ``elevation`` about the camera's right axis, and ``zoom`` > 1 narrows the view angle
        (parallel: the parallel scale), as ``pyvista.Camera.zoom`` does.
        """
        check_orbit(azimuth=azimuth, elevation=elevation, zoom=zoom, view_angle=view_angle,
                    parallel_projection=parallel_projection)
        centre = np.asarray(volume.center, dtype=np.float64)
        radius = max(0.5 * volume.length, 1e-6)
        distance = radius / math.sin(math.radians(view_angle) / 2)
        back = np.array([0.0, -1.0, 0.0])
        up = np.array([0.0, 0.0, 1.0])
        back = _rotate(back, up, azimuth)
        right = np.cross(-back, up)
        right /= np.linalg.norm(right)
        back = _rotate(back, right, elevation)
        up = _rotate(up, right, elevation)
        cam = cls(position=tuple(centre + distance * back), focal_point=tuple(centre), view_up=tuple(up),
                  view_angle=view_angle, parallel_projection=parallel_projection,
                  parallel_scale=radius if parallel_projection else None)
        return cam.zoomed(zoom)

    def zoomed(self, factor: float) -> Camera:
        """A copy zoomed like ``vtkCamera::Zoom``: view angle (or parallel scale) / factor."""
        if factor == 1.0:
            return self
        if self.parallel_projection:
            return replace(self, parallel_scale=self.effective_parallel_scale / factor)
        return replace(self, view_angle=self.view_angle / factor)


def orbit_cameras(volume, frames: int, *, azimuth: float = 0.0, elevation: float = 0.0, zoom: float = 1.0,
                  view_angle: float = 30.0, parallel_projection: bool = False) -> list[Camera]:
    """``frames`` cameras evenly spaced over one turn about ``volume``'s up axis.

    Camera ``k`` is ``Camera.orbit(volume, azimuth + 360° k / frames, elevation, zoom, ...)``: the
    first is the ``azimuth`` view and the last stops one step short of a full turn, so a movie of
    them loops without a repeated frame. The one orbit helper of warpvol (movies, the PyVista
    comparison's timing frames and the benchmarks use it).
    """
    if isinstance(frames, (bool, np.bool_)) or not isinstance(frames, (int, np.integer)) or frames < 1:
        raise ValueError(f"frames must be a positive integer, got {frames!r}")
    check_orbit(azimuth=azimuth, elevation=elevation, zoom=zoom, view_angle=view_angle,
                parallel_projection=parallel_projection)
    return [Camera.orbit(volume, azimuth=float(azimuth) + 360.0 * k / int(frames), elevation=elevation, zoom=zoom,
                         view_angle=view_angle, parallel_projection=parallel_projection) for k in range(int(frames))]


def _finite(name: str, value, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, (bool, np.bool_, str)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number of {unit}, got {value!r}")
    return v


def check_orbit(*, azimuth=0.0, elevation=0.0, zoom=1.0, view_angle=30.0, parallel_projection=False) -> None:
    """Check :meth:`Camera.orbit`'s angles and zoom (no volume needed: the CLI checks before loading).

    ``azimuth`` and ``elevation`` must be finite degrees; ``view_angle`` in (0, 180); ``zoom``
    finite and > 0, and with perspective above ``view_angle / 180``, since the zoomed view angle
    ``view_angle / zoom`` must stay under 180°.
    """
    _finite("azimuth", azimuth, "degrees")
    _finite("elevation", elevation, "degrees")
    angle = _finite("view_angle", view_angle, "degrees")
    if not 0.0 < angle < 180.0:
        raise ValueError(f"view_angle must be in (0, 180) degrees, got {view_angle!r}")
    try:
        z = math.nan if isinstance(zoom, (bool, np.bool_, str)) else float(zoom)
    except (TypeError, ValueError):
        z = math.nan
    if not (math.isfinite(z) and z > 0):
        raise ValueError(f"zoom must be a finite number > 0, got {zoom!r}")
    if not parallel_projection and not angle / z < 180.0:
        raise ValueError(f"zoom must be > {angle / 180:.4g} with a {angle:g}° view angle (the zoomed view angle, "
                         f"{angle:g}° / zoom, must stay under 180°), got {zoom!r}")


def _check_size(width, height) -> tuple[int, int]:
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    return int(width), int(height)

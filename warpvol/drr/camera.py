"""The :class:`DetectorCamera`: an X-ray source and a flat detector with a 6-DoF pose.

Parameters are named as DiffDRR names them (``sdd``, ``height``, ``width``, ``delx``, ``dely``,
``x0``, ``y0``; rotations as Euler angles, ``convention="ZXY"``); the frame conventions are
warpvol's own and are stated here (docs/drr.md has a picture): a DiffDRR geometry and pose carry
over through :func:`warpvol.drr.from_diffdrr`, not number for number.

Camera frame (mm): the source sits at the origin and looks along +z; the detector is the
plane ``z = sdd``. Pixel (row r, column c) has its centre at

    u = (c + 0.5 - width / 2) * delx + x0,   v = (r + 0.5 - height / 2) * dely + y0

on camera x (image right) and camera y (image down): ``(x0, y0)`` is the principal point's
offset in mm. A cone-beam ray runs from the source through ``(u, v, sdd)``; a parallel-beam ray
starts at ``(u, v, 0)`` and runs along +z.

Pose: a camera-frame point ``p`` is at ``R (p - (0, 0, pivot)) + t`` in world mm, with
``R = Rz(rz) @ Rx(rx) @ Ry(ry)`` for ``rotation = (rz, rx, ry)`` in radians (intrinsic
Z-X-Y, PyTorch3D's ``euler_angles_to_matrix(..., "ZXY")``, DiffDRR's default convention) and
``translation = t``. With ``pivot = 0`` (the default) ``t`` is the source
position and rotations turn about the source; with ``pivot = sod`` ``t`` is the point on the
principal ray ``sod`` mm from the source (the isocentre) and rotations turn about it, which is
the better-conditioned choice for registration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

#: Rotation conventions accepted: intrinsic Euler angles in the order given.
CONVENTIONS = ("ZXY",)


def _axis(axis: str, a: float, derivative: bool = False) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    if derivative:  # d/da of the matrix below
        c, s, one = -s, c, 0.0
    else:
        one = 1.0
    if axis == "X":
        return np.array([[one, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)
    if axis == "Y":
        return np.array([[c, 0, s], [0, one, 0], [-s, 0, c]], dtype=np.float64)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, one]], dtype=np.float64)


def euler_matrix(rotation, convention: str = "ZXY") -> np.ndarray:
    """``R = R_a(r0) @ R_b(r1) @ R_c(r2)`` for ``convention = "abc"``, float64 (3, 3)."""
    _check_convention(convention)
    r = _vec3("rotation", rotation)
    return _axis(convention[0], r[0]) @ _axis(convention[1], r[1]) @ _axis(convention[2], r[2])


def euler_derivatives(rotation, convention: str = "ZXY") -> np.ndarray:
    """dR / d(rotation[j]) for j = 0, 1, 2, float64 (3, 3, 3)."""
    _check_convention(convention)
    r = _vec3("rotation", rotation)
    m = [_axis(convention[j], r[j]) for j in range(3)]
    out = np.empty((3, 3, 3))
    for j in range(3):
        f = list(m)
        f[j] = _axis(convention[j], r[j], derivative=True)
        out[j] = f[0] @ f[1] @ f[2]
    return out


def _check_convention(convention) -> None:
    if convention not in CONVENTIONS:
        raise ValueError(f"unknown rotation convention {convention!r}; valid: {', '.join(CONVENTIONS)}")


def _vec3(name, v) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        a = np.array([np.nan])
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
    return a


def _positive(name, v, integer=False):
    if integer:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0 or v > 16384:
            raise ValueError(f"{name} must be a positive integer up to 16384 pixels, got {v!r}")
        return int(v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        f = math.nan
    if isinstance(v, (bool, str)) or not (math.isfinite(f) and f > 0):
        raise ValueError(f"{name} must be a positive number of mm, got {v!r}")
    return f


@dataclass(frozen=True)
class DetectorCamera:
    """An X-ray source and a flat detector (cone beam) or a parallel beam, with a 6-DoF pose.

    Args:
        sdd: Source-to-detector distance, mm (for a parallel beam: from the source plane to the
            detector). Every ray ends at its detector pixel: a detector inside the volume cuts
            the line integral there.
        height: Detector rows (pixels).
        delx: Pixel spacing along a row (image x), mm.
        width: Detector columns; ``height`` when omitted.
        dely: Pixel spacing along a column (image y), mm; ``delx`` when omitted.
        x0, y0: Principal-point offset of the detector in mm along image x and y.
        parallel: Parallel beam along the principal axis instead of a cone from the source.
        rotation: (rz, rx, ry) radians, intrinsic Z-X-Y Euler angles (module docstring).
        translation: (tx, ty, tz) mm: where the pivot lands in world coordinates.
        pivot: Distance (mm) along the principal ray from the source to the point the pose
            rotates about and ``translation`` places (0: the source). DiffDRR's pose is
            another map of the same numbers: :func:`warpvol.drr.from_diffdrr` converts.
        convention: The Euler convention; only ``"ZXY"``.
    """

    sdd: float
    height: int
    delx: float
    width: int | None = None
    dely: float | None = None
    x0: float = 0.0
    y0: float = 0.0
    parallel: bool = False
    rotation: tuple = (0.0, 0.0, 0.0)
    translation: tuple = (0.0, 0.0, 0.0)
    pivot: float = 0.0
    convention: str = "ZXY"

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("sdd", _positive("sdd", self.sdd))
        set_("height", _positive("height", self.height, integer=True))
        set_("width", self.height if self.width is None else _positive("width", self.width, integer=True))
        set_("delx", _positive("delx", self.delx))
        set_("dely", self.delx if self.dely is None else _positive("dely", self.dely))
        for name in ("x0", "y0", "pivot"):
            v = getattr(self, name)
            if isinstance(v, (bool, str)) or not math.isfinite(float(v)):
                raise ValueError(f"{name} must be a finite number of mm, got {v!r}")
            set_(name, float(v))
        set_("parallel", bool(self.parallel))
        _check_convention(self.convention)
        set_("rotation", tuple(float(x) for x in _vec3("rotation", self.rotation)))
        set_("translation", tuple(float(x) for x in _vec3("translation", self.translation)))

    # -- pose ---------------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        """The 6 pose parameters (rz, rx, ry, tx, ty, tz): radians, then mm."""
        return np.array(self.rotation + self.translation, dtype=np.float64)

    def with_pose(self, pose) -> DetectorCamera:
        """A copy with pose ``(rz, rx, ry, tx, ty, tz)``."""
        p = np.asarray(pose, dtype=np.float64).reshape(-1)
        if p.shape != (6,):
            raise ValueError(f"pose must be 6 numbers (rz, rx, ry, tx, ty, tz), got shape {p.shape}")
        return replace(self, rotation=tuple(p[:3]), translation=tuple(p[3:]))

    @property
    def matrix(self) -> np.ndarray:
        """R, camera → world rotation, float64 (3, 3)."""
        return euler_matrix(self.rotation, self.convention)

    @property
    def source(self) -> np.ndarray:
        """World position of the source (cone beam), mm."""
        return self.matrix @ np.array([0.0, 0.0, -self.pivot]) + np.asarray(self.translation)

    def pose_gradient(self, grad_R, grad_t) -> np.ndarray:
        """Chain dL/dR (3, 3) and dL/dt (3,) to dL/d(rz, rx, ry, tx, ty, tz)."""
        dR = euler_derivatives(self.rotation, self.convention)
        g = np.asarray(grad_R, dtype=np.float64)
        return np.concatenate([np.einsum("jab,ab->j", dR, g), np.asarray(grad_t, dtype=np.float64)])

    @classmethod
    def facing(cls, point, sod: float, sdd: float, height: int, delx: float, *, rotation=(0.0, 0.0, 0.0),
               **kwargs) -> DetectorCamera:
        """A camera whose principal ray passes through ``point`` at ``sod`` mm from the source,
        pivoting there (``pivot=sod``, ``translation=point``)."""
        return cls(sdd=sdd, height=height, delx=delx, rotation=rotation, translation=tuple(point),
                   pivot=_positive("sod", sod), **kwargs)

    # -- rays (host, float64: for the reference and the docs) ----------------------------------
    def detector_uv(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) of every pixel centre, mm, each (height, width)."""
        c = (np.arange(self.width) + 0.5 - self.width / 2) * self.delx + self.x0
        r = (np.arange(self.height) + 0.5 - self.height / 2) * self.dely + self.y0
        return np.broadcast_to(c[None, :], (self.height, self.width)), np.broadcast_to(r[:, None], (self.height,
                                                                                                      self.width))

    def camera_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame ray origins and unit directions, float64, each (height, width, 3)."""
        u, v = self.detector_uv()
        if self.parallel:
            o = np.stack([u, v, np.zeros_like(u)], axis=-1)
            d = np.broadcast_to(np.array([0.0, 0.0, 1.0]), o.shape).copy()
        else:
            d = np.stack([u, v, np.full_like(u, self.sdd)], axis=-1)
            d /= np.linalg.norm(d, axis=-1, keepdims=True)
            o = np.zeros_like(d)
        return o, d

    def ray_lengths(self) -> np.ndarray:
        """(height, width) mm from each ray's start to its detector pixel, where the ray ends:
        ``|(u, v, sdd)|`` for a cone beam, ``sdd`` for a parallel beam."""
        if self.parallel:
            return np.full((self.height, self.width), self.sdd)
        u, v = self.detector_uv()
        return np.sqrt(u * u + v * v + self.sdd * self.sdd)

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """World ray origins and unit directions, float64, each (height, width, 3)."""
        o, d = self.camera_rays()
        R = self.matrix
        o = (o - np.array([0.0, 0.0, self.pivot])) @ R.T + np.asarray(self.translation)
        return o, d @ R.T

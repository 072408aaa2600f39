"""DiffDRR's pose and detector frames, mapped onto :class:`DetectorCamera` (NumPy only; no torch, no diffdrr).

DiffDRR (eigenvivek/DiffDRR 0.6.x, ``diffdrr.drr.DRR`` / ``diffdrr.detector.Detector`` /
``diffdrr.pose.convert``) and warpvol name the detector alike but use other frames, so the same
numbers give another picture. What DiffDRR does, read from its code:

* ``convert(rotation, translation, parameterization="euler_angles", convention="ZXY")`` is the
  rigid map ``p ↦ R (p + t)`` with ``R = Rz(rz) Rx(rx) Ry(ry)``: the translation is applied
  *before* the rotation, so the source is at ``R t`` (not at ``t``).
* ``Detector.forward`` composes it after the subject's ``reorient`` matrix ``A``
  (``read(..., orientation="AP")``: ``A = Rx(+90°)``, camera +z → world −y; ``"PA"``: a
  y/z swap, a reflection; ``None``: the identity): ``x_world = R (A p + t)``.
* Pixel (row r, column c) lies at camera ``(sx (c + ½ − W/2) delx + x0, −(r + ½ − H/2) dely + y0,
  sdd)``, ``sx = −1`` with ``reverse_x_axis=True`` (``DRR``'s default), else +1: rows run
  towards camera −y, where warpvol's run towards +y.
* ``read(..., center_volume=True)`` (the default) puts the centre of the voxel centres at the
  world origin: DiffDRR's world is warpvol's minus ``volume.center``.

So a warpvol camera camera point ``q`` equals DiffDRR's ``p = M q`` with ``M = diag(sx, −1, 1)``,
and the warpvol pose is ``R_w = R A M``, ``t_w = R t + center`` (pivot 0), with
``x0_w = sx x0``, ``y0_w = −y0``. ``R A M`` must be a rotation: ``orientation="AP"`` with
``reverse_x_axis=True`` (DiffDRR's defaults) and ``"PA"`` with ``False`` are; the other two
pairs are mirror images, which a camera cannot make (flip the image's columns instead).
"""

from __future__ import annotations

import numpy as np

from .camera import DetectorCamera, euler_matrix

#: DiffDRR's ``reorient`` matrices by ``read(orientation=...)`` (diffdrr/data.py).
ORIENTATIONS = {
    "AP": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "PA": np.array([[1.0, 0, 0], [0, 0, 1], [0, 1, 0]]),
    None: np.eye(3),
}


def frame_matrix(orientation="AP", reverse_x_axis: bool = True) -> np.ndarray:
    """``F = A M`` (3, 3): warpvol's camera rotation is DiffDRR's ``R @ F``."""
    if orientation not in ORIENTATIONS:
        raise ValueError(f"orientation must be 'AP', 'PA' or None (DiffDRR's read()), got {orientation!r}")
    sx = -1.0 if reverse_x_axis else 1.0
    F = ORIENTATIONS[orientation] @ np.diag([sx, -1.0, 1.0])
    if np.linalg.det(F) < 0:
        other = not reverse_x_axis
        raise ValueError(f"orientation={orientation!r} with reverse_x_axis={reverse_x_axis} is a mirror image, which "
                         f"a camera cannot make: use reverse_x_axis={other} and flip the image's columns "
                         "(img[..., ::-1])")
    return F


def matrix_to_zxy(R) -> np.ndarray:
    """(rz, rx, ry) radians with ``Rz(rz) Rx(rx) Ry(ry) = R`` (at rx = ±90°, where only rz ± ry is
    defined, ry = 0)."""
    R = np.asarray(R, dtype=np.float64)
    rx = float(np.arcsin(np.clip(R[2, 1], -1.0, 1.0)))
    if abs(R[2, 1]) < 1.0 - 1e-12:
        return np.array([np.arctan2(-R[0, 1], R[1, 1]), rx, np.arctan2(-R[2, 0], R[2, 2])])
    # gimbal lock: Rz(a) Rx(±90°) has R[0, 0] = cos a, R[1, 0] = sin a
    return np.array([np.arctan2(R[1, 0], R[0, 0]), rx, 0.0])


def from_diffdrr(rotation, translation, *, sdd: float, height: int, delx: float, width: int | None = None,
                 dely: float | None = None, x0: float = 0.0, y0: float = 0.0, orientation="AP",
                 reverse_x_axis: bool = True, center=(0.0, 0.0, 0.0)) -> DetectorCamera:
    """The :class:`DetectorCamera` that sees what DiffDRR's ``DRR(subject, sdd, height, delx, width,
    dely, x0, y0, reverse_x_axis=...)`` renders at ``drr(rotation, translation,
    parameterization="euler_angles", convention="ZXY")`` (radians, mm; one pose).

    ``orientation`` is the subject's (``read(..., orientation=...)``); ``center`` is the warpvol
    world position of DiffDRR's origin: ``volume.center`` for ``read(..., center_volume=True)``
    (its default) of a ``ScalarImage`` whose affine is ``volume.index_to_world`` over the data
    transposed to (x, y, z).
    """
    F = frame_matrix(orientation, reverse_x_axis)
    Rd = euler_matrix(rotation, "ZXY")
    t = np.asarray(translation, dtype=np.float64).reshape(3)
    sx = -1.0 if reverse_x_axis else 1.0
    return DetectorCamera(sdd=sdd, height=height, delx=delx, width=width, dely=dely, x0=sx * float(x0),
                          y0=-float(y0), rotation=tuple(matrix_to_zxy(Rd @ F)),
                          translation=tuple(Rd @ t + np.asarray(center, dtype=np.float64).reshape(3)))

"""The 6-DoF pose of a :class:`~warpvol.Camera` for gradients: a rigid motion about the eye.

``pose = (wx, wy, wz, tx, ty, tz)``: the camera turns by the rotation vector ``w`` (radians,
world axes, about its position: ``R = exp([w]x)``, Rodrigues) and then moves by ``t`` (world
mm). Everything the camera sees moves with it: a ray's sample at offset ``r`` from the eye goes
to ``position + t + R r``, the focal point likewise and ``view_up`` turns by ``R``. The gradient
:func:`~warpvol.dvr_grad.composite_backward` returns for ``"pose"`` is ``dL/dpose`` at
``pose = 0``: ``dL/dw = sum r_k x dL/dx_k``, ``dL/dt = sum dL/dx_k`` over the samples ``x_k``.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera


def rotation_vector_matrix(w) -> np.ndarray:
    """``exp([w]x)``: the rotation by ``|w|`` radians about ``w`` (Rodrigues), float64 (3, 3)."""
    w = np.asarray(w, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-8:  # second order: exact to float64 for the tiny steps of finite differences
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(theta) / theta * K + (1.0 - np.cos(theta)) / theta**2 * K @ K


def move_camera(camera: Camera, pose) -> Camera:
    """``camera`` moved by ``pose = (wx, wy, wz, tx, ty, tz)`` (see the module docstring)."""
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a warpvol.Camera, got {type(camera).__name__}")
    pose = np.asarray(pose, dtype=np.float64).reshape(-1)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"pose must be 6 finite numbers (wx, wy, wz rad, tx, ty, tz mm), got {pose!r}")
    R = rotation_vector_matrix(pose[:3])
    eye = np.asarray(camera.position)
    new_eye = eye + pose[3:]
    focal = new_eye + R @ (np.asarray(camera.focal_point) - eye)
    up = R @ np.asarray(camera.view_up)
    return Camera(position=tuple(new_eye), focal_point=tuple(focal), view_up=tuple(up),
                  view_angle=camera.view_angle, parallel_projection=camera.parallel_projection,
                  parallel_scale=camera.parallel_scale)

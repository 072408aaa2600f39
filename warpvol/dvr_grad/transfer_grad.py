"""The transfer function's table as a linear map of its control points, and its adjoint.

The renderer samples a table of :data:`~warpvol.LUT_SIZE` entries ``lut[j] = tf(x_j)`` at
``x_j`` evenly spaced over :attr:`TransferFunction.domain`; ``tf`` is piecewise linear in the
colour and opacity values at the control points (``np.interp``), so ``d lut[j] / d point_k`` is
the hat function of point ``k`` at ``x_j`` (the end points' hats stay 1 beyond them: clamping).
Only the values at the points are differentiated, not where the points sit.
"""

from __future__ import annotations

import numpy as np

from ..transfer import LUT_SIZE, TransferFunction


def hat_basis(points, xs) -> np.ndarray:
    """(len(xs), len(points)) float64: column k is point k's hat function at ``xs``."""
    eye = np.eye(len(points))
    return np.stack([np.interp(xs, points, eye[k]) for k in range(len(points))], axis=1)


def lut_positions(tf: TransferFunction, size: int = LUT_SIZE) -> np.ndarray:
    """The data values of the table's entries."""
    lo, hi = tf.domain
    return np.linspace(lo, hi, int(size))


def control_point_gradient(tf: TransferFunction, grad_lut) -> dict:
    """dL/d(control point values) from dL/d(table) (size, 4).

    Returns ``{"color": (Kc, 3), "opacity": (Ko,)}`` float64, in the order of
    ``tf.color_values`` and ``tf.opacity_values``.
    """
    g = np.asarray(grad_lut, dtype=np.float64)
    xs = lut_positions(tf, g.shape[0])
    color = hat_basis(tf.color_values, xs).T @ g[:, :3]
    opacity = hat_basis(tf.opacity_values, xs).T @ g[:, 3]
    return {"color": color, "opacity": opacity}


def with_values(tf: TransferFunction, colors=None, opacities=None) -> TransferFunction:
    """``tf`` with new colour (Kc, 3) and / or opacity (Ko,) values at the same control points."""
    colors = tf.colors if colors is None else np.asarray(colors, dtype=np.float64).reshape(tf.colors.shape)
    opac = tf.opacities if opacities is None else np.asarray(opacities, dtype=np.float64).reshape(tf.opacities.shape)
    return TransferFunction(list(zip(tf.color_values, [tuple(c) for c in colors])),
                            list(zip(tf.opacity_values, [float(a) for a in opac])),
                            opacity_unit_distance=tf.opacity_unit_distance, name=tf.name)

"""Level of detail: which level a sample wants, from the pixel footprint at its depth.

A sample at distance ``d`` (mm) from a perspective eye covers a pixel footprint of
``d * footprint`` mm, where ``footprint`` is the world size of one pixel at unit distance
(``2 tan(fov / 2) / height``); a parallel camera's footprint is its pixel size everywhere. The
wanted level is the coarsest ``k`` whose finest voxel spacing is at most ``lod_factor`` times
that footprint (:func:`wanted_level`, which the kernel repeats in float32); ``lod_factor = 0``
always wants level 0. For a 2× pyramid of isotropic voxels and ``lod_factor = 1`` a footprint of
``z`` level-0 voxels wants level ``floor(log2 z)``.

Every level is sampled at the frame's one step (the level-0 step), so the opacity correction
``1 - (1 - alpha) ** (step / unit)`` is the same at every level and a ray crossing levels keeps
its opacity consistent; coarser steps for coarser levels (faster, with a per-level exponent) are
not done.

Hysteresis (issue #30 item 2): where the wanted level's brick is not resident, a sample takes the
level one finer or one coarser instead when that one is resident and the sample's footprint is
within :data:`HYSTERESIS` of the threshold between the two (``lim < HYSTERESIS * voxel[k]`` for
the finer, ``HYSTERESIS * lim >= voxel[k + 1]`` for the coarser): nothing is requested and the
sample is not counted as coarse. So a camera moved a little (a sample's distance changed by less
than a fifth) re-requests nothing, and a frame drawn once keeps its bricks. With ``lod_factor=0``
the band is empty (level 0 always: the frame equals the in-core one exactly).
"""

from __future__ import annotations

import numpy as np

#: The factor of footprint within which a resident neighbouring level stands in for the wanted one.
HYSTERESIS = 1.25


def level_spacings(levels) -> np.ndarray:
    """Finest voxel spacing (mm) of each level."""
    return np.array([min(lev.spacing) for lev in levels], dtype=np.float64)


def wanted_level(spacings, footprint_mm: float, lod_factor: float) -> int:
    """The coarsest level whose voxels are no bigger than ``lod_factor * footprint_mm``."""
    if lod_factor <= 0:
        return 0
    lim = footprint_mm * lod_factor
    k = 0
    for i in range(1, len(spacings)):
        if spacings[i] <= lim:
            k = i
    return k


def camera_footprint(camera, width: int, height: int) -> tuple[float, bool]:
    """(footprint, parallel): mm per pixel (parallel) or mm per pixel per mm of distance (perspective)."""
    eye, du, dv, corner, parallel = camera.kernel_params(width, height)
    du = np.asarray([du[0], du[1], du[2]], dtype=np.float64)
    dv = np.asarray([dv[0], dv[1], dv[2]], dtype=np.float64)
    size = float(max(np.linalg.norm(du), np.linalg.norm(dv)))
    if parallel:
        return size, True
    # corner/du/dv span the image plane at unit distance along the view direction
    return size, False

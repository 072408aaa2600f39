"""Detector rays (DRRs): a :class:`~warpvol.DetectorCamera`'s source, detector and pose as kernel
parameters, and the ray of one detector pixel.

The rays meet the skeleton where a camera's do (:func:`~warpvol.march.rays.lattice`): samples
``tau_k = k * step`` mm from the source (or from the source plane, for a parallel beam) up to the
ray's detector pixel, inside the box of voxel centres. So the DRR marches with every skip mode and
through the same float32 sample positions as the adjoint (:mod:`warpvol.march.adjoint`).
"""

# No ``from __future__ import annotations``: Warp reads the annotations of the functions.

import warp as wp

from .rays import lattice
from .scene_fields import CLIP_FIELDS


@wp.struct
class DetectorParams:
    """One view: the pose (camera → world), the detector and the volume's index map, float64."""

    R: wp.mat33d
    t: wp.vec3d
    pivot: wp.float64
    sdd: wp.float64
    delx: wp.float64
    dely: wp.float64
    x0: wp.float64
    y0: wp.float64
    width: int
    height: int
    parallel: int
    w2i: wp.mat33d  # world → index, linear part
    origin: wp.vec3d
    box_lo: wp.vec3d
    box_hi: wp.vec3d
    step: wp.float64  # mm
    max_samples: int
    # Clip planes and the crop box (march/clip.py): read only by kernels that use them.
    __annotations__.update(CLIP_FIELDS)


@wp.func
def detector_ray(r: int, c: int, dp: DetectorParams):
    """(oc, dc, t_end): pixel (r, c)'s ray in camera coordinates about the pivot (start, unit
    direction) and where it meets the detector (mm): a detector inside the volume ends it there."""
    half = wp.float64(0.5)
    u = (wp.float64(c) + half - wp.float64(dp.width) * half) * dp.delx + dp.x0
    v = (wp.float64(r) + half - wp.float64(dp.height) * half) * dp.dely + dp.y0
    oc = wp.vec3d(wp.float64(0.0), wp.float64(0.0), -dp.pivot)
    dc = wp.normalize(wp.vec3d(u, v, dp.sdd))
    t_end = wp.length(wp.vec3d(u, v, dp.sdd))
    if dp.parallel != 0:
        oc = wp.vec3d(u, v, -dp.pivot)
        dc = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))
        t_end = dp.sdd
    return oc, dc, t_end


@wp.func
def detector_world(r: int, c: int, dp: DetectorParams):
    """World origin, unit world direction and parameter interval (source to detector pixel) of
    detector pixel (r, c): what clip planes and the crop box narrow (:mod:`warpvol.march.clip`)."""
    oc, dc, t_end = detector_ray(r, c, dp)
    return dp.R * oc + dp.t, dp.R * dc, wp.vec2d(wp.float64(0.0), t_end)


@wp.func
def detector_lattice(o: wp.vec3d, d: wp.vec3d, t: wp.vec2d, dp: DetectorParams, jitter: wp.float64):
    """The lattice of the detector ray ``o + tau d`` over ``t`` (:func:`~warpvol.march.rays.lattice`)."""
    return lattice(o, d, t, dp.w2i, dp.origin, dp.box_lo, dp.box_hi, dp.step, dp.max_samples, jitter)


@wp.func
def detector_setup(r: int, c: int, dp: DetectorParams, jitter: wp.float64):
    """(p0, dstep, n, view, t_first) of detector pixel (r, c), as :func:`~warpvol.march.rays.ray_setup`."""
    o, d, t = detector_world(r, c, dp)
    return detector_lattice(o, d, t, dp, jitter)

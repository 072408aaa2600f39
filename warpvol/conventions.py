"""Conventions shared by the Warp kernels and the independent NumPy reference.

Only constants and tiny geometric definitions live here, so that the reference
(:mod:`warpvol.reference`) can follow the same conventions without importing any renderer or
kernel code.

* Rays are clipped to the box spanned by the voxel centres in continuous index space,
  ``[0, n - 1]`` per axis, widened to ``[-0.5, 0.5]`` on an axis with a single voxel
  (:func:`index_box`).
* Samples lie on a fixed lattice ``t_k = (k + jitter) * step`` mm along the ray, measured from
  the eye (from the image plane for parallel projection).
* Composite opacity is corrected per step: ``a = 1 - (1 - alpha) ** (step / unit)``.
* Gradients are central differences one voxel apart; a difference within
  :data:`GRADIENT_NOISE` of the samples' magnitude is zero.
"""

from __future__ import annotations

#: Default early-ray-termination opacity: what lies behind adds less than half an 8-bit level.
DEFAULT_ERT = 1.0 - 1.0 / 512.0

#: Default cap on samples per ray; a smaller step is refused rather than left to run for hours.
DEFAULT_MAX_SAMPLES = 1 << 20

#: Default edge of a skip block in voxels (measured on an H100, see docs/benchmarks.md).
DEFAULT_BLOCK_SIZE = 4
#: Block edges the skip maps accept, voxels.
MIN_BLOCK_SIZE, MAX_BLOCK_SIZE = 2, 16

#: Central differences smaller than this fraction of the samples' magnitude count as zero
#: (2**-19, about 16 float32 ulps: the rounding noise of interpolating a constant).
GRADIENT_NOISE = 2.0**-19

#: Most isovalues one isosurface render takes.
MAX_ISOVALUES = 4

#: Labels are stored as uint16 on the device: 0 … 65535.
MAX_LABEL = 65535


def default_step(spacing) -> float:
    """The default sample step in mm: half the smallest voxel spacing (x, y, z) mm."""
    return 0.5 * float(min(float(s) for s in spacing))


def index_box(dims) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(lo, hi) of the index-space box rays are clipped to, for grid dims (nx, ny, nz)."""
    lo = tuple(-0.5 if n == 1 else 0.0 for n in dims)
    hi = tuple(0.5 if n == 1 else n - 1.0 for n in dims)
    return lo, hi

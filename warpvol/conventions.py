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

import numpy as np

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


def longest_chord(index_to_world, dims) -> float:
    """The longest straight path (mm) through the :func:`index_box` of grid ``dims``: its
    longest diagonal (``index_to_world``'s 3x3 part maps index steps to mm)."""
    lo, hi = index_box(dims)
    edges = np.asarray(index_to_world, dtype=np.float64)[:3, :3] * (np.asarray(hi) - np.asarray(lo))
    signs = np.array([(1, 1, 1), (1, 1, -1), (1, -1, 1), (-1, 1, 1)], dtype=np.float64)
    return float(np.max(np.linalg.norm(signs @ edges.T, axis=1)))


def check_step(step: float, chord: float, max_samples: int) -> float:
    """``step`` (mm), refused when a ray along ``chord`` (mm, :func:`longest_chord`) would need
    more than ``max_samples`` lattice samples: every path (DVR, DRR, streamed, sort-last slab)
    asks this before it launches, so a tiny step is an error rather than hours of marching."""
    worst = chord / step + 2
    if worst > max_samples:
        raise ValueError(
            f"step {step:g} mm needs up to {worst:.3g} samples per ray across the {chord:.4g} mm diagonal of "
            f"the volume, over max_samples={max_samples}; use a larger step or raise max_samples")
    return step

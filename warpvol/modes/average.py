"""``average``: the mean of the samples inside the value window, through the transfer function."""

# No ``from __future__ import annotations`` in a mode file (see composite.py).

import numpy as np
import warp as wp

from ..march.blending import zero_init
from ..march.params import PropertyParams, RayParams
from ..march.sampling import mapped_rgba
from ..skipmaps.occupancy import WINDOW_RULE
from .registry import BlendFuncs, BlendMode, register_blend


@wp.struct
class AverageState:
    mean: float  # a running mean: a plain sum overflows at ±1e38
    count: int


def build(parts) -> BlendFuncs:
    VolT = parts.VolT

    @wp.func
    def sample(st: AverageState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64, vol: VolT,
               rp: RayParams, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> AverageState:
        if v >= pp.win_lo and v <= pp.win_hi:
            st.count += 1
            inv = 1.0 / float(st.count)
            st.mean = st.mean + (v * inv - st.mean * inv)
        return st

    @wp.func
    def finish(st: AverageState, n: int, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        if st.count == 0:
            return wp.vec4(0.0)
        return mapped_rgba(st.mean, pp, lut)

    return BlendFuncs(AverageState, zero_init(AverageState), sample, finish)


def reference(ray, s):
    """Float64 mean of the samples inside the window (NumPy only)."""
    lo, hi = ray.window
    acc = np.zeros(ray.shape)
    count = np.zeros(ray.shape)
    for i in range(ray.steps):
        live = i < ray.n
        v = ray.value(ray.positions(i, live))
        inside = (v >= lo) & (v <= hi)
        acc[live] += np.where(inside, v, 0.0)
        count[live] += inside
    mapped = count > 0
    return ray.mapped(np.where(mapped, acc / np.maximum(count, 1), 0.0), mapped)


# VTK's average is an opacity-weighted mean of normalised scalars shown in grey: not the same.
MODE = register_blend(BlendMode("average", build, reference, occupancy=WINDOW_RULE, pyvista="average",
                                code_path="average projection"))

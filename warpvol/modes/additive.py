"""``additive``: the sum over the ray of each sample's opacity times its place in the value
window, clamped to 1 and shown in grey."""

# No ``from __future__ import annotations`` in a mode file (see composite.py).

import numpy as np
import warp as wp

from ..march.blending import zero_init
from ..march.params import PropertyParams, RayParams
from ..march.sampling import corrected_alpha, lut_rgba
from ..skipmaps.occupancy import OPACITY_RULE
from .registry import BlendFuncs, BlendMode, register_blend


@wp.struct
class AdditiveState:
    sum: float


def build(parts) -> BlendFuncs:
    VolT = parts.VolT

    @wp.func
    def sample(st: AdditiveState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64, vol: VolT,
               rp: RayParams, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> AdditiveState:
        rgba = lut_rgba(lut, v, pp.lut_lo, pp.lut_scale)
        a = corrected_alpha(rgba[3], pp.opacity_exponent)
        # Halves: no overflow for a window as wide as float32; the floor is float32's smallest
        # normal, so tiny windows keep their scale.
        vn = wp.clamp((0.5 * v - 0.5 * pp.win_lo) / wp.max(0.5 * pp.win_hi - 0.5 * pp.win_lo, 1.0e-38), 0.0, 1.0)
        st.sum += a * vn
        return st

    @wp.func
    def finish(st: AdditiveState, n: int, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        if n == 0:
            return wp.vec4(0.0)
        s = wp.clamp(st.sum, 0.0, 1.0)
        return wp.vec4(s, s, s, 1.0)

    return BlendFuncs(AdditiveState, zero_init(AdditiveState), sample, finish)


def reference(ray, s):
    """Float64 sum of corrected opacity times the normalised value (NumPy only)."""
    lo, hi = ray.window
    acc = np.zeros(ray.shape)
    for i in range(ray.steps):
        live = i < ray.n
        v = ray.value(ray.positions(i, live))
        a = ray.corrected(ray.rgba(v)[:, 3])
        acc[live] += a * np.clip((v - lo) / max(hi - lo, 2e-38), 0.0, 1.0)
    hit = ray.n > 0
    out = np.zeros(ray.shape + (4,))
    out[..., :3] = (np.clip(acc, 0.0, 1.0) * hit)[..., None]
    out[..., 3] = hit
    return out


# VTK's additive sums opacity-weighted normalised scalars with a linear opacity correction: not the same.
MODE = register_blend(BlendMode("additive", build, reference, occupancy=OPACITY_RULE, pyvista="additive",
                                code_path="additive projection"))

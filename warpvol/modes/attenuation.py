"""``attenuation``: the X-ray line integral of the transfer function's opacity, for digitally
reconstructed radiographs (DRR).

Each sample's table opacity is read as a linear attenuation coefficient per
``opacity_unit_distance``: ``mu(v) = alpha(v) / opacity_unit_distance`` (1/mm). A ray sums
``mu * step`` over its lattice samples, the Riemann sum of ``I = ∫ mu dl`` along the ray, and the
pixel is the fraction of a parallel X-ray beam the volume absorbs, ``1 - exp(-I)``, in grey with
alpha 1 wherever the ray crosses the volume (0 where it misses), so dense matter is bright as on
a radiograph and empty space is black. The line integral itself comes back from a float32 frame
as ``I = -log1p(-frame[..., 0])`` (transmitted intensity: ``1 - frame[..., 0]``).

To model a CT, give the transfer function an opacity ramp proportional to the attenuation
coefficient (for HU: ``mu = mu_water * (1 + HU / 1000)``); opacity stays in 0..1, so pick
``opacity_unit_distance`` to scale it (alpha 1 with a unit distance of 10 mm is 0.1 / mm).
"""

# No ``from __future__ import annotations`` in a mode file (see composite.py).

import numpy as np
import warp as wp

from ..march.blending import zero_init
from ..march.params import PropertyParams, RayParams
from ..march.sampling import expm1_, lut_rgba
from ..skipmaps.occupancy import OPACITY_RULE
from .registry import BlendFuncs, BlendMode, register_blend


@wp.struct
class AttenuationState:
    alpha_sum: float  # the samples' table opacities; times step / unit distance at the end


def build(parts) -> BlendFuncs:
    VolT = parts.VolT

    @wp.func
    def sample(st: AttenuationState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64,
               vol: VolT, rp: RayParams, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> AttenuationState:
        st.alpha_sum += wp.clamp(lut_rgba(lut, v, pp.lut_lo, pp.lut_scale)[3], 0.0, 1.0)
        return st

    @wp.func
    def finish(st: AttenuationState, n: int, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        if n == 0:
            return wp.vec4(0.0)
        absorbed = -expm1_(-st.alpha_sum * pp.opacity_exponent)  # 1 - exp(-I), exact for small I
        return wp.vec4(absorbed, absorbed, absorbed, 1.0)

    return BlendFuncs(AttenuationState, zero_init(AttenuationState), sample, finish)


def reference(ray, s):
    """Float64 ``1 - exp(-sum(alpha) * step / unit)`` over every lattice sample (NumPy only)."""
    alpha_sum = np.zeros(ray.shape)
    for i in range(ray.steps):
        live = i < ray.n
        alpha_sum[live] += np.clip(ray.rgba(ray.value(ray.positions(i, live)))[:, 3], 0.0, 1.0)
    hit = ray.n > 0
    out = np.zeros(ray.shape + (4,))
    out[..., :3] = (-np.expm1(-alpha_sum * (ray.step / ray.tf.opacity_unit_distance)) * hit)[..., None]
    out[..., 3] = hit
    return out


# Blocks where the table's opacity is 0 add nothing (the opacity rule). skip="auto" is "none" as
# for additive, which marches the same way (no early stop); not measured on a GPU yet.
MODE = register_blend(BlendMode("attenuation", build, reference, occupancy=OPACITY_RULE,
                                code_path="attenuation integral"))

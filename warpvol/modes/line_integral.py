"""DRR mode ``line_integral`` (detector rays, one float32 per pixel), and what ``transmission``
(:mod:`.transmission`) shares with it.

A ray sums the attenuation ``mu`` (1/mm, trilinear between voxel centres) over its lattice
samples and multiplies by the step, the Riemann sum of ``I = ∫ mu dl`` (DiffDRR's output);
``transmission`` is Beer-Lambert's ``exp(-I)`` of a unit source. The adjoint is the exact
derivative of that discrete sum: every sample's dL/dmu is ``dL/dI * step`` (times ``-exp(-I)``
for transmission), the same along the whole ray, so nothing of the forward is stored.

The renderer (:class:`warpvol.DRR`) passes the step in mm as ``pp.opacity_exponent`` (the weight
of one sample, as for ``attenuation``, whose unit distance is 1 mm here).
"""

# No ``from __future__ import annotations`` in a mode file (see composite.py).

import numpy as np
import warp as wp

from ..march.blending import zero_init
from ..march.detector import DetectorParams
from ..march.params import PropertyParams
from ..skipmaps.occupancy import NONZERO_RULE
from .registry import AdjointFuncs, BlendFuncs, BlendMode, register_blend


@wp.struct
class LineState:
    acc: float  # the samples' mu; times the step at the end


@wp.struct
class LineAdjoint:
    live: int
    done: int
    dv: float  # dL/dmu of every sample of the ray


def builders(transmission: bool):
    """(build, adjoint, reference) of the line integral (``transmission``: of its ``exp(-I)``)."""
    def build(parts) -> BlendFuncs:
        VolT = parts.VolT

        @wp.func
        def sample(st: LineState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64, vol: VolT,
                   rp: DetectorParams, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> LineState:
            st.acc += v
            return st

        @wp.func
        def finish(st: LineState, n: int, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
            line = st.acc * pp.opacity_exponent
            if wp.static(transmission):
                line = wp.exp(-line)
            return wp.vec4(line, 0.0, 0.0, 0.0)

        return BlendFuncs(LineState, zero_init(LineState), sample, finish)

    def adjoint(parts, wrt) -> AdjointFuncs:
        @wp.func
        def init(px: float, g: float, pp: PropertyParams) -> LineAdjoint:
            st = LineAdjoint()
            a = g
            if wp.static(transmission):
                a = -a * px  # d exp(-I) / dI = -exp(-I)
            st.live = int(a != 0.0)
            st.dv = a * pp.opacity_exponent
            return st

        @wp.func
        def sample(st: LineAdjoint, v: float, p: wp.vec3, pp: PropertyParams, lut: wp.array(dtype=wp.vec4),
                   grad_lut: wp.array(dtype=wp.vec4)) -> LineAdjoint:
            return st

        return AdjointFuncs(LineAdjoint, init, sample)

    def reference(mu, step):
        """Float64 ``step * sum(mu)`` over the last axis (each ray's samples, NumPy only); its
        ``exp(-...)`` for transmission."""
        line = np.asarray(mu, dtype=np.float64).sum(axis=-1) * float(step)
        return np.exp(-line) if transmission else line

    return build, adjoint, reference


def drr_mode(name: str, transmission: bool) -> BlendMode:
    """The DRR blend mode ``name`` (registered by its file)."""
    build, adjoint, reference = builders(transmission)
    return BlendMode(name, build, reference, occupancy=NONZERO_RULE, rays="detector", adjoint=adjoint,
                     code_path=f"DRR {name.replace('_', ' ')}")


MODE = register_blend(drr_mode("line_integral", transmission=False))

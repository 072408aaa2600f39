"""``maximum``: maximum-intensity projection (MIP) through the transfer function; also the
shared code of ``minimum`` (:mod:`.minimum`)."""

# No ``from __future__ import annotations`` in a mode file (see composite.py).

import numpy as np
import warp as wp

from ..march.params import PropertyParams, RayParams
from ..march.sampling import mapped_rgba
from ..skipmaps.occupancy import MAXIMUM_RULE
from .registry import BlendFuncs, BlendMode, register_blend


@wp.struct
class ExtremeState:
    v: float


def extreme_build(largest: bool):
    """``build`` of the maximum (``largest``) or minimum projection."""

    def build(parts) -> BlendFuncs:
        from ..march.layers import channel_extreme_build, extreme_parts  # noqa: PLC0415

        if parts.cfg.channels > 1:  # one projection per channel, combined (warpvol/march/layers.py)
            return channel_extreme_build(largest)(parts)
        VolT = parts.VolT
        start, keep = extreme_parts(largest)

        @wp.func
        def init() -> ExtremeState:
            st = ExtremeState()
            st.v = wp.static(start)
            return st

        @wp.func
        def sample(st: ExtremeState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64,
                   vol: VolT, rp: RayParams, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> ExtremeState:
            st.v = keep(st.v, v)
            return st

        @wp.func
        def finish(st: ExtremeState, n: int, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
            if n == 0:
                return wp.vec4(0.0)
            # Skipped blocks lie wholly outside the window: clamp to its edge, as their samples would.
            if wp.static(largest):
                return mapped_rgba(wp.max(st.v, pp.win_lo), pp, lut)
            else:
                return mapped_rgba(wp.min(st.v, pp.win_hi), pp, lut)

        return BlendFuncs(ExtremeState, init, sample, finish)

    return build


def extreme_reference(largest: bool):
    """``reference`` of the maximum (``largest``) or minimum projection (NumPy only)."""

    def reference(ray, s):
        if ray.channels > 1:  # one projection per channel, combined (the RayMarch's own code)
            return ray.channel_projection(largest)
        acc = np.full(ray.shape, -np.inf if largest else np.inf)
        for i in range(ray.steps):
            live = i < ray.n
            v = ray.value(ray.positions(i, live))
            acc[live] = np.maximum(acc[live], v) if largest else np.minimum(acc[live], v)
        lo, hi = ray.window
        return ray.mapped(np.maximum(acc, lo) if largest else np.minimum(acc, hi), ray.n > 0)

    return reference


MODE = register_blend(BlendMode("maximum", extreme_build(True), extreme_reference(True), occupancy=MAXIMUM_RULE,
                                pyvista="maximum", pyvista_same=True, code_path="maximum projection",
                                channels=True))

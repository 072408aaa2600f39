"""``composite``: front-to-back alpha compositing (VTK's default), with shading, gradient
opacity and early ray termination."""

# No ``from __future__ import annotations`` in a mode file: Warp reads the per-config argument
# types (``VolT``) of the functions below from their evaluated annotations.

import numpy as np
import warp as wp

from ..march.params import PropertyParams, RayParams
from ..march.sampling import blinn_phong
from ..skipmaps.occupancy import OPACITY_RULE
from .registry import BlendFuncs, BlendMode, register_blend


@wp.struct
class CompositeState:
    acc: wp.vec3  # premultiplied colour
    alpha: float
    done: int


def build(parts) -> BlendFuncs:
    cfg, VolT, gradient, classify = parts.cfg, parts.VolT, parts.gradient, parts.classify

    @wp.func
    def init() -> CompositeState:
        return CompositeState()

    @wp.func
    def sample(st: CompositeState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64, vol: VolT,
               rp: RayParams, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> CompositeState:
        rgba = classify(v, p, vol, pp, lut)  # colour and step-corrected opacity (label map, channels)
        a = rgba[3]
        if a > 0.0:
            rgb = wp.vec3(rgba[0], rgba[1], rgba[2])
            if wp.static(cfg.samples_gradient):
                g = gradient(vol, p, pp)
                if wp.static(cfg.gradient_opacity):
                    gm = wp.length(g)
                    a = a * wp.clamp((gm - pp.grad_lo) / wp.max(pp.grad_hi - pp.grad_lo, 1.0e-20), 0.0, 1.0)
                if wp.static(cfg.shade):
                    rgb = blinn_phong(rgb, g, view, pp)
            w = (1.0 - st.alpha) * a
            st.acc = st.acc + rgb * w
            st.alpha = st.alpha + w
            if wp.static(cfg.early_termination):
                if st.alpha >= pp.ert:
                    st.done = 1
        return st

    @wp.func
    def finish(st: CompositeState, n: int, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        return wp.vec4(st.acc[0], st.acc[1], st.acc[2], st.alpha)

    return BlendFuncs(CompositeState, init, sample, finish)


def reference(ray, s):
    """Float64 front-to-back compositing of every lattice sample (NumPy only)."""
    ert = s.early_termination
    ert = 2.0 if ert is None or ert >= 1.0 else ert
    acc = np.zeros(ray.shape + (3,))
    alpha = np.zeros(ray.shape)
    done = np.zeros(ray.shape, dtype=bool)
    for i in range(ray.steps):
        live = (i < ray.n) & ~done
        if not live.any():
            break
        p = ray.positions(i, live)
        rgba = ray.classify(p)  # colour and step-corrected opacity (label map, channels)
        a, rgb = rgba[:, 3], rgba[:, :3]
        if s.resolved_shade or s.gradient_opacity is not None:
            g = ray.gradient(p)
            if s.gradient_opacity is not None:
                g0, g1 = s.gradient_opacity
                a = a * np.clip((np.linalg.norm(g, axis=-1) - g0) / max(g1 - g0, 1e-20), 0.0, 1.0)
            if s.resolved_shade:
                rgb = ray.shade(rgb, g, ray.view[live])
        w = (1.0 - alpha[live]) * a
        acc[live] += rgb * w[:, None]
        alpha[live] += w
        done[live] = alpha[live] >= ert
    return np.concatenate([acc, alpha[..., None]], axis=-1)


MODE = register_blend(BlendMode(
    "composite", build, reference, occupancy=OPACITY_RULE, auto_skip="chebyshev", lit=True,
    early_termination=True, gradient_opacity=True, pyvista="composite", pyvista_same=True, code_path="compositing",
    labels=True, channels=True))

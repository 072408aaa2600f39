"""``composite``: front-to-back alpha compositing (VTK's default), with shading, gradient
opacity and early ray termination; and its adjoint.

The adjoint (:func:`adjoint`, run by :mod:`warpvol.march.adjoint`): the forward composites
front to back, ``C_{i+1} = C_i + T_i a_i rgb_i``, ``A_{i+1} = A_i + T_i a_i`` with ``T_i = 1 - A_i``
and ``a_i = 1 - (1 - alpha_i) ** e`` (``e = step / opacity_unit_distance``). A running product, so
a ``wp.Tape`` over the march would be wrong. Instead, with the forward's final ``(C, A)`` per pixel
known, the adjoint walks the same lattice front to back again, keeping the prefix ``(C_{i+1},
A_{i+1})`` with the forward's own float32 operations, so the suffix behind sample ``i`` is ``S_i =
C - C_{i+1}`` (DiffDVR's inversion, Weiss & Westermann 2021, run forwards). Per sample, in O(1)
memory per pixel:

* ``dC/d rgb_i = T_i a_i``;
* ``dC/d a_i = T_i rgb_i - S_i / (1 - a_i)``, ``dA/d a_i = T_i - (A - A_{i+1}) / (1 - a_i)``;
  times ``da/dalpha = e (1 - a_i) / (1 - alpha_i)`` this is free of the division by
  ``1 - a_i``: ``dL/dalpha_i = e / (1 - alpha_i) * ((1 - a_i) T_i (g_C . rgb_i + g_A) -
  (g_C . S_i + g_A (A - A_{i+1})))``. At ``alpha_i = 0`` (a transparent entry) this is the
  one-sided derivative towards opacity, so a transparent control point can become visible; at
  ``alpha_i >= 1`` the forward clamps and the derivative is 0.

Then ``dL/d(rgb, alpha)_i`` goes to the two table entries of the sample (weights ``1 - f`` and
``f``) and, through the table's slope, to the value: the skeleton takes it on to the voxels and
the pose.
"""

# No ``from __future__ import annotations`` in a mode file: Warp reads the per-config argument
# types (``VolT``) of the functions below from their evaluated annotations.

import numpy as np
import warp as wp

from ..march.blending import zero_init
from ..march.derivatives import lut_scatter, lut_slope
from ..march.params import PropertyParams, RayParams
from ..march.sampling import blinn_phong, corrected_alpha, lut_rgba
from ..skipmaps.occupancy import OPACITY_RULE
from .registry import AdjointFuncs, BlendFuncs, BlendMode, register_blend


@wp.struct
class CompositeState:
    acc: wp.vec3  # premultiplied colour
    alpha: float
    done: int


def build(parts) -> BlendFuncs:
    cfg, VolT, gradient, classify = parts.cfg, parts.VolT, parts.gradient, parts.classify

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

    return BlendFuncs(CompositeState, zero_init(CompositeState), sample, finish)


@wp.struct
class CompositeAdjoint:
    live: int
    done: int
    dv: float  # dL/d(value) of the last sample
    g_c: wp.vec3  # dL/d(premultiplied colour) of the pixel
    g_a: float  # dL/d(alpha)
    c_final: wp.vec3  # the forward's pixel
    a_final: float
    acc: wp.vec3  # the prefix (C_{i+1}, A_{i+1}), with the forward's operations
    alpha: float


def adjoint(parts, wrt) -> AdjointFuncs:
    """The composite adjoint's functions for the gradients ``wrt`` (the table's opacity and colour
    as the forward reads them: ``lut_rgba``, no shading, no gradient opacity, no layers)."""
    early_termination = parts.cfg.early_termination
    wrt_tf, slope_needed = "tf" in wrt, bool({"volume", "pose"} & set(wrt))

    @wp.func
    def init(px: wp.vec4, g: wp.vec4, pp: PropertyParams) -> CompositeAdjoint:
        st = CompositeAdjoint()
        st.live = int(g[0] != 0.0 or g[1] != 0.0 or g[2] != 0.0 or g[3] != 0.0)
        st.g_c = wp.vec3(g[0], g[1], g[2])
        st.g_a = g[3]
        st.c_final = wp.vec3(px[0], px[1], px[2])
        st.a_final = px[3]
        return st

    @wp.func
    def sample(st: CompositeAdjoint, v: float, p: wp.vec3, pp: PropertyParams, lut: wp.array(dtype=wp.vec4),
               grad_lut: wp.array(dtype=wp.vec4)) -> CompositeAdjoint:
        e = pp.opacity_exponent
        rgba = lut_rgba(lut, v, pp.lut_lo, pp.lut_scale)
        a = corrected_alpha(rgba[3], e)
        rgb = wp.vec3(rgba[0], rgba[1], rgba[2])
        T = 1.0 - st.alpha
        if a > 0.0:  # the forward's own operations: the prefix matches it bit for bit
            w = (1.0 - st.alpha) * a
            st.acc = st.acc + rgb * w
            st.alpha = st.alpha + w
        S = st.c_final - st.acc
        SA = st.a_final - st.alpha
        q = float(0.0)
        if rgba[3] < 1.0:
            q = e / (1.0 - wp.max(rgba[3], 0.0))
        d_alpha = q * ((1.0 - a) * T * (wp.dot(st.g_c, rgb) + st.g_a) - (wp.dot(st.g_c, S) + st.g_a * SA))
        d_rgb = st.g_c * (T * a)
        d_rgba = wp.vec4(d_rgb[0], d_rgb[1], d_rgb[2], d_alpha)
        if wp.static(wrt_tf):
            lut_scatter(grad_lut, v, pp.lut_lo, pp.lut_scale, d_rgba)
        if wp.static(slope_needed):
            st.dv = wp.dot(d_rgba, lut_slope(lut, v, pp.lut_lo, pp.lut_scale))
        if wp.static(early_termination):
            if st.alpha >= pp.ert:
                st.done = 1
        return st

    return AdjointFuncs(CompositeAdjoint, init, sample)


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
    labels=True, channels=True, adjoint=adjoint))

"""The blend modes: how the samples along a ray become one pixel.

Each mode is one :class:`~warpvol.march.registry.BlendMode` whose ``build(parts)`` returns a
:class:`BlendFuncs` for one kernel: a ``wp.struct`` holding the ray's running state and the
``wp.func``\\ s the skeleton (:mod:`warpvol.march.kernel`) calls:

* ``init() -> State``;
* ``sample(st, v, p, dstep, view, t, vol, rp, sp, lut) -> State``: one sample of value ``v`` at
  index position ``p`` (``t``: its distance in mm along the ray); a mode that can stop early
  sets ``st.done``;
* ``empty(st, p_in, p_out, has_out, vol, sp) -> State`` (modes with ``inspects_empty`` only):
  the ray is about to jump over empty blocks from the sample at ``p_in`` to the last skipped
  sample ``p_out`` (the same sample unless ``has_out``); the mode may refuse by setting
  ``st.refuse``;
* ``finish(st, n, sp, lut) -> wp.vec4``: premultiplied RGBA of the pixel (``n``: samples the
  ray had).

``parts`` carries the configuration (``parts.cfg``), the volume argument type
(``parts.VolT``) and the interpolation-specialised ``parts.value(vol, p, sp)`` and
``parts.gradient(vol, p, sp)`` functions.
"""

# No ``from __future__ import annotations`` here: Warp reads the per-config argument types
# (``VolT``, ``MapsT``) of the closures below from their evaluated annotations.


from dataclasses import dataclass

import warp as wp

from .params import RayParams, ShadeParams
from .registry import BlendMode, register_blend
from .sampling import blinn_phong, brackets, corrected_alpha, lut_rgba, nearest_crossing


@dataclass(frozen=True)
class BlendFuncs:
    state: type
    init: object
    sample: object
    finish: object
    empty: object = None


@wp.func
def _mapped(v: float, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
    """A projected value through the table, as premultiplied RGBA."""
    rgba = lut_rgba(lut, v, sp.lut_lo, sp.lut_scale)
    a = wp.clamp(rgba[3], 0.0, 1.0)
    return wp.vec4(rgba[0] * a, rgba[1] * a, rgba[2] * a, a)


# -- composite --------------------------------------------------------------------------------
@wp.struct
class CompositeState:
    acc: wp.vec3  # premultiplied colour
    alpha: float
    done: int


def _composite(parts) -> BlendFuncs:
    cfg, VolT = parts.cfg, parts.VolT
    gradient = parts.gradient

    @wp.func
    def init() -> CompositeState:
        return CompositeState()

    @wp.func
    def sample(st: CompositeState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64, vol: VolT,
               rp: RayParams, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> CompositeState:
        rgba = lut_rgba(lut, v, sp.lut_lo, sp.lut_scale)
        a = corrected_alpha(rgba[3], sp.opacity_exponent)
        if a > 0.0:
            rgb = wp.vec3(rgba[0], rgba[1], rgba[2])
            if wp.static(cfg.samples_gradient):
                g = gradient(vol, p, sp)
                if wp.static(cfg.gradient_opacity):
                    gm = wp.length(g)
                    a = a * wp.clamp((gm - sp.grad_lo) / wp.max(sp.grad_hi - sp.grad_lo, 1.0e-20), 0.0, 1.0)
                if wp.static(cfg.shade):
                    rgb = blinn_phong(rgb, g, view, sp)
            w = (1.0 - st.alpha) * a
            st.acc = st.acc + rgb * w
            st.alpha = st.alpha + w
            if wp.static(cfg.early_termination):
                if st.alpha >= sp.ert:
                    st.done = 1
        return st

    @wp.func
    def finish(st: CompositeState, n: int, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        return wp.vec4(st.acc[0], st.acc[1], st.acc[2], st.alpha)

    return BlendFuncs(CompositeState, init, sample, finish)


register_blend(BlendMode("composite", _composite, occupancy="opacity", auto_skip="chebyshev", lit=True,
                         early_termination=True, gradient_opacity=True))


# -- maximum / minimum ------------------------------------------------------------------------
@wp.struct
class ExtremeState:
    v: float


def _extreme(largest: bool):
    def build(parts) -> BlendFuncs:
        VolT = parts.VolT

        @wp.func
        def init() -> ExtremeState:
            st = ExtremeState()
            # ±inf, not ∓3.4e38: float32's extremes lie beyond that literal.
            if wp.static(largest):
                st.v = -wp.inf
            else:
                st.v = wp.inf
            return st

        @wp.func
        def sample(st: ExtremeState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64,
                   vol: VolT, rp: RayParams, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> ExtremeState:
            if wp.static(largest):
                st.v = wp.max(st.v, v)
            else:
                st.v = wp.min(st.v, v)
            return st

        @wp.func
        def finish(st: ExtremeState, n: int, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
            if n == 0:
                return wp.vec4(0.0)
            # Skipped blocks lie wholly outside the window: clamp to its edge, as their samples would.
            if wp.static(largest):
                return _mapped(wp.max(st.v, sp.win_lo), sp, lut)
            else:
                return _mapped(wp.min(st.v, sp.win_hi), sp, lut)

        return BlendFuncs(ExtremeState, init, sample, finish)

    return build


register_blend(BlendMode("maximum", _extreme(True), occupancy="maximum"))
register_blend(BlendMode("minimum", _extreme(False), occupancy="minimum"))


# -- average ----------------------------------------------------------------------------------
@wp.struct
class AverageState:
    mean: float  # a running mean: a plain sum overflows at ±1e38
    count: int


def _average(parts) -> BlendFuncs:
    VolT = parts.VolT

    @wp.func
    def init() -> AverageState:
        return AverageState()

    @wp.func
    def sample(st: AverageState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64, vol: VolT,
               rp: RayParams, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> AverageState:
        if v >= sp.win_lo and v <= sp.win_hi:
            st.count += 1
            inv = 1.0 / float(st.count)
            st.mean = st.mean + (v * inv - st.mean * inv)
        return st

    @wp.func
    def finish(st: AverageState, n: int, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        if st.count == 0:
            return wp.vec4(0.0)
        return _mapped(st.mean, sp, lut)

    return BlendFuncs(AverageState, init, sample, finish)


register_blend(BlendMode("average", _average, occupancy="window"))


# -- additive ---------------------------------------------------------------------------------
@wp.struct
class AdditiveState:
    sum: float


def _additive(parts) -> BlendFuncs:
    VolT = parts.VolT

    @wp.func
    def init() -> AdditiveState:
        return AdditiveState()

    @wp.func
    def sample(st: AdditiveState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64, vol: VolT,
               rp: RayParams, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> AdditiveState:
        rgba = lut_rgba(lut, v, sp.lut_lo, sp.lut_scale)
        a = corrected_alpha(rgba[3], sp.opacity_exponent)
        # Halves: no overflow for a window as wide as float32; the floor is float32's smallest
        # normal, so tiny windows keep their scale.
        vn = wp.clamp((0.5 * v - 0.5 * sp.win_lo) / wp.max(0.5 * sp.win_hi - 0.5 * sp.win_lo, 1.0e-38), 0.0, 1.0)
        st.sum += a * vn
        return st

    @wp.func
    def finish(st: AdditiveState, n: int, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        if n == 0:
            return wp.vec4(0.0)
        s = wp.clamp(st.sum, 0.0, 1.0)
        return wp.vec4(s, s, s, 1.0)

    return BlendFuncs(AdditiveState, init, sample, finish)


register_blend(BlendMode("additive", _additive, occupancy="opacity"))


# -- isosurface -------------------------------------------------------------------------------
@wp.struct
class IsoState:
    prev: float
    have_prev: int
    rgb: wp.vec3
    hit: int
    t_hit: float
    done: int
    refuse: int
    extra: int  # samples taken at the ends of skipped runs


def _isosurface(parts) -> BlendFuncs:
    cfg, VolT = parts.cfg, parts.VolT
    value, gradient = parts.value, parts.gradient

    @wp.func
    def init() -> IsoState:
        st = IsoState()
        st.t_hit = wp.inf
        return st

    @wp.func
    def sample(st: IsoState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64, vol: VolT,
               rp: RayParams, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> IsoState:
        if st.have_prev != 0:
            q = nearest_crossing(st.prev, v, sp)
            if q >= 0:
                iso = sp.isovalues[q]
                # Bisection between the bracketing samples, to 2^-20 of a step.
                pa = p - dstep
                pa0 = pa
                pb = p
                fa = st.prev - iso
                for _ in range(20):
                    pm = (pa + pb) * 0.5
                    fm = value(vol, pm, sp) - iso
                    if brackets(fa, fm):
                        pb = pm
                    else:
                        pa = pm
                        fa = fm
                ph = (pa + pb) * 0.5
                rgba = lut_rgba(lut, iso, sp.lut_lo, sp.lut_scale)
                rgb = wp.vec3(rgba[0], rgba[1], rgba[2])
                if wp.static(cfg.shade):
                    rgb = blinn_phong(rgb, gradient(vol, ph, sp), view, sp)
                st.rgb = rgb
                st.hit = 1
                st.done = 1
                if wp.static(cfg.depth):
                    frac = wp.length(ph - pa0) / wp.max(wp.length(dstep), 1.0e-30)
                    st.t_hit = float(t + (wp.float64(frac) - wp.float64(1.0)) * rp.step)
                return st
        st.prev = v
        st.have_prev = 1
        return st

    @wp.func
    def empty(st: IsoState, p_in: wp.vec3, p_out: wp.vec3, has_out: int, vol: VolT, sp: ShadeParams) -> IsoState:
        # Connected empty blocks lie wholly on one side of every isovalue (their aprons overlap),
        # so a crossing can only sit where the ray enters or leaves the empty run: look at those
        # two samples, so every bracket is the one the unskipped march would see.
        v_in = value(vol, p_in, sp)
        st.extra += 1
        st.refuse = 0
        if st.have_prev != 0 and nearest_crossing(st.prev, v_in, sp) >= 0:
            st.refuse = 1  # refine this bracket with the ordinary sample path
            return st
        st.prev = v_in
        if has_out != 0:
            st.prev = value(vol, p_out, sp)
            st.extra += 1
        st.have_prev = 1
        return st

    @wp.func
    def finish(st: IsoState, n: int, sp: ShadeParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        if st.hit == 0:
            return wp.vec4(0.0)
        return wp.vec4(st.rgb[0], st.rgb[1], st.rgb[2], 1.0)

    return BlendFuncs(IsoState, init, sample, finish, empty)


register_blend(BlendMode("isosurface", _isosurface, occupancy="iso", auto_skip="chebyshev", lit=True, depth=True,
                         inspects_empty=True))

"""``isosurface``: the first crossing of any of up to four isovalues, refined by bisection,
coloured by the table at the isovalue and optionally lit; reports the hit depth."""

# No ``from __future__ import annotations`` in a mode file (see composite.py).

import numpy as np
import warp as wp

from ..march.params import PropertyParams, RayParams
from ..march.sampling import blinn_phong, brackets, lut_rgba, nearest_crossing
from ..skipmaps.occupancy import ISO_RULE
from .registry import BlendFuncs, BlendMode, register_blend

#: Bisection steps between the bracketing samples: to 2^-20 of a step.
BISECTIONS = 20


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


def build(parts) -> BlendFuncs:
    cfg, VolT = parts.cfg, parts.VolT
    value, gradient = parts.value, parts.gradient

    @wp.func
    def init() -> IsoState:
        st = IsoState()
        st.t_hit = wp.inf
        return st

    @wp.func
    def sample(st: IsoState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64, vol: VolT,
               rp: RayParams, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> IsoState:
        if st.have_prev != 0:
            q = nearest_crossing(st.prev, v, pp)
            if q >= 0:
                iso = pp.isovalues[q]
                pa = p - dstep
                pa0 = pa
                pb = p
                fa = st.prev - iso
                for _ in range(wp.static(BISECTIONS)):
                    pm = (pa + pb) * 0.5
                    fm = value(vol, pm, pp) - iso
                    if brackets(fa, fm):
                        pb = pm
                    else:
                        pa = pm
                        fa = fm
                ph = (pa + pb) * 0.5
                rgba = lut_rgba(lut, iso, pp.lut_lo, pp.lut_scale)
                rgb = wp.vec3(rgba[0], rgba[1], rgba[2])
                if wp.static(cfg.shade):
                    rgb = blinn_phong(rgb, gradient(vol, ph, pp), view, pp)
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
    def empty(st: IsoState, p_in: wp.vec3, p_out: wp.vec3, has_out: int, vol: VolT, pp: PropertyParams) -> IsoState:
        # Connected empty blocks lie wholly on one side of every isovalue (their aprons overlap),
        # so a crossing can only sit where the ray enters or leaves the empty run: look at those
        # two samples, so every bracket is the one the unskipped march would see.
        v_in = value(vol, p_in, pp)
        st.extra += 1
        st.refuse = 0
        if st.have_prev != 0 and nearest_crossing(st.prev, v_in, pp) >= 0:
            st.refuse = 1  # refine this bracket with the ordinary sample path
            return st
        st.prev = v_in
        if has_out != 0:
            st.prev = value(vol, p_out, pp)
            st.extra += 1
        st.have_prev = 1
        return st

    @wp.func
    def finish(st: IsoState, n: int, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        if st.hit == 0:
            return wp.vec4(0.0)
        return wp.vec4(st.rgb[0], st.rgb[1], st.rgb[2], 1.0)

    return BlendFuncs(IsoState, init, sample, finish, empty)


def first_crossing(prev, v, isos):
    """(fraction in (0, 1] of the first isovalue crossing between samples, its isovalue)."""
    best_f = np.full(v.shape, 2.0)
    best_iso = np.zeros(v.shape)
    for iso in isos:
        cross = ~np.isnan(prev) & ((prev - iso) * (v - iso) <= 0) & (prev != v)
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(cross, (iso - prev) / (v - prev), 2.0)
        better = f < best_f
        best_f = np.where(better, f, best_f)
        best_iso = np.where(better, iso, best_iso)
    return best_f, best_iso


def reference(ray, s):
    """The first crossing in float64, bisected as often as the kernel, NumPy only."""
    isos = np.asarray(s.isovalue, dtype=np.float64)
    prev = np.full(ray.shape, np.nan)
    done = np.zeros(ray.shape, dtype=bool)
    out = np.zeros(ray.shape + (4,))
    for i in range(ray.steps):
        live = (i < ray.n) & ~done
        if not live.any():
            break
        p = ray.positions(i, live)
        v = ray.value(p)
        best_f, best_iso = first_crossing(prev[live], v, isos)
        found = best_f <= 1.0
        if found.any():
            iso = best_iso[found]
            pa, pb = p[found] - ray.dstep[live][found], p[found]
            fa = prev[live][found] - iso
            for _ in range(BISECTIONS):
                pm = 0.5 * (pa + pb)
                fm = ray.value(pm) - iso
                left = (fa * fm) <= 0
                pb = np.where(left[:, None], pm, pb)
                pa = np.where(left[:, None], pa, pm)
                fa = np.where(left, fa, fm)
            rgb = ray.rgba(iso)[:, :3]
            if s.resolved_shade:
                rgb = ray.shade(rgb, ray.gradient(0.5 * (pa + pb)), ray.view[live][found])
            idx = np.flatnonzero(live)[found]
            out.reshape(-1, 4)[idx] = np.concatenate([rgb, np.ones((idx.size, 1))], axis=-1)
            done.reshape(-1)[idx] = True
        prev[live] = v
    return out


MODE = register_blend(BlendMode(
    "isosurface", build, reference, occupancy=ISO_RULE, auto_skip="chebyshev", lit=True, depth=True,
    inspects_empty=True, needs_isovalue=True, pyvista="isosurface", code_path="isosurface refinement"))

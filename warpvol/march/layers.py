"""Kernel code of the scene layers: a label map and extra channels read in the same ray.

Used only by configurations with ``labels`` or ``channels > 1`` (:class:`RenderConfig`); every
other kernel holds none of it. For those, the kernel's volume argument is a ``wp.struct`` (one
type per (interpolation, labels, channels), :func:`layer_struct`) holding the scalar volume
(channel 0), the label array and table, and channels 1 … 3; the lookup-table argument holds the
channels' tables one after another, then one row per channel of (lo, scale, window lo, window hi)
(:func:`warpvol.scene.layers.channel_lut`): the projections' ``finish`` reads the other channels'
tables through it, as it gets no volume.

Conventions (the reference, :mod:`warpvol.reference`, follows them with its own code):

* a label sample is the label of the nearest voxel, ``floor(p + 0.5)`` per axis, clamped
  (``labels="nearest"``), or the label with the largest trilinearly interpolated indicator over
  the 8 voxels around p, ties to the smaller label (``"smooth"``);
* a sample's colour: each channel's table colour and step-corrected opacity, premultiplied and
  combined (``combine``), then the label's over it: ``P = a_l c_l + (1 - a_l) P``,
  ``A = a_l + (1 - a_l) A``; what the blend mode gets is ``(P / A, A)``.
"""

# No ``from __future__ import annotations``: Warp reads the per-config types from the annotations.

import math
from functools import lru_cache
from typing import Any

import warp as wp

from ..transfer import LUT_SIZE
from .params import PropertyParams, RayParams
from .sampling import corrected_alpha, lut_rgba, texture_value, trilinear, trilinear_cell

TABLE = wp.constant(LUT_SIZE)


@lru_cache(maxsize=None)
def layer_struct(interpolation: str, labels: bool, channels: int):
    """The volume argument's struct type for one layer configuration (made once, so the host
    fills the type the kernel was built with)."""
    VolT = wp.Texture3D if interpolation == "texture" else wp.array3d(dtype=wp.float32)
    ann = {"vol": VolT}
    if labels:
        ann.update(labels=wp.array3d(dtype=wp.uint16), label_table=wp.array(dtype=wp.vec4), label_exponent=float)
    for k in range(1, channels):
        ann[f"ch{k}"] = VolT
    if channels > 1:
        ann.update(ch_vscale=wp.vec4, ch_exponent=wp.vec4)
    name = f"LayerVolume_{interpolation}_{'labels' if labels else 'nolabels'}_{channels}"
    return wp.struct(type(name, (), {"__annotations__": ann, "__module__": __name__, "__qualname__": name}))


@wp.func
def nearest_label(labels: wp.array3d(dtype=wp.uint16), p: wp.vec3) -> int:
    """The label of the voxel nearest index position p = (x, y, z), clamped to the grid."""
    ix = wp.clamp(int(wp.floor(p[0] + 0.5)), 0, labels.shape[2] - 1)
    iy = wp.clamp(int(wp.floor(p[1] + 0.5)), 0, labels.shape[1] - 1)
    iz = wp.clamp(int(wp.floor(p[2] + 0.5)), 0, labels.shape[0] - 1)
    return int(labels[iz, iy, ix])


@wp.func
def smooth_label(labels: wp.array3d(dtype=wp.uint16), p: wp.vec3) -> int:
    """The label whose indicator, interpolated trilinearly from the 8 voxels around p, is largest
    (ties: the smaller label): boundaries follow the 0.5 contour between labels instead of voxel
    faces. Positions and corners are clamped as :func:`~warpvol.march.sampling.trilinear`'s."""
    nz = labels.shape[0]
    ny = labels.shape[1]
    nx = labels.shape[2]
    ix, iy, iz, jx, jy, jz, fx, fy, fz = trilinear_cell(nz, ny, nx, p)
    f = wp.vec3(fx, fy, fz)
    lab = wp.vector(dtype=int, length=8)
    w = wp.vector(dtype=float, length=8)
    for c in range(8):
        dx = c & 1
        dy = (c >> 1) & 1
        dz = (c >> 2) & 1
        lab[c] = int(labels[wp.min(iz + dz, nz - 1), wp.min(iy + dy, ny - 1), wp.min(ix + dx, nx - 1)])
        wx = f[0]
        if dx == 0:
            wx = 1.0 - f[0]
        wy = f[1]
        if dy == 0:
            wy = 1.0 - f[1]
        wz = f[2]
        if dz == 0:
            wz = 1.0 - f[2]
        w[c] = wx * wy * wz
    best = lab[0]
    best_w = float(-1.0)
    for c in range(8):
        total = float(0.0)
        for d in range(8):
            if lab[d] == lab[c]:
                total += w[d]
        if total > best_w or (total == best_w and lab[c] < best):
            best = lab[c]
            best_w = total
    return best


@wp.func
def table_rgba(lut: wp.array(dtype=wp.vec4), k: int, v: float) -> wp.vec4:
    """Channel k's table (entries k * LUT_SIZE …) at value v, as lut_rgba; its (lo, scale) row
    follows the tables."""
    n_ch = lut.shape[0] // (TABLE + 1)
    row = lut[n_ch * TABLE + k]
    d = v - row[0]
    u = d * row[1]
    if wp.isinf(d):
        u = v * row[1] - row[0] * row[1]
    x = wp.clamp(u, 0.0, float(TABLE - 1))
    i0 = wp.min(int(x), TABLE - 1)
    i1 = wp.min(i0 + 1, TABLE - 1)
    a = lut[k * TABLE + i0]
    b = lut[k * TABLE + i1]
    r = a + (b - a) * (x - float(i0))
    return wp.min(wp.max(r, wp.min(a, b)), wp.max(a, b))


def combine_func(combine: str):
    """``fold(P, A, p_k, a_k) -> vec4(P', A')``: one more channel's premultiplied colour."""

    @wp.func
    def fold(acc: wp.vec4, rgb: wp.vec3, a: float) -> wp.vec4:
        P = wp.vec3(acc[0], acc[1], acc[2])
        A = acc[3]
        if wp.static(combine == "additive"):
            P = P + rgb
            A = A + a - A * a
        elif wp.static(combine == "over"):
            P = P + rgb * (1.0 - A)
            A = A + a * (1.0 - A)
        else:
            P = wp.max(P, rgb)
            A = wp.max(A, a)
        return wp.vec4(P[0], P[1], P[2], A)

    return fold


def channel_value_func(cfg, LayerT):
    """``values(vol, p) -> vec4``: channels 1 … 3 at p (slot 0 left 0: the skeleton samples it)."""
    texture = cfg.interpolation == "texture"
    C = cfg.channels

    @wp.func
    def one(tex: wp.Texture3D, p: wp.vec3, scale: float) -> float:
        return texture_value(tex, p, scale)

    @wp.func
    def one_exact(arr: wp.array3d(dtype=wp.float32), p: wp.vec3, scale: float) -> float:
        return trilinear(arr, p)

    get = one if texture else one_exact

    @wp.func
    def values(vol: LayerT, p: wp.vec3) -> wp.vec4:
        v = wp.vec4(0.0)
        if wp.static(C > 1):
            v[1] = get(vol.ch1, p, vol.ch_vscale[1])
        if wp.static(C > 2):
            v[2] = get(vol.ch2, p, vol.ch_vscale[2])
        if wp.static(C > 3):
            v[3] = get(vol.ch3, p, vol.ch_vscale[3])
        return v

    return values


def layer_parts(cfg, base):
    """The kernel parts (:class:`warpvol.march.kernel.Parts` fields) of a layer configuration,
    around the plain interpolation's ``base`` parts."""
    LayerT = layer_struct(cfg.interpolation, bool(cfg.labels), cfg.channels)
    base_value, base_gradient = base.value, base.gradient
    C, labels, smooth = cfg.channels, bool(cfg.labels), cfg.labels == "smooth"
    fold = combine_func(cfg.combine or "over")
    channel_values = channel_value_func(cfg, LayerT)

    @wp.func
    def value(vol: LayerT, p: wp.vec3, pp: PropertyParams) -> float:
        return base_value(vol.vol, p, pp)

    @wp.func
    def gradient(vol: LayerT, p: wp.vec3, pp: PropertyParams) -> wp.vec3:
        return base_gradient(vol.vol, p, pp)

    @wp.func
    def classify(v: float, p: wp.vec3, vol: LayerT, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
        if wp.static(C > 1):
            c0 = table_rgba(lut, 0, v)
        else:
            c0 = lut_rgba(lut, v, pp.lut_lo, pp.lut_scale)
        a0 = corrected_alpha(c0[3], pp.opacity_exponent)
        acc = wp.vec4(c0[0] * a0, c0[1] * a0, c0[2] * a0, a0)
        if wp.static(C > 1):
            vs = channel_values(vol, p)
            for k in range(1, wp.static(C)):
                ck = table_rgba(lut, k, vs[k])
                ak = corrected_alpha(ck[3], vol.ch_exponent[k])
                acc = fold(acc, wp.vec3(ck[0], ck[1], ck[2]) * ak, ak)
        if wp.static(labels):
            if wp.static(smooth):
                lab = wp.min(smooth_label(vol.labels, p), vol.label_table.shape[0] - 1)
            else:
                lab = wp.min(nearest_label(vol.labels, p), vol.label_table.shape[0] - 1)
            cl = vol.label_table[lab]
            al = corrected_alpha(cl[3], vol.label_exponent)
            keep = 1.0 - al
            acc = wp.vec4(cl[0] * al + keep * acc[0], cl[1] * al + keep * acc[1], cl[2] * al + keep * acc[2],
                          al + keep * acc[3])
        if acc[3] <= 0.0:
            return wp.vec4(0.0)
        return wp.vec4(acc[0] / acc[3], acc[1] / acc[3], acc[2] / acc[3], acc[3])

    return dict(VolT=LayerT, value=value, gradient=gradient, classify=classify, channel_values=channel_values,
                fold=fold)


def extreme_parts(largest: bool):
    """(start, keep) of the maximum (``largest``) or minimum projection, one channel or several:
    the value every sample beats (±inf, not ∓3.4e38: float32's extremes lie beyond that
    literal) and ``keep(a, b)``, the larger (smaller) of two floats or vec4s."""
    start = -math.inf if largest else math.inf

    @wp.func
    def keep(a: Any, b: Any):
        if wp.static(largest):
            return wp.max(a, b)
        else:
            return wp.min(a, b)

    return start, keep


@wp.struct
class ChannelExtremeState:
    v: wp.vec4  # each channel's running maximum (minimum)


def channel_extreme_build(largest: bool):
    """``build`` of the maximum (minimum) projection of several channels: one projection per
    channel, each through its own table and window, then combined (:func:`combine_func`)."""

    def build(parts):
        from ..modes.registry import BlendFuncs  # noqa: PLC0415

        cfg, VolT, channel_values, fold = parts.cfg, parts.VolT, parts.channel_values, parts.fold
        C = cfg.channels
        start, keep = extreme_parts(largest)

        @wp.func
        def init() -> ChannelExtremeState:
            st = ChannelExtremeState()
            st.v = wp.vec4(wp.static(start))
            return st

        @wp.func
        def sample(st: ChannelExtremeState, v: float, p: wp.vec3, dstep: wp.vec3, view: wp.vec3, t: wp.float64,
                   vol: VolT, rp: RayParams, pp: PropertyParams,
                   lut: wp.array(dtype=wp.vec4)) -> ChannelExtremeState:
            vs = channel_values(vol, p)
            vs[0] = v
            st.v = keep(st.v, vs)
            return st

        @wp.func
        def finish(st: ChannelExtremeState, n: int, pp: PropertyParams, lut: wp.array(dtype=wp.vec4)) -> wp.vec4:
            if n == 0:
                return wp.vec4(0.0)
            n_ch = lut.shape[0] // (TABLE + 1)
            acc = wp.vec4(0.0)
            for k in range(wp.static(C)):
                row = lut[n_ch * TABLE + k]
                lo = row[2]
                hi = row[3]
                if k == 0:
                    lo = pp.win_lo
                    hi = pp.win_hi
                # Skipped blocks lie wholly outside the channel's window: clamp to its edge.
                x = float(0.0)
                if wp.static(largest):
                    x = wp.max(st.v[k], lo)
                else:
                    x = wp.min(st.v[k], hi)
                c = table_rgba(lut, k, x)
                a = wp.clamp(c[3], 0.0, 1.0)
                acc = fold(acc, wp.vec3(c[0], c[1], c[2]) * a, a)
            return acc

        return BlendFuncs(ChannelExtremeState, init, sample, finish)

    return build

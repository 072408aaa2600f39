"""A plain NumPy float64 ray caster: the ground truth the tests hold the Warp kernels to.

It follows the conventions documented in :mod:`warpvol.march` (float64 ray set-up, box of the
voxel centres, lattice anchored at the eye, exact trilinear, LUT lookup, opacity correction,
early termination, isosurface bisection, two-sided Blinn-Phong) with none of the speed-ups:
every ray visits every lattice sample. Slow; for small images only.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera
from .conventions import DEFAULT_ERT, GRADIENT_NOISE
from .renderer import default_transfer_function
from .transfer import TransferFunction
from .volume import Volume


def trilinear(data: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of ``data`` (z, y, x) at index positions p (..., 3) = (x, y, z)."""
    nz, ny, nx = data.shape
    out_shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    idx, frac = [], []
    for a, n in enumerate((nx, ny, nz)):
        x = np.clip(p[:, a], 0.0, n - 1.0)
        i0 = np.minimum(np.floor(x).astype(np.int64), max(n - 2, 0))
        idx.append((i0, np.minimum(i0 + 1, n - 1)))
        frac.append(x - i0)
    d = data.astype(np.float64, copy=False)
    (x0, x1), (y0, y1), (z0, z1) = idx
    fx, fy, fz = frac

    def lerp(a, b, t):
        return a + (b - a) * t

    c00 = lerp(d[z0, y0, x0], d[z0, y0, x1], fx)
    c10 = lerp(d[z0, y1, x0], d[z0, y1, x1], fx)
    c01 = lerp(d[z1, y0, x0], d[z1, y0, x1], fx)
    c11 = lerp(d[z1, y1, x0], d[z1, y1, x1], fx)
    return lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz).reshape(out_shape)


def lut_lookup(lut: np.ndarray, v: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Linear LUT lookup at data values v, clamped; returns v.shape + (4,)."""
    n = lut.shape[0]
    x = np.clip((v - lo) * ((n - 1) / (hi - lo)), 0.0, n - 1.0)
    i0 = np.minimum(x.astype(np.int64), n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    f = (x - i0)[..., None]
    lut = lut.astype(np.float64)
    return lut[i0] * (1 - f) + lut[i1] * f


def ray_samples(volume: Volume, camera: Camera, width: int, height: int, step: float, jitter=None):
    """Per-pixel first sample (index space), step vector and sample count, float64.

    Returns (p0 (H, W, 3), dstep (H, W, 3), n (H, W) int, view (H, W, 3) unit vector to the eye).
    """
    origins, dirs = camera.rays(width, height)
    m = volume.world_to_index[:3, :3]
    oi = (origins - volume.origin) @ m.T
    di = dirs @ m.T
    nx, ny, nz = volume.dims
    lo = np.array([(-0.5 if n == 1 else 0.0) for n in (nx, ny, nz)])
    hi = np.array([(0.5 if n == 1 else n - 1.0) for n in (nx, ny, nz)])
    t0 = np.full((height, width), -1e300 if camera.parallel_projection else 0.0)
    t1 = np.full((height, width), 1e300)
    for a in range(3):
        o, d = oi[..., a], di[..., a]
        zero = d == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[a] - o) / d
            tb = (hi[a] - o) / d
        near, far = np.minimum(ta, tb), np.maximum(ta, tb)
        outside = zero & ((o < lo[a]) | (o > hi[a]))
        t0 = np.where(zero, t0, np.maximum(t0, near))
        t1 = np.where(zero, t1, np.minimum(t1, far))
        t0 = np.where(outside, 1.0, t0)
        t1 = np.where(outside, 0.0, t1)
    j = np.zeros((height, width)) if jitter is None else np.asarray(jitter, dtype=np.float64)
    hit = t0 <= t1
    with np.errstate(invalid="ignore"):
        k0 = np.ceil(t0 / step - j)
        k1 = np.floor(t1 / step - j)
    n = np.where(hit & (k1 >= k0), k1 - k0 + 1, 0).astype(np.int64)
    ts = np.where(n > 0, (k0 + j) * step, 0.0)
    p0 = oi + di * ts[..., None]
    return p0, di * step, n, -dirs


def _gradient_world(data, p, m):
    e = np.eye(3)
    parts = []
    for a in range(3):
        hi, lo = trilinear(data, p + e[a]), trilinear(data, p - e[a])
        d = (hi - lo) * 0.5
        # As the kernels: a difference within float32 rounding noise of the samples is zero.
        parts.append(np.where(np.abs(d) <= GRADIENT_NOISE * np.maximum(np.abs(hi), np.abs(lo)), 0.0, d))
    return np.stack(parts, axis=-1) @ m  # (m^T g) for row vectors


def _blinn_phong(rgb, grad, view, light, ambient, diffuse, specular, power):
    g = np.linalg.norm(grad, axis=-1, keepdims=True)
    flat = g[..., 0] < 1e-12
    nrm = np.where(g > 0, grad / np.where(g > 0, g, 1.0), 0.0)
    lvec = view if light is None else np.broadcast_to(light, view.shape)
    h = lvec + view
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    ndl = np.abs(np.sum(nrm * lvec, axis=-1, keepdims=True))
    ndh = np.abs(np.sum(nrm * h, axis=-1, keepdims=True))
    lit = rgb * (ambient + diffuse * ndl) + specular * ndh**power
    return np.clip(np.where(flat[..., None], rgb * (ambient + diffuse), lit), 0.0, 1.0)


def render_reference(
    volume: Volume,
    tf: TransferFunction | None = None,
    camera: Camera | None = None,
    *,
    width: int = 64,
    height: int = 64,
    blending: str = "composite",
    step: float | None = None,
    early_termination: float | None = DEFAULT_ERT,
    jitter=None,
    shade: bool = False,
    ambient: float = 0.1,
    diffuse: float = 0.7,
    specular: float = 0.2,
    specular_power: float = 10.0,
    light_direction=None,
    gradient_opacity=None,
    isovalue=None,
    window=None,
) -> np.ndarray:
    """Reference render, (H, W, 4) float64 premultiplied RGBA; arguments as :meth:`Renderer.render`.

    ``jitter`` is an (H, W) array of lattice offsets in [0, 1) (see
    :func:`warpvol.march.jitter_offsets` for the renderer's).
    """
    tf = default_transfer_function(volume) if tf is None else tf
    camera = Camera.orbit(volume) if camera is None else camera
    step = 0.5 * float(np.min(volume.spacing)) if step is None else float(step)
    lut = tf.lut()
    lo, hi = tf.domain
    # The kernels hold the window in float32: a voxel at a float32-rounded edge stays inside it.
    win_lo, win_hi = (float(np.float32(w)) for w in ((lo, hi) if window is None else window))
    data = volume.data
    m = volume.world_to_index[:3, :3]
    p0, dstep, n, view = ray_samples(volume, camera, width, height, step, jitter)
    expo = step / tf.opacity_unit_distance
    ert = 2.0 if early_termination is None else early_termination
    light = None
    if light_direction is not None:
        light = np.asarray(light_direction, dtype=np.float64)
        light = light / np.linalg.norm(light)
    shape = (height, width)
    acc = np.zeros(shape + (3,))
    alpha = np.zeros(shape)
    vmax = np.full(shape, -np.inf)
    vmin = np.full(shape, np.inf)
    vsum = np.zeros(shape)
    vcount = np.zeros(shape)
    isos = None if isovalue is None else np.atleast_1d(np.asarray(isovalue, dtype=np.float64))
    prev = np.full(shape, np.nan)
    done = np.zeros(shape, dtype=bool)
    iso_rgb = np.zeros(shape + (3,))
    hit = np.zeros(shape, dtype=bool)

    for i in range(int(n.max(initial=0))):
        live = (i < n) & ~done
        if not live.any():
            break
        p = p0[live] + dstep[live] * i
        v = trilinear(data, p)
        if blending == "composite":
            rgba = lut_lookup(lut, v, lo, hi)
            a = rgba[:, 3]
            with np.errstate(divide="ignore"):
                a = np.where(a >= 1, 1.0, np.where(a <= 0, 0.0, -np.expm1(expo * np.log1p(-np.minimum(a, 1 - 1e-300)))))
            rgb = rgba[:, :3]
            if shade or gradient_opacity is not None:
                g = _gradient_world(data, p, m)
                if gradient_opacity is not None:
                    g0, g1 = gradient_opacity
                    a = a * np.clip((np.linalg.norm(g, axis=-1) - g0) / max(g1 - g0, 1e-20), 0, 1)
                if shade:
                    rgb = _blinn_phong(rgb, g, view[live], light, ambient, diffuse, specular, specular_power)
            w = (1 - alpha[live]) * a
            acc[live] += rgb * w[:, None]
            alpha[live] += w
            done[live] = alpha[live] >= ert
        elif blending == "maximum":
            vmax[live] = np.maximum(vmax[live], v)
        elif blending == "minimum":
            vmin[live] = np.minimum(vmin[live], v)
        elif blending == "average":
            inside = (v >= win_lo) & (v <= win_hi)
            vsum[live] += np.where(inside, v, 0.0)
            vcount[live] += inside
        elif blending == "additive":
            a = lut_lookup(lut, v, lo, hi)[:, 3]
            with np.errstate(divide="ignore"):
                a = np.where(a >= 1, 1.0, -np.expm1(expo * np.log1p(-np.minimum(a, 1.0))))
            vsum[live] += a * np.clip((v - win_lo) / max(win_hi - win_lo, 2e-38), 0, 1)
        elif blending == "isosurface":
            pv = prev[live]
            best_f = np.full(v.shape, 2.0)
            best_iso = np.zeros(v.shape)
            for iso in isos:
                cross = ~np.isnan(pv) & ((pv - iso) * (v - iso) <= 0) & (pv != v)
                with np.errstate(divide="ignore", invalid="ignore"):
                    f = np.where(cross, (iso - pv) / (v - pv), 2.0)
                better = f < best_f
                best_f = np.where(better, f, best_f)
                best_iso = np.where(better, iso, best_iso)
            found = best_f <= 1.0
            if found.any():
                pa, pb = p[found] - dstep[live][found], p[found].copy()
                fa = pv[found] - best_iso[found]
                for _ in range(20):
                    pm = 0.5 * (pa + pb)
                    fm = trilinear(data, pm) - best_iso[found]
                    left = (fa * fm) <= 0
                    pb = np.where(left[:, None], pm, pb)
                    pa = np.where(left[:, None], pa, pm)
                    fa = np.where(left, fa, fm)
                ph = 0.5 * (pa + pb)
                rgb = lut_lookup(lut, best_iso[found], lo, hi)[:, :3]
                if shade:
                    g = _gradient_world(data, ph, m)
                    rgb = _blinn_phong(rgb, g, view[live][found], light, ambient, diffuse, specular,
                                       specular_power)
                idx = np.flatnonzero(live)[found]
                flat_rgb = iso_rgb.reshape(-1, 3)
                flat_rgb[idx] = rgb
                hit.reshape(-1)[idx] = True
                done.reshape(-1)[idx] = True
            prev[live] = v

    out = np.zeros(shape + (4,))
    if blending == "composite":
        out[..., :3], out[..., 3] = acc, alpha
    elif blending in ("maximum", "minimum", "average"):
        if blending == "maximum":
            vm, mapped = np.maximum(vmax, win_lo), n > 0
        elif blending == "minimum":
            vm, mapped = np.minimum(vmin, win_hi), n > 0
        else:
            mapped = vcount > 0
            vm = np.where(mapped, vsum / np.maximum(vcount, 1), 0.0)
        rgba = lut_lookup(lut, np.where(mapped, vm, lo), lo, hi)
        a = np.clip(rgba[..., 3], 0, 1) * mapped
        out[..., :3], out[..., 3] = rgba[..., :3] * a[..., None], a
    elif blending == "additive":
        s = np.clip(vsum, 0, 1) * (n > 0)
        out[..., 0] = out[..., 1] = out[..., 2] = s
        out[..., 3] = (n > 0).astype(np.float64)
    elif blending == "isosurface":
        out[..., :3] = iso_rgb * hit[..., None]
        out[..., 3] = hit
    else:
        raise ValueError(f"unknown blending {blending!r}")
    return out
